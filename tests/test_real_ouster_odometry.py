"""The Ouster SDK captures through `run_odometry`.

OS-1-128: 3 sweeps at 10 Hz (per-point `t`, uint32 ns from the sweep start), 30 IMU messages at
100 Hz, the sensor moving about 2.5 m/s along its x axis, `/tf_static` with the factory transforms.
The SDK's 3 reference poses (KITTI file, identity first) are of the os_sensor frame at the sweep
starts; the odometry's poses are at the sweep ends, a constant 0.1 s later, so the two are compared
pose k against pose k, relative to their first poses (the odometry levels its first pose with gravity).
OS-0-128: one sweep (780-880 ms) and 10 IMU messages (803-893 ms), all logged after the sweep.
"""

import numpy as np
import pytest

from datasets.bags import BagReader
from datasets.metrics import rpe
from datasets.records import Trajectory
from datasets.trajectory_io import read_kitti
from datasets.transforms import invert
from slam.pipeline import run_odometry
from tests.conftest import require_file

OS1_BAG = "OS-1-128_lb_n3_converted.bag"
OS1_POSES = "OS-1-128_v2.3.0_1024x10_lb_n3_poses_kitti.txt"
OS0_BAG = "OS-0-128-U1_converted.bag"
# The converted captures' log times are their header stamps: they cannot tell where the header lies.
UNTOLD_HEADER = ("/ouster/points: Ouster point times 't' read from a header stamp at the sweep's start; the log times "
                 "cannot tell (they are the header stamps): a driver that stamps the sweep's end needs "
                 "--lidar-header-stamp end")


@pytest.fixture(scope="module")
def ouster(shared_data):
    return require_file(shared_data / "ouster")


def imu_over_the_sweeps(bag) -> tuple[int, int]:
    """(IMU messages in the bag, those from 0.1 s before the first sweep's first point to the last
    sweep's last point): the samples the odometry can start from, counted from the bag itself."""
    with BagReader(bag) as reader:
        imu = np.array([r.stamp_ns for _, r in reader.records(["/ouster/imu"])])
        sweeps = [r.point_stamps_ns for _, r in reader.records(["/ouster/points"])]
    within = (imu >= sweeps[0].min() - 100_000_000) & (imu <= sweeps[-1].max())
    return len(imu), int(np.count_nonzero(within))


@pytest.fixture(scope="module")
def os1_run(ouster):
    return run_odometry(require_file(ouster / OS1_BAG))


@pytest.fixture(scope="module")
def os1_relative(os1_run, ouster):
    """(estimate, reference): Trajectory of T_first_k at the odometry's stamps, 3 poses each."""
    est = os1_run.trajectory
    ref = read_kitti(require_file(ouster / OS1_POSES), stamps_ns=est.stamps_ns, frame="os_sensor_0")
    relative = invert(est.poses[0]) @ est.poses
    return Trajectory(est.stamps_ns, relative, "os_sensor_0"), ref


def test_os1_sweeps_carry_per_point_time_across_the_tenth_of_a_second(ouster):
    with BagReader(require_file(ouster / OS1_BAG)) as reader:
        scans = [scan for _, scan in reader.records(["/ouster/points"])]
    assert len(scans) == 3
    for scan in scans:
        assert scan.deskewable
        span_s = (scan.point_stamps_ns.max() - scan.point_stamps_ns.min()) * 1e-9
        assert span_s == pytest.approx(0.1, abs=2e-3)
        assert scan.point_stamps_ns.min() == scan.stamp_ns


def test_os1_runs_over_its_three_sweeps_lidar_only_with_a_warning_and_tf_static_imu_extrinsic(os1_run, ouster):
    assert len(os1_run.trajectory) == 3
    assert os1_run.mode == "lidar"
    messages, usable = imu_over_the_sweeps(ouster / OS1_BAG)
    assert messages == 30  # 0.3 s at 100 Hz
    assert os1_run.warnings == [
        UNTOLD_HEADER, f"IMU coverage on /ouster/imu too short to initialise ({usable} samples over the scans): ran LiDAR-only"]
    assert os1_run.topics == {"lidar": "/ouster/points", "imu": "/ouster/imu", "odom": None}
    assert os1_run.base_frame == "os_sensor"  # the clouds are published in os_sensor, the base without base_link
    assert os1_run.extrinsics == {"T_base_lidar": "identity (sensor is the base)", "T_base_imu": "/tf_static"}
    assert os1_run.diagnostics["reset"].sum() == 0
    assert os1_run.diagnostics["degenerate"].sum() == 0


def test_os1_odometry_travels_in_the_reference_direction(os1_relative):
    est, ref = os1_relative
    d_est, d_ref = est.poses[-1, :3, 3], ref.poses[-1, :3, 3]
    cos = d_est @ d_ref / (np.linalg.norm(d_est) * np.linalg.norm(d_ref))
    assert np.degrees(np.arccos(min(cos, 1.0))) <= 2.0  # measured 1.2 deg
    # and as far: 0.4986 m against the reference's 0.4979 m
    assert np.linalg.norm(d_est) == pytest.approx(np.linalg.norm(d_ref), abs=0.01)


def test_os1_trajectory_matches_the_three_reference_poses_within_three_centimetres(os1_relative):
    # measured: end 0.0103 m, per sweep at most 0.0173 m and 0.080 deg
    est, ref = os1_relative
    end_error_m = float(np.linalg.norm(est.poses[-1, :3, 3] - ref.poses[-1, :3, 3]))
    per_sweep = rpe(est, ref, 1, unit="frames")
    assert end_error_m <= 0.03
    assert per_sweep["trans_max_m"] <= 0.03
    assert per_sweep["rot_max_deg"] <= 0.2


def test_os0_single_sweep_with_imu_only_after_it_runs_lidar_only_with_a_warning(ouster):
    result = run_odometry(require_file(ouster / OS0_BAG))
    assert len(result.trajectory) == 1
    assert result.mode == "lidar"
    messages, usable = imu_over_the_sweeps(ouster / OS0_BAG)
    assert (messages, usable) == (10, 8)  # 803-893 ms against the sweep's 780-880 ms: the last two after it
    assert result.warnings == [
        UNTOLD_HEADER, f"IMU coverage on /ouster/imu too short to initialise ({usable} samples over the scans): ran LiDAR-only"]
    assert result.extrinsics["T_base_imu"] == "/tf_static"
