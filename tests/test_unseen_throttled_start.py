"""A LiDAR-inertial start on a slow LiDAR: the 20 s orchard-rows bag (seed 0) with every 8th sweep
kept (1.25 Hz) and its IMU. The sweeps at 0.1, 0.9 and 1.7 s stand still; the robot sets off at
2.04 s (1.23 m/s^2), so the IMU's 0.5 s before the sweep at 2.5 s holds the drive-off, which a steady
IMU cannot tell from rest. Before, that window was taken for a static start on the registrations at
rest before it, its acceleration for gravity: the run went tilted by 7.1 deg (6.9 mean). On a 7 m/s
drive so throttled (32 beams, IMU and wheels) the smoother then reset on 14 of 38 sweeps (implausible
IMU bias), ATE 38.6 m, and the warning asked whether the IMU was in rad/s and m/s^2."""

import numpy as np
import pytest

EVERY = 8
END_S = 12.0


@pytest.fixture(scope="module")
def throttled(tmp_path_factory):
    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader
    from datasets.sim import cached_run

    from datasets.trajectory_io import read_tum

    folder = cached_run("orchard-rows", 20.0, 0)
    end_ns = read_tum(folder / "ground_truth.tum").stamps_ns[0] + int(END_S * 1e9)
    bag = tmp_path_factory.mktemp("throttled") / "bag"
    with BagReader(folder / "bag") as reader, BagWriter(bag, fmt="ros2") as writer:
        n = 0
        for topic, record in reader.records(["/points", "/imu", "/tf_static"]):
            if topic != "/tf_static" and record.stamp_ns > end_ns:
                continue
            if topic == "/tf_static":
                writer.write_static_transforms(record, 0)
            elif topic == "/imu":
                writer.write(topic, record)
            else:
                if n % EVERY == 0:
                    writer.write(topic, record)
                n += 1
    return bag, folder / "ground_truth.tum"


def test_a_drive_off_between_slow_sweeps_starts_level_from_the_sweeps_at_rest(throttled):
    from datasets.trajectory_io import read_tum
    from slam.map_pipeline import poses_at
    from slam.pipeline import run_odometry

    bag, gt = throttled
    result = run_odometry(bag, ground_truth=gt)
    _, truth = poses_at(read_tum(gt), result.trajectory.stamps_ns, 10**9)
    up = np.degrees(np.arccos(np.clip((result.trajectory.poses[:, 2, :3] * truth[:, 2, :3]).sum(axis=1), -1, 1)))
    assert result.mode == "lio" and any("initialised from a static start" in e for e in result.events)
    assert result.summary["resets"] == 0 and not result.summary["warnings"]
    # Measured: ATE 0.0337 m (0.0367 before), tilt at most 0.56 deg (7.14 before)
    assert result.summary["ate_rmse_m"] < 0.05
    assert up.max() < 1.0
