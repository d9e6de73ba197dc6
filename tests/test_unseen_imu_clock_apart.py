"""An IMU whose stamps run half a second off the LiDAR's (a driver stamping by its own counter, a
mis-set offset), in a bag recorded live: its log times put each sample a millisecond after it was
measured, each sweep 5 ms after its last point.

Before, the odometry fused the two half a second apart without a word: ATE 0.0276 m on an 8 s
orchard-rows bag against 0.0079 m with the IMU on the LiDAR's clock. Now the log times name the
gap in one warning line; a bag whose log times are its stamps (converted, simulated) says nothing.
"""

import json

import pytest
from typer.testing import CliRunner

from datasets.records import StaticTransform

runner = CliRunner()


def live_bag(src, dst, imu_late_s: float):
    """`src` with the log times of a live recording and its IMU stamps `imu_late_s` late."""
    from dataclasses import replace

    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader

    with BagReader(src) as source, BagWriter(dst) as out:
        tf = source.static_transforms()
        out.write_static_transforms([StaticTransform("base_link", c, tf.lookup("base_link", c))
                                     for c in ("lidar_link", "imu_link")], source.start_ns)
        for topic, record in source.records(["/points", "/imu", "/odom"]):
            if topic == "/points":
                log_ns = int(record.point_stamps_ns.max()) + 5_000_000
            else:
                log_ns = record.stamp_ns + 1_000_000
            if topic == "/imu":
                record = replace(record, stamp_ns=record.stamp_ns + int(imu_late_s * 1e9))
            out.write(topic, record, log_ns)
    return dst


@pytest.fixture(scope="module")
def run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 8.0, 2)


def test_odometry_names_an_imu_half_a_second_late_against_the_log_times(run, tmp_path):
    from slam.cli import odometry_app

    runs = {}
    for name, late_s in (("late", 0.5), ("same", 0.0)):
        bag = live_bag(run / "bag", tmp_path / name, late_s)
        result = runner.invoke(odometry_app, [str(bag), "-o", str(tmp_path / f"odo_{name}"),
                                              "--ground-truth", str(run / "ground_truth.tum")])
        assert result.exit_code == 0, result.output
        runs[name] = json.loads((tmp_path / f"odo_{name}" / "summary.json").read_text())
    assert runs["late"]["warnings"] == [
        "/imu's stamps run 0.50 s late against /points's by the bag's log times (IMU samples logged -499 ms from their "
        "stamps, sweeps +5 ms from their last point): they are fused that far apart; orchard-calibrate measures the "
        "offset (max_time_offset_s: 0.7 in its --config), --calibration applies it"]
    assert runs["same"]["warnings"] == []
    assert runs["late"]["ate_rmse_m"] > 2 * runs["same"]["ate_rmse_m"]  # 0.0276 against 0.0079 m


def test_an_early_imu_is_named_early_and_log_times_equal_to_the_stamps_tell_nothing(run, tmp_path):
    from datasets.bag_clocks import clocks_apart_note
    from datasets.bags import BagReader

    with BagReader(live_bag(run / "bag", tmp_path / "early", -0.5)) as reader:
        assert clocks_apart_note(reader, "/points", "/imu").startswith("/imu's stamps run 0.50 s early against /points's")
    with BagReader(run / "bag") as reader:  # the simulator logs every message at its stamp
        assert clocks_apart_note(reader, "/points", "/imu") is None
