"""Frames in a namespace, as a multi-robot recording names them (robot1/base_link, robot1/lidar_link):
the base is the one 'robot1/base_link' joined to the sensor on /tf_static, as 'base_link' is in a
plain bag, and a ground truth of 'base_link' is that frame.

Before, orchard-odometry took the LiDAR as the base (no 'base_link' on /tf_static), so the figures
compared two bodies (ATE 0.0239 m against 0.0122 m on the plain 25 s bag, with a warning), and
orchard-localize refused the bag: "no extrinsic for the lidar frame 'robot1/lidar_link' relative
to 'base_link'".
"""

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.records import StaticTransform
from datasets.tf import TfTree
from slam.extrinsics import namespaced_base, resolve, same_frame

runner = CliRunner()


def lever(x: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = x
    return T


def test_the_namespaced_base_joined_to_the_sensor_stands_for_base_link():
    tf = TfTree([StaticTransform("robot1/base_link", "robot1/lidar_link", lever(0.3)),
                 StaticTransform("robot2/base_link", "robot2/lidar_link", lever(0.5))])
    assert namespaced_base("base_link", "robot1/lidar_link", tf) == "robot1/base_link"
    assert namespaced_base("base_link", "robot2/lidar_link", tf) == "robot2/base_link"
    ext = resolve("lidar", "robot2/lidar_link", "base_link", None, None, tf, None)
    assert ext.source == "/tf_static" and ext.T_base_sensor[0, 3] == pytest.approx(0.5)


def test_a_plain_base_link_wins_and_two_joined_candidates_are_not_guessed():
    plain = TfTree([StaticTransform("base_link", "lidar_link", lever(0.3)),
                    StaticTransform("base_link", "robot1/base_link", lever(1.0))])
    assert namespaced_base("base_link", "lidar_link", plain) == "base_link"
    both = TfTree([StaticTransform("a/base_link", "lidar_link", lever(0.3)),
                   StaticTransform("b/base_link", "lidar_link", lever(0.5))])
    assert namespaced_base("base_link", "lidar_link", both) == "base_link"


def test_frame_names_in_a_namespace_are_the_plain_frame():
    assert same_frame("base_link", "robot1/base_link") and same_frame("robot1/base_link", "base_link")
    assert not same_frame("base_link", "robot1/lidar_link") and not same_frame("base_link", "my_base_link")


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    from datasets.config import from_dict
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate

    out = tmp_path_factory.mktemp("namespaced")
    simulate(from_dict(SimConfig, {"duration_s": 6.0, "seed": 2}), out)
    return out


def namespaced(record, prefix: str):
    changes = {name: prefix + getattr(record, name) for name in ("frame", "child_frame") if hasattr(record, name)}
    return dataclasses.replace(record, **changes)


def rewrite(source, target, prefix: str):
    """The sensors and /tf_static of bag `source` into bag `target`, `prefix` before every frame name."""
    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader

    with BagReader(source) as bag:
        static = bag.static_transforms().transforms
        records = list(bag.records(["/points", "/imu", "/odom"]))
    with BagWriter(target, fmt="ros2", storage="sqlite3", lidar_layout="robosense") as writer:
        writer.write_static_transforms([StaticTransform(prefix + s.parent, prefix + s.child, s.T_parent_child)
                                        for s in static], records[0][1].stamp_ns)
        for topic, record in records:
            writer.write(topic, namespaced(record, prefix))
    return target


def test_orchard_odometry_follows_a_namespaced_bag_as_the_plain_one(sim_run, tmp_path):
    from slam.cli import odometry_app

    runs = {}
    for name, prefix in (("plain", ""), ("robot1", "robot1/")):
        bag = rewrite(sim_run / "bag", tmp_path / name, prefix)
        result = runner.invoke(odometry_app, [str(bag), "-o", str(tmp_path / f"odo_{name}"), "--ground-truth",
                                              str(sim_run / "ground_truth.tum")])
        assert result.exit_code == 0, result.output
        runs[name] = (tmp_path / f"odo_{name}" / "trajectory.tum").read_text().splitlines()
    assert runs["robot1"][0] == "# frame: robot1/base_link"
    assert runs["robot1"][1:] == runs["plain"][1:]
    summary = json.loads((tmp_path / "odo_robot1" / "summary.json").read_text())
    assert summary["base_frame"] == "robot1/base_link" and not summary.get("warnings"), summary


def test_orchard_localize_follows_a_namespaced_bag_as_the_plain_one(sim_run, tmp_path):
    from slam.cli import localize_app

    runs = {}
    for name, prefix in (("plain", ""), ("robot1", "robot1/")):
        bag = rewrite(sim_run / "bag", tmp_path / name, prefix)
        result = runner.invoke(localize_app, [str(bag), "--map", str(sim_run / "ground_truth_map.yaml"), "-o",
                                              str(tmp_path / f"loc_{name}"), "--ground-truth",
                                              str(sim_run / "ground_truth.tum")])
        assert result.exit_code == 0, result.output
        runs[name] = json.loads((tmp_path / f"loc_{name}" / "summary.json").read_text())
    assert runs["robot1"]["updates"] == runs["plain"]["updates"] > 10
    assert runs["robot1"]["position_rmse_m"] == runs["plain"]["position_rmse_m"]
