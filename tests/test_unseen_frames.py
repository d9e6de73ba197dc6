"""Frame ids as other recordings spell them: ROS 1 era names with a leading '/' ('/base_link',
'/velodyne') name the same frames as tf2 does without it, for every message and /tf_static alike.

Before, /tf_static lost the '/' but the sensors' headers kept it, so orchard-odometry refused such
a bag: "no extrinsic for the lidar frame '/lidar_link' relative to 'base_link'".
"""

import dataclasses
import json

import pytest
from typer.testing import CliRunner

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.records import StaticTransform
from test_bags import FORMAT_IDS, FORMATS, STATIC, T0_NS, make_records

runner = CliRunner()


def slashed(record):
    """The record with '/' before each of its frame names."""
    changes = {name: "/" + getattr(record, name) for name in ("frame", "child_frame") if hasattr(record, name)}
    return dataclasses.replace(record, **changes)


@pytest.mark.parametrize("fmt, storage, name", FORMATS, ids=FORMAT_IDS)
def test_frame_ids_with_a_leading_slash_are_read_without_it(tmp_path, fmt, storage, name):
    records = make_records()
    with BagWriter(tmp_path / name, fmt=fmt, storage=storage, lidar_layout="ouster") as writer:
        writer.write_static_transforms([StaticTransform("/" + s.parent, "/" + s.child, s.T_parent_child)
                                        for s in STATIC], T0_NS)
        for topic, record in records:
            writer.write(topic, slashed(record))
    with BagReader(tmp_path / name) as bag:
        got = list(bag.records(["/imu", "/points", "/scan", "/odom", "/pose", "/fix"]))
        tree = bag.static_transforms()
    assert [(t, r.frame) for t, r in got] == [(t, r.frame) for t, r in records]
    assert [r.child_frame for _, r in got if hasattr(r, "child_frame")] == ["base_link"] * 10
    assert tree.frames == ["base_link", "imu_link", "lidar_link"]


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    from datasets.config import from_dict
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate

    out = tmp_path_factory.mktemp("frames")
    simulate(from_dict(SimConfig, {"duration_s": 6.0, "seed": 2}), out)
    return out


def rewrite(source, target, slash: bool):
    """The sensors and /tf_static of bag `source` into a new bag `target`, with '/' before every
    frame name when `slash`."""
    with BagReader(source) as bag:
        topics = [bag.find_topic(kind) for kind in ("lidar", "imu", "odom")]
        static = bag.static_transforms().transforms
        records = list(bag.records(topics))
    prefix = "/" if slash else ""
    with BagWriter(target, fmt="ros2", storage="sqlite3", lidar_layout="robosense") as writer:
        writer.write_static_transforms([StaticTransform(prefix + s.parent, prefix + s.child, s.T_parent_child)
                                        for s in static], records[0][1].stamp_ns)
        for topic, record in records:
            writer.write(topic, slashed(record) if slash else record)
    return target


def test_orchard_odometry_follows_a_bag_whose_frames_have_a_leading_slash_as_the_plain_one(sim_run, tmp_path):
    from slam.cli import odometry_app

    plain = rewrite(sim_run / "bag", tmp_path / "plain", slash=False)
    ros1_style = rewrite(sim_run / "bag", tmp_path / "slashed", slash=True)
    runs = {}
    for name, bag in (("plain", plain), ("slashed", ros1_style)):
        result = runner.invoke(odometry_app, [str(bag), "-o", str(tmp_path / f"odo_{name}"), "--ground-truth",
                                              str(sim_run / "ground_truth.tum")])
        assert result.exit_code == 0, result.output
        runs[name] = (tmp_path / f"odo_{name}" / "trajectory.tum").read_text()
    assert runs["slashed"] == runs["plain"]
    summary = json.loads((tmp_path / "odo_slashed" / "summary.json").read_text())
    # 6 s at 10 Hz; ATE 0.0107 m (the LiDAR taken for the base gave 0.024 m on the 25 s bag)
    assert summary["scans"] == 60 and summary["ate_rmse_m"] < 0.02, summary
