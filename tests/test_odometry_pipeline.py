"""run_odometry and orchard-odometry on bags: a short simulated orchard run against its ground truth,
and the one-line errors for bad input."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import copy_sim_bag
from datasets.bag_writer import BagWriter
from datasets.records import ImuSample, LidarScan
from slam.config import OdometryConfig
from slam.errors import EmptyScanError, ExtrinsicsError, NoImuDataError, SlamError
from slam.pipeline import run_odometry

ROOT = Path(__file__).resolve().parents[1]
T0_NS = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def sim_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)


@pytest.fixture(scope="module")
def lio_result(sim_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("odometry")
    return run_odometry(sim_run / "bag", out, ground_truth=sim_run / "ground_truth.tum"), out


def test_a_short_simulated_orchard_run_is_tracked_within_two_centimetres_ate(lio_result):
    # measured ATE 0.0140 m, scan-to-scan RPE 0.0049 m over 200 scans; without the IMU (wheels as
    # the guess) 0.0225 m and 0.0199 m, which the bounds refuse (the RPE's 0.02 before did not)
    result, _ = lio_result
    assert result.mode == "lio" and len(result.trajectory) == 200  # 20 s at 10 Hz
    assert result.metrics["ate"]["rmse_m"] < 0.02
    assert result.metrics["rpe_frame"]["trans_rmse_m"] < 0.01
    assert result.summary["resets"] == 0
    assert any("static start" in e for e in result.events)


def test_the_run_names_its_topics_and_extrinsic_sources(lio_result):
    result, _ = lio_result
    assert result.topics == {"lidar": "/points", "imu": "/imu", "odom": "/odom"}
    assert result.extrinsics == {"T_base_lidar": "/tf_static", "T_base_imu": "/tf_static"}
    assert result.base_frame == "base_link"


def test_the_results_folder_holds_the_design_files(lio_result):
    from datasets.pcd import read_pcd
    from datasets.trajectory_io import read_kitti, read_tum

    result, out = lio_result
    for name in ("trajectory.tum", "trajectory.kitti", "trajectory_imu_rate.tum", "biases.csv", "diagnostics.csv",
                 "map.pcd", "trajectory.png"):
        assert (out / name).is_file(), name
    assert (out / "trajectory.tum").read_text().splitlines()[0] == "# frame: base_link"
    assert len(read_tum(out / "trajectory.tum")) == len(result.trajectory)
    # The files hold the run's own poses, biases and map, not just a header.
    kitti = read_kitti(out / "trajectory.kitti", stamps_ns=result.trajectory.stamps_ns, frame="base_link")
    np.testing.assert_allclose(kitti.poses, result.trajectory.poses, atol=1e-6)
    biases = np.loadtxt(out / "biases.csv", delimiter=",", skiprows=1)
    assert len(biases) == len(result.trajectory)
    np.testing.assert_allclose(biases[:, 1:4], result.biases["gyro_radps"], atol=1e-8)
    np.testing.assert_allclose(biases[:, 4:7], result.biases["accel_mps2"], atol=1e-8)
    cloud = read_pcd(out / "map.pcd")
    cloud = np.column_stack([cloud[c] for c in "xyz"]).astype(float)
    positions = result.trajectory.poses[:, :3, 3]
    nearest_m = np.sqrt(((cloud[:, None, :] - positions[None, ::10, :]) ** 2).sum(axis=2)).min(axis=1)
    assert len(cloud) > 10_000 and nearest_m.max() < OdometryConfig().scan.max_range_m + 2.0  # the map forgets beyond it
    imu_rate = read_tum(out / "trajectory_imu_rate.tum")
    assert np.median(np.diff(imu_rate.stamps_ns)) == pytest.approx(5e6, rel=0.01)  # the 200 Hz IMU
    header = (out / "diagnostics.csv").read_text().splitlines()[0]
    assert header.startswith("stamp_s,mode,points,icp_iterations,correspondences,threshold_m,correction_m,translation_ratio")
    iterations = np.loadtxt(out / "diagnostics.csv", delimiter=",", skiprows=1, usecols=3)
    # From the IMU's prediction the refinement converges in a few steps (measured: median 3, max 5
    # of 200 scans), never at the cap, which would mean a registration that did not converge.
    assert 2 <= np.median(iterations) <= 4
    assert iterations.max() < OdometryConfig().icp.refine_iterations


def test_without_wheel_odometry_and_without_imu_the_run_stays_within_four_centimetres(sim_run):
    # measured ATE: no wheels 0.0207 m over 20 s, LiDAR-only 0.0250 m over the first 10 s
    gt = sim_run / "ground_truth.tum"
    no_wheels = run_odometry(sim_run / "bag", config=OdometryConfig(use_wheel_odometry=False), ground_truth=gt)
    lidar_only = run_odometry(sim_run / "bag", config=OdometryConfig(use_imu=False, use_wheel_odometry=False),
                              ground_truth=gt, end_s=10.0)
    assert no_wheels.topics["odom"] is None and no_wheels.metrics["ate"]["rmse_m"] < 0.035
    assert lidar_only.mode == "lidar" and lidar_only.metrics["ate"]["rmse_m"] < 0.04
    assert lidar_only.warnings == ["IMU not used (use_imu: false): LiDAR-only odometry (constant-velocity model)"]


def scan(k: int, rng, n_points: int = 2000, frame: str = "lidar_link") -> LidarScan:
    stamp = T0_NS + k * 100_000_000
    pts = rng.uniform(-10, 10, (n_points, 3))
    return LidarScan(stamp, pts, stamp + np.sort(rng.integers(0, 100_000_000, n_points)), frame)


def imu(t_ns: int) -> ImuSample:
    return ImuSample(t_ns, np.zeros(3), np.array([0.0, 0.0, 9.81]), "imu_link")


def write_bag(path: Path, scans=(), imus=(), static=()):
    with BagWriter(path) as writer:
        if static:
            writer.write_static_transforms(list(static), T0_NS)
        for rec in sorted([*scans, *imus], key=lambda r: r.stamp_ns):
            writer.write("/points" if isinstance(rec, LidarScan) else "/imu", rec)
    return path


def test_a_bag_without_a_lidar_topic_is_rejected_by_name(tmp_path):
    bag = write_bag(tmp_path / "imu_only", imus=[imu(T0_NS + k * 5_000_000) for k in range(20)])
    with pytest.raises(SlamError, match=r"no LiDAR \(PointCloud2\) topic in .*imu_only \(topics: /imu\)"):
        run_odometry(bag)


def test_imu_messages_outside_the_scans_are_an_error_naming_the_topic_and_span(tmp_path):
    from datasets.records import StaticTransform

    rng = np.random.default_rng(0)
    tf = [StaticTransform("base_link", "lidar_link", np.eye(4)), StaticTransform("base_link", "imu_link", np.eye(4))]
    late = [imu(T0_NS + 5_000_000_000 + k * 5_000_000) for k in range(20)]
    bag = write_bag(tmp_path / "late_imu", scans=[scan(k, rng) for k in range(3)], imus=late, static=tf)
    with pytest.raises(NoImuDataError, match=r"no IMU messages on /imu within the LiDAR scans \(\d+\.\d{3}-\d+\.\d{3} s\)"):
        run_odometry(bag)
    with pytest.raises(NoImuDataError, match=r"no IMU messages on /imu in the chosen time range"):
        run_odometry(bag, end_s=1.0)


def test_a_missing_imu_extrinsic_is_an_error_naming_the_frames(tmp_path):
    rng = np.random.default_rng(1)
    bag = write_bag(tmp_path / "no_tf", scans=[scan(k, rng) for k in range(2)], imus=[imu(T0_NS + 1_000_000)])
    with pytest.raises(ExtrinsicsError, match=r"no extrinsic for the imu frame 'imu_link' relative to 'lidar_link'"):
        run_odometry(bag)


def test_a_run_whose_scans_all_lack_points_is_an_error_naming_the_first(tmp_path):
    empty = [LidarScan(T0_NS + k * 100_000_000, np.zeros((0, 3)), np.zeros(0, np.int64), "lidar_link") for k in range(3)]
    bag = write_bag(tmp_path / "empty", scans=empty)
    with pytest.raises(EmptyScanError, match=r"^no scan on /points has enough usable points: scan at 1700000000.000 s "
                                             r"has 0 usable points \(need 50 within 1.0-60.0 m\)$"):
        run_odometry(bag, config=OdometryConfig(use_imu=False))


def copy_with_empty_sweeps(src: Path, dst: Path, emptied: set[int]) -> Path:
    """The bag with the sweeps numbered in `emptied` left without points (a blinded or dropped-out sensor)."""
    import dataclasses

    sweeps = iter(range(10**9))

    def edit(topic, rec):
        if topic == "/points" and next(sweeps) in emptied:
            rec = dataclasses.replace(rec, points=np.zeros((0, 3)), point_stamps_ns=np.zeros(0, np.int64),
                                      intensity=None, ring=None)
        return [(topic, rec)]

    return copy_sim_bag(src, dst, edit)


def test_sweeps_without_points_mid_run_are_skipped_and_named_and_the_run_stays_on_track(sim_run, lio_result, tmp_path):
    # Four sweeps lost while the robot drives (at 6 s and 15 s): their IMU samples carry the
    # estimate to the next sweep. Measured ATE 0.01344 m untouched, 0.01422 m blinded (+0.8 mm);
    # with the lost sweeps' IMU samples dropped instead 0.01508 m (+1.6 mm).
    bag = copy_with_empty_sweeps(sim_run / "bag", tmp_path / "blinded", {60, 61, 62, 150})
    result = run_odometry(bag, tmp_path / "out", ground_truth=sim_run / "ground_truth.tum")
    untouched, _ = lio_result
    skipped = [w for w in result.warnings if "skipped" in w]
    assert len(skipped) == 1 and skipped[0].startswith("4 scans on /points skipped, too few usable points (first: scan at ")
    assert len(result.trajectory) == len(untouched.trajectory) - 4
    assert result.metrics["ate"]["rmse_m"] < untouched.metrics["ate"]["rmse_m"] + 0.0012
    from datasets.trajectory_io import read_tum

    written = read_tum(tmp_path / "out" / "trajectory.tum")  # the run's own poses, the lost sweeps left out
    assert written.stamps_ns.tolist() == result.trajectory.stamps_ns.tolist()
    np.testing.assert_allclose(written.poses, result.trajectory.poses, atol=1e-6)


def test_the_command_reports_bad_input_in_one_line_with_exit_status_one(tmp_path):
    exe = Path(sys.executable).parent / "orchard-odometry"
    done = subprocess.run([str(exe), str(tmp_path / "missing.bag"), "-o", str(tmp_path / "out")],
                          capture_output=True, text=True)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert lines == [f"orchard-odometry: error: {tmp_path / 'missing.bag'}: no such file or folder"]


def _still_scans(rng, count: int):
    """Scans of one fixed random cloud (the sensor at rest), for runs whose warnings are checked."""
    pts = rng.uniform(-10, 10, (2000, 3))
    firing = np.linspace(0, 99_000_000, 2000).astype(np.int64)  # a sweep's points are fired over 0.1 s
    return [LidarScan(T0_NS + k * 100_000_000, pts, T0_NS + k * 100_000_000 + firing, "lidar_link")
            for k in range(count)]


def test_scans_without_per_point_time_are_named_as_not_deskewed(tmp_path):
    still = _still_scans(np.random.default_rng(3), 3)
    one_time = tmp_path / "one_time"
    with BagWriter(one_time) as writer:  # a time field that gives every point the sweep's time
        for rec in still:
            writer.write("/points", LidarScan(rec.stamp_ns, rec.points, np.full(len(rec.points), rec.stamp_ns), rec.frame))
    run = run_odometry(one_time, config=OdometryConfig(use_imu=False))
    assert run.warnings[0] == "the scans on /points give every point of a sweep the same time: sweeps are not deskewed"

    bag = tmp_path / "xyzi"
    with BagWriter(bag, lidar_layout="xyzi") as writer:
        for rec in _still_scans(np.random.default_rng(3), 3):
            writer.write("/points", rec)
    run = run_odometry(bag, config=OdometryConfig(use_imu=False))
    assert run.warnings == ["the scans on /points carry no per-point time: sweeps are not deskewed",
                            "IMU not used (use_imu: false): LiDAR-only odometry (constant-velocity model)"]


def test_without_imu_the_warning_names_wheel_odometry_as_the_motion_guess(tmp_path):
    from datasets.records import WheelOdometry

    bag = tmp_path / "wheels"
    scans = _still_scans(np.random.default_rng(4), 3)
    with BagWriter(bag) as writer:
        for k in range(31):
            writer.write("/odom", WheelOdometry(T0_NS + k * 10_000_000, np.eye(4)))
        for rec in scans:
            writer.write("/points", rec)
    run = run_odometry(bag, config=OdometryConfig(use_imu=False))
    assert run.topics["odom"] == "/odom"
    assert run.warnings == ["IMU not used (use_imu: false): LiDAR-only odometry (wheel odometry as the motion guess)"]


def test_a_one_scan_run_is_scored_and_a_ground_truth_of_another_body_is_named(tmp_path):
    bag = tmp_path / "one"
    with BagWriter(bag) as writer:
        writer.write("/points", _still_scans(np.random.default_rng(5), 1)[0])
    gt = tmp_path / "gt.tum"
    gt.write_text(f"# frame: base_link\n{(T0_NS + 99_000_000) * 1e-9:.9f} 1 2 0 0 0 0 1\n")  # at the sweep's end
    run = run_odometry(bag, tmp_path / "out", config=OdometryConfig(use_imu=False), ground_truth=gt)
    assert run.base_frame == "lidar_link" and len(run.trajectory) == 1
    assert run.metrics["ate"]["rmse_m"] == pytest.approx(0.0, abs=1e-9)  # one pose: aligned by itself
    assert (tmp_path / "out" / "trajectory.png").is_file()
    assert run.warnings[-1] == (f"ground truth {gt} is the pose of 'base_link', the odometry's of 'lidar_link': "
                                "the figures compare two frames (set base_frame in the config, or give the mounts)")
    gt.write_text(f"# frame: lidar_link\n{(T0_NS + 99_000_000) * 1e-9:.9f} 1 2 0 0 0 0 1\n")
    assert not any("ground truth" in w for w in run_odometry(bag, config=OdometryConfig(use_imu=False),
                                                              ground_truth=gt).warnings)


@pytest.mark.parametrize("lead_s", [0.0, 0.2], ids=["at-set-off", "0.2s-before"])
def test_an_imu_that_starts_as_the_robot_drives_off_gives_a_moving_start(sim_run, lio_result, tmp_path, lead_s):
    # The IMU's first sample comes when the robot sets off (2.04 s), or 0.2 s before: over the first
    # IMU window the mean registered speed is low (about 0.17 / 0.06 m/s) while the speed at its end
    # is not (about 0.5 / 0.25 m/s). Both were taken for static starts; the first was reset 0.2 s
    # later (implausible IMU bias), ATE 0.01668 m against 0.01233 untouched.

    from datasets.trajectory_io import read_tum

    truth = read_tum(sim_run / "ground_truth.tum")
    speed = np.linalg.norm(np.diff(truth.positions_xyz, axis=0), axis=1) / (np.diff(truth.stamps_ns) * 1e-9)
    first_ns = int(truth.stamps_ns[np.argmax(speed > 0.05)]) - int(lead_s * 1e9)
    bag = copy_sim_bag(sim_run / "bag", tmp_path / "late_imu",
                       lambda topic, rec: [(topic, rec)] if topic != "/imu" or rec.stamp_ns >= first_ns else [])
    result = run_odometry(bag, ground_truth=sim_run / "ground_truth.tum")
    untouched, _ = lio_result
    assert result.summary["resets"] == 0 and any("initialised from a moving start" in e for e in result.events)
    assert result.metrics["ate"]["rmse_m"] < untouched.metrics["ate"]["rmse_m"] + 0.0015


def test_an_imu_that_stops_early_is_named_in_one_warning_and_the_run_goes_on(sim_run, lio_result, tmp_path):
    from datasets.bags import BagReader

    with BagReader(sim_run / "bag") as source:
        stop_ns = source.start_ns + 15_000_000_000
    bag = copy_sim_bag(sim_run / "bag", tmp_path / "imu_stops",
                       lambda topic, rec: [(topic, rec)] if topic != "/imu" or rec.stamp_ns < stop_ns else [])
    result = run_odometry(bag, ground_truth=sim_run / "ground_truth.tum")
    gaps = [w for w in result.warnings if "without IMU samples" in w]
    assert len(gaps) == 1 and gaps[0].endswith(": stepped LiDAR-only"), result.warnings
    count = int(gaps[0].split()[0])
    assert 45 <= count <= 51  # the last 5 s of sweeps at 10 Hz
    untouched, _ = lio_result
    assert result.metrics["ate"]["rmse_m"] < 2 * untouched.metrics["ate"]["rmse_m"]


def test_an_imu_topic_recorded_empty_is_named_in_the_lidar_only_warning(tmp_path):
    bag = tmp_path / "empty_imu"
    with BagWriter(bag) as writer:
        writer._connection("/imu", "sensor_msgs/msg/Imu")  # a driver that never published
        for rec in _still_scans(np.random.default_rng(5), 3):
            writer.write("/points", rec)
    run = run_odometry(bag)
    assert run.warnings == ["no IMU messages on /imu (recorded empty): LiDAR-only odometry (constant-velocity model)"]
