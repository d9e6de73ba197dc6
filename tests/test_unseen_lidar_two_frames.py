"""A LiDAR topic whose sweeps come in two frames (two sensors publishing on one topic, or a frame
renamed mid-recording): every other sweep of an 8 s orchard-rows bag published in frame lidar_b,
the LiDAR's frame turned 90 deg about z, its points given in it.

Read with the first sweep's mounting alone, every other sweep lands turned by 90 deg: before, the
odometry's ATE was 1.02 m (0.0087 m on the plain bag) and the map's F1 against the plain bag's map
0.06, both without a word. Now such sweeps are moved into the topic's first frame by /tf_static,
said once; where /tf_static does not link the two frames the run is refused in one line.
"""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.records import StaticTransform

runner = CliRunner()
TURN = np.array([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
MOVED = ("/points: sweeps in frame lidar_b are moved into lidar_link, the topic's first frame, by /tf_static "
         "(two sensors or a renamed frame on one topic?)")


def two_frame_bag(src, dst, link: bool):
    """`src` with every other sweep in frame lidar_b (its points turned into it) and, with `link`,
    base_link -> lidar_b on /tf_static."""
    from dataclasses import replace

    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader

    with BagReader(src) as source, BagWriter(dst) as out:
        tf = source.static_transforms()
        T_base_lidar = tf.lookup("base_link", "lidar_link")
        mounts = [StaticTransform("base_link", c, tf.lookup("base_link", c)) for c in ("lidar_link", "imu_link")]
        out.write_static_transforms(mounts + ([StaticTransform("base_link", "lidar_b", T_base_lidar @ TURN)]
                                              if link else []), source.start_ns)
        k = 0
        for topic, record in source.records(["/points", "/imu", "/odom"]):
            if topic == "/points":
                if k % 2:  # p_b = TURN^T p, as rows: p @ TURN
                    record = replace(record, points=record.points @ TURN[:3, :3], frame="lidar_b")
                k += 1
            out.write(topic, record)
    return dst


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 8.0, 2)
    out = tmp_path_factory.mktemp("two_frames")
    return run, two_frame_bag(run / "bag", out / "linked", True), two_frame_bag(run / "bag", out / "unlinked", False)


def test_odometry_moves_the_second_frames_sweeps_into_the_first_and_says_so(bags, tmp_path):
    from slam.cli import odometry_app

    run, linked, _ = bags
    result = runner.invoke(odometry_app, [str(linked), "-o", str(tmp_path / "odo"),
                                          "--ground-truth", str(run / "ground_truth.tum")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "odo" / "summary.json").read_text())
    assert summary["warnings"] == [MOVED]
    assert summary["ate_rmse_m"] < 0.015  # 0.0075 m; the plain bag 0.0087 m; before 1.02 m


def test_the_map_of_such_a_bag_is_the_plain_bags(bags, tmp_path):
    from datasets.map_io import load_map
    from mapping.quality import compare_maps
    from slam.map_pipeline import build_map

    run, linked, _ = bags
    summary = build_map(linked, tmp_path / "linked")
    build_map(run / "bag", tmp_path / "plain")
    assert MOVED in summary["warnings"]
    quality = compare_maps(load_map(tmp_path / "linked" / "map.yaml"), load_map(tmp_path / "plain" / "map.yaml"), 0.10)
    assert quality["f1"] >= 0.95, quality  # 0.999; before 0.06


def test_sweeps_in_a_frame_tf_static_does_not_link_are_refused_in_one_line(bags, tmp_path):
    from slam.cli import odometry_app

    _, _, unlinked = bags
    result = runner.invoke(odometry_app, [str(unlinked), "-o", str(tmp_path / "odo")])
    assert result.exit_code == 1
    assert result.output.strip() == (
        f"orchard-odometry: error: {unlinked}: /points carries sweeps in frame lidar_b (from 0.100 s) besides "
        "lidar_link, and /tf_static does not link the two: one topic per sensor is needed")
    assert not (tmp_path / "odo").exists()


def laser_bag(path, T_base_laser_b):
    """Two LaserScans on /scan: one in frame laser, then the same beams in frame laser_b."""
    from datasets.bag_writer import BagWriter
    from datasets.records import LaserScan2D

    yaw_b = float(np.arctan2(T_base_laser_b[1, 0], T_base_laser_b[0, 0]))  # laser is the base
    ranges = np.linspace(1.0, 3.0, 181)
    with BagWriter(path) as out:
        out.write_static_transforms([StaticTransform("base_link", "laser", np.eye(4)),
                                     StaticTransform("base_link", "laser_b", T_base_laser_b)], 10**9)
        out.write("/scan", LaserScan2D(10**9, -np.pi / 2, np.pi / 180, ranges, 0.1, 30.0, "laser"))
        out.write("/scan", LaserScan2D(10**9 + 10**8, -np.pi / 2 - yaw_b, np.pi / 180, ranges, 0.1, 30.0, "laser_b"))
    return path


def test_a_planar_scan_in_a_frame_turned_about_z_is_read_in_the_first_frame_and_one_mounted_elsewhere_is_refused(
        tmp_path):
    from datasets.bags import BagReader
    from datasets.errors import DatasetError

    turned = laser_bag(tmp_path / "turned", TURN)
    with BagReader(turned) as bag:
        scans = [scan for _, scan in bag.records(["/scan"])]
        notes = bag.run_notes()
    assert [s.frame for s in scans] == ["laser", "laser"]
    assert scans[1].angle_min_rad == pytest.approx(scans[0].angle_min_rad, abs=1e-6)  # float32 in the message
    assert notes == ["/scan: scans in frame laser_b are moved into laser, the topic's first frame, by /tf_static "
                     "(two sensors or a renamed frame on one topic?)"]
    aside = TURN.copy()
    aside[0, 3] = 0.3
    with BagReader(laser_bag(tmp_path / "aside", aside)) as bag, pytest.raises(DatasetError) as err:
        list(bag.records(["/scan"]))
    assert str(err.value) == (f"{tmp_path / 'aside'}: /scan carries scans in frame laser_b (from 0.100 s) besides laser, "
                              "mounted 0.300 m apart or tilted: a planar scan cannot be moved into another laser's frame: "
                              "one topic per laser is needed")
