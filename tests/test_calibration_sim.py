"""Calibration on the simulator's `calibration` scenario (30 s: still, spins both ways on a slope,
the start of the figure-eights) against its truth. The other sensor's poses are the ground truth
here, so that these tests measure the estimation; benchmarks/calibration.py runs the whole chain
(LiDAR-only odometry included) on the full scenario."""

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from calibration.config import CalibrationConfig
from calibration.pipeline import calibrate
from datasets.records import Trajectory
from datasets.trajectory_io import read_tum
from datasets.transforms import from_xyz_quat_xyzw

OFFSET_S = 0.012  # IMU stamps late by 12 ms: the calibration must say -0.012


def _truth(folder):
    ext = yaml.safe_load((folder / "world.yaml").read_text())["extrinsics"]
    return np.linalg.inv(np.array(ext["T_base_lidar_link"])) @ np.array(ext["T_base_imu_link"]), np.array(ext["T_base_imu_link"])


def _lidar_poses(folder, jitter_m=0.0, jitter_rad=0.0, seed=0) -> Trajectory:
    gt = read_tum(folder / "ground_truth_lidar_link.tum")
    keep = np.arange(0, len(gt), 20)  # 10 Hz, like the LiDAR
    poses = gt.poses[keep].copy()
    rng = np.random.default_rng(seed)
    poses[:, :3, 3] += rng.normal(0, jitter_m, (len(keep), 3))
    poses[:, :3, :3] = poses[:, :3, :3] @ Rotation.from_rotvec(rng.normal(0, jitter_rad, (len(keep), 3))).as_matrix()
    return Trajectory(gt.stamps_ns[keep], poses, "map", "lidar_link")


def _rotation_error_deg(T, T_true):
    return float(np.degrees(np.linalg.norm(Rotation.from_matrix(T[:3, :3].T @ T_true[:3, :3]).as_rotvec())))


@pytest.fixture(scope="module")
def exact():
    from datasets.sim import cached_run

    folder = cached_run("calibration", 30.0, 0, imu={"time_offset_s": OFFSET_S, "noise": False})
    return folder, calibrate(folder / "bag", trajectory=_lidar_poses(folder))


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    from datasets.sim import cached_run

    folder = cached_run("calibration", 30.0, 0, imu={"time_offset_s": OFFSET_S})
    out = tmp_path_factory.mktemp("calib")
    # LiDAR-odometry-like jitter: 1 cm, 2 mrad per pose
    return folder, calibrate(folder / "bag", out, trajectory=_lidar_poses(folder, 0.01, 0.002)), out


def test_exact_data_give_the_exact_extrinsic_and_offset(exact):
    folder, result = exact
    T_true, _ = _truth(folder)
    est = result.estimate
    assert _rotation_error_deg(est.T_lidar_imu, T_true) < 1e-3
    np.testing.assert_allclose(est.T_lidar_imu[:3, 3], T_true[:3, 3], atol=0.002)
    assert est.time_offset_s == pytest.approx(-OFFSET_S, abs=5e-5)
    np.testing.assert_allclose(est.gyro_bias_radps, 0.0, atol=1e-6)
    np.testing.assert_allclose(est.accel_bias_mps2, 0.0, atol=2e-3)


def test_noisy_errors_stay_within_three_reported_sigmas(noisy):
    folder, result, _ = noisy
    T_true, _ = _truth(folder)
    est, sigma = result.estimate, result.summary["sigma"]
    err = Rotation.from_matrix(est.T_lidar_imu[:3, :3] @ T_true[:3, :3].T).as_rotvec()  # LiDAR frame
    for i, s in enumerate(sigma["rotation_deg"]):
        if s != "unobservable":
            assert abs(np.degrees(err[i])) <= 3 * s + 0.02
    assert _rotation_error_deg(est.T_lidar_imu, T_true) <= 0.5
    for i, s in enumerate(sigma["translation_m"]):
        if s != "unobservable":
            assert abs(est.T_lidar_imu[i, 3] - T_true[i, 3]) <= 3 * s + 0.002


def test_the_gyro_noise_alone_leaves_the_offset_within_three_sigmas():
    from calibration.inputs import load
    from calibration.rotation import HandEye, offset_sigma_s
    from datasets.sim import cached_run

    folder = cached_run("calibration", 30.0, 0, imu={"time_offset_s": OFFSET_S})
    T_true, _ = _truth(folder)
    inputs = load(folder / "bag", CalibrationConfig(), trajectory=_lidar_poses(folder))
    fit = HandEye(inputs.poses, inputs.imu, 1.0, 0.2).fit(T_true[:3, :3], 0.0, 3.0)
    sigma_s = offset_sigma_s(fit)
    assert 5e-4 < sigma_s < 5e-3  # spins on a slope: a few ms from 30 s of a noisy MEMS gyro
    assert abs(fit.time_offset_s + OFFSET_S) <= 3 * sigma_s


def test_the_offset_sigma_covers_the_spread_a_noisy_gyro_gives():
    # The offset's column in the hand-eye jacobian is built from the gyro, and its noise used to
    # count as information: with a gyro 6x noisier than the simulator's MEMS the claimed sigma was
    # 2.4x smaller than the spread over noise realisations; now 1.3x.
    from dataclasses import replace

    from calibration.inputs import load
    from calibration.rotation import HandEye, offset_sigma_s
    from datasets.sim import cached_run

    folder = cached_run("calibration", 30.0, 0, imu={"time_offset_s": OFFSET_S, "noise": False})
    T_true, _ = _truth(folder)
    inputs = load(folder / "bag", CalibrationConfig(), trajectory=_lidar_poses(folder))
    clean = inputs.imu
    assert HandEye(inputs.poses, clean, 1.0, 0.2, 0.5).offset_signal_share(T_true[:3, :3], -OFFSET_S) == pytest.approx(1.0, abs=0.05)  # windows differ: 0.98
    errors, sigmas = [], []
    for seed in range(12):
        noise = np.random.default_rng(seed).normal(0, 0.03 * np.sqrt(clean.rate_hz), clean.gyro_radps.shape)
        fit = HandEye(inputs.poses, replace(clean, gyro_radps=clean.gyro_radps + noise), 1.0, 0.2, 0.5).fit(T_true[:3, :3], 0.0, 3.0)
        errors.append(fit.time_offset_s + OFFSET_S)
        sigmas.append(offset_sigma_s(fit))
    spread, sigma = float(np.sqrt(np.mean(np.square(errors)))), float(np.median(sigmas))
    assert 0.5 * sigma <= spread <= 1.6 * sigma


def test_the_offset_bound_of_a_sinusoidal_turn_is_the_textbook_one():
    # rate A sin(2 pi f t) about z over whole periods: information T (2 pi f A)^2 / 2 / density^2
    from calibration.observability import offset_bound_s

    t = np.arange(0.0, 20.0 + 1e-9, 0.005)
    A, f, density = 0.8, 0.5, 0.005
    angle = -A / (2 * np.pi * f) * np.cos(2 * np.pi * f * t)
    R = Rotation.from_rotvec(np.outer(angle, [0.0, 0.0, 1.0])).as_matrix()
    expected = density / (2 * np.pi * f * A * np.sqrt(20.0 / 2))
    assert offset_bound_s(t, R, density) == pytest.approx(expected, rel=0.01)


def test_the_offset_spread_stays_near_the_gyros_cramer_rao_bound():
    # The bound takes every gyro sample's angular acceleration along the exact motion; the 0.5 s
    # increments against 10 Hz poses come within 1.22x of it over 40 realisations of the
    # simulator's MEMS noise (30 s: 2.60 ms against 2.14 ms; 145 s seeds 0-4: bound 1.92-1.96 ms,
    # so 1 ms is beyond this gyro whatever the estimator), and the reported sigma says so.
    from dataclasses import replace

    from calibration.inputs import load
    from calibration.observability import offset_bound_s
    from calibration.rotation import HandEye, offset_sigma_s
    from datasets.sim import cached_run

    density = 0.005  # rad/s/sqrt(Hz), the simulator's default gyro
    folder = cached_run("calibration", 30.0, 0, imu={"time_offset_s": OFFSET_S, "noise": False})
    T_true, _ = _truth(folder)
    inputs = load(folder / "bag", CalibrationConfig(), trajectory=_lidar_poses(folder))
    clean = inputs.imu
    gt = read_tum(folder / "ground_truth_imu_link.tum")
    bound = offset_bound_s((gt.stamps_ns - gt.stamps_ns[0]) * 1e-9, gt.poses[:, :3, :3], density)
    errors, sigmas = [], []
    for seed in range(40):
        noise = np.random.default_rng(seed).normal(0, density * np.sqrt(clean.rate_hz), clean.gyro_radps.shape)
        fit = HandEye(inputs.poses, replace(clean, gyro_radps=clean.gyro_radps + noise), 1.0, 0.2, 0.5).fit(T_true[:3, :3], 0.0, 3.0)
        errors.append(fit.time_offset_s + OFFSET_S)
        sigmas.append(offset_sigma_s(fit))
    spread = float(np.sqrt(np.mean(np.square(errors))))
    assert 1.5e-3 < bound < 3e-3
    assert 0.9 * bound <= spread <= 1.35 * bound
    assert 0.8 * spread <= float(np.median(sigmas)) <= 1.25 * spread


def _trailing_poses(folder, c_s2: float) -> Trajectory:
    """True 10 Hz poses turned by -c_s2 * (angular acceleration): poses that lag behind every
    change of the rate and catch up once it is steady, as the LiDAR-only odometry's do."""
    gt = read_tum(folder / "ground_truth_lidar_link.tum")
    t, R = gt.stamps_ns * 1e-9, gt.poses[:, :3, :3]
    rate = Rotation.from_matrix(np.einsum("kji,kjl->kil", R[:-1], R[1:])).as_rotvec() / np.diff(t)[:, None]
    alpha = np.gradient(np.vstack([rate, rate[-1:]]), t, axis=0)
    keep = np.arange(0, len(gt), 20)
    poses = gt.poses[keep].copy()
    poses[:, :3, :3] = poses[:, :3, :3] @ Rotation.from_rotvec(-c_s2 * alpha[keep]).as_matrix()
    return Trajectory(gt.stamps_ns[keep], poses, "map", "lidar_link")


def test_poses_that_trail_the_rate_changes_do_not_move_the_offset():
    # Increments of 0.1 s see the offset only as the small rate change across them, the same size
    # as this error: it moved the offset by 4.8 ms. Over 0.5 s the rate change is large and the
    # error, which vanishes once the rate is steady, counts for 0.8 ms.
    from datasets.sim import cached_run

    folder = cached_run("calibration", 30.0, 0, imu={"time_offset_s": OFFSET_S})
    true = calibrate(folder / "bag", trajectory=_lidar_poses(folder)).estimate.time_offset_s
    trailing = calibrate(folder / "bag", trajectory=_trailing_poses(folder, 0.01)).estimate.time_offset_s
    assert abs(trailing - true) < 1e-3


def test_spinning_on_a_slope_leaves_the_vertical_lever_arm_unobservable_and_at_the_prior(noisy):
    folder, result, _ = noisy
    T_true, _ = _truth(folder)
    assert result.summary["sigma"]["translation_m"][2] == "unobservable"
    assert "vertical lever arm" in result.summary["unobservable"]["translation_z"]
    assert result.summary["prior_source"] == "/tf_static"
    # the held direction is the prior's (here /tf_static carries the truth), not a fitted number
    assert result.estimate.T_lidar_imu[2, 3] == pytest.approx(T_true[2, 3], abs=0.01)
    assert any("kerb" in line for line in result.summary["motion_checklist"])


def test_files_follow_the_issue_and_feed_the_odometry(noisy):
    from slam.extrinsics import read_calibration

    folder, result, out = noisy
    doc = yaml.safe_load((out / "calibration.yaml").read_text())
    T = from_xyz_quat_xyzw(doc["T_lidar_imu"]["xyz"], doc["T_lidar_imu"]["q_xyzw"])
    np.testing.assert_allclose(T, result.estimate.T_lidar_imu, atol=1e-6)
    assert doc["time_offset_s"] == pytest.approx(result.estimate.time_offset_s, abs=1e-6)
    assert doc["sigma"]["translation_m"][2] == "unobservable"
    assert doc["excitation"]["translation"]["z"]["status"] == "low" and "drive" in doc["excitation"]["translation"]["z"]
    _, T_base_imu_true = _truth(folder)
    T_base = from_xyz_quat_xyzw(doc["T_base_imu"]["xyz"], doc["T_base_imu"]["q_xyzw"])
    assert np.linalg.norm(T_base[:3, 3] - T_base_imu_true[:3, 3]) < 0.05
    joint = (out / "urdf_joint.xml").read_text()
    assert '<parent link="lidar_link"/>' in joint and '<child link="imu_link"/>' in joint
    line = (out / "static_transform.txt").read_text().split()
    assert line[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
    assert line[line.index("--frame-id") + 1] == "lidar_link" and line[line.index("--child-frame-id") + 1] == "imu_link"
    cal = read_calibration(out / "calibration.yaml")
    np.testing.assert_allclose(cal.T_lidar_imu, T, atol=1e-6)
    assert cal.time_offset_s == doc["time_offset_s"]


def test_planar_rows_keep_the_initial_guess_where_they_cannot_see():
    from datasets.sim import cached_run

    folder = cached_run("orchard-rows", 30.0, 1, world={"row_length_m": 8.0}, tf_static={"mode": "omit"},
                        mount={"imu_in_lidar_rpy_rad": [np.pi, 0.0, np.pi / 2]}, imu={"time_offset_s": -0.007})
    T_true, _ = _truth(folder)
    guess = T_true.copy()
    guess[:3, :3] = Rotation.from_rotvec([0.0, 0.0, np.radians(2.0)]).as_matrix() @ T_true[:3, :3]  # 2 deg off in yaw
    guess[:3, 3] += [0.03, -0.02, 0.05]
    q = Rotation.from_matrix(guess[:3, :3]).as_quat()
    text = ",".join(f"{v:.9f}" for v in [*guess[:3, 3], *q])
    result = calibrate(folder / "bag", config=CalibrationConfig(), trajectory=_lidar_poses(folder, 0.005, 0.001), initial_guess=text)
    s = result.summary
    assert s["prior_source"] == "--initial-guess"
    assert s["sigma"]["translation_m"][2] == "unobservable"
    # one slow headland turn: the vertical lever arm and what the turn cannot show stay at the guess
    assert result.estimate.T_lidar_imu[2, 3] == pytest.approx(guess[2, 3], abs=1e-6)
    for axis in ("x", "y", "z"):
        if s["sigma"]["rotation_deg"]["xyz".index(axis)] == "unobservable":
            assert f"rotation_{axis}" in s["unobservable"]
    assert _rotation_error_deg(result.estimate.T_lidar_imu, T_true) <= 2.5
    # an offset the turn does not determine is the prior's (none: the IMU's stamps as they are), never a fitted number
    if s["sigma"]["time_offset_s"] == "unobservable":
        assert result.estimate.time_offset_s == 0.0 and "time offset" in s["kept_prior_for"]
    else:
        assert abs(result.estimate.time_offset_s - -0.007) < 3 * s["sigma"]["time_offset_s"]


def test_the_rotation_bound_of_a_sinusoidal_turn_is_the_textbook_one():
    # rate A sin(2 pi f t) about z, the IMU on the axis: the gyro sees a tilt of the mount through
    # the rate (w x phi), information T A^2 / 2 / density^2 about x and y; the specific force is
    # gravity alone, constant in the IMU frame, so its bias takes whatever a tilt would show there;
    # nothing shows a rotation about the turn's own axis
    from calibration.observability import rotation_bound_rad

    t = np.arange(0.0, 20.0 + 1e-9, 0.005)
    A, f, density = 0.8, 0.5, 0.005
    angle = -A / (2 * np.pi * f) * np.cos(2 * np.pi * f * t)
    R = Rotation.from_rotvec(np.outer(angle, [0.0, 0.0, 1.0])).as_matrix()
    bound = rotation_bound_rad(t, R, np.zeros((len(t), 3)), np.eye(3), density, 0.02)
    expected = density / (A * np.sqrt(20.0 / 2))
    assert bound[:2] == pytest.approx([expected, expected], rel=0.01)
    assert bound[2] > 1.0  # unbounded, not zero


def test_the_rotation_spread_stays_near_the_imus_cramer_rao_bound():
    # Exact 10 Hz poses of the 30 s drive, 16 realisations of the simulator's MEMS noise on gyro and
    # accelerometer: the fitted rotation spreads as the bound says an efficient estimator would
    # (measured norm 0.334 deg RMS against 0.362; per axis 0.115 / 0.094 / 0.299 against 0.088 /
    # 0.085 / 0.340: about the turns' axis only the accelerations see it), and the reported sigmas
    # say so (median 0.078 / 0.079 / 0.320 deg). Over 145 s the bound is 0.10-0.11 deg: the 0.1 deg
    # target is at the IMU's floor.
    from dataclasses import replace

    from calibration.estimate import estimate
    from calibration.inputs import load
    from calibration.observability import rotation_bound_rad
    from datasets.sim import cached_run

    gyro_density, accel_density = 0.005, 0.02  # the simulator's defaults
    folder = cached_run("calibration", 30.0, 0, imu={"time_offset_s": OFFSET_S, "noise": False})
    T_true, _ = _truth(folder)
    config = CalibrationConfig()
    inputs = load(folder / "bag", config, trajectory=_lidar_poses(folder))
    clean = inputs.imu
    gt = read_tum(folder / "ground_truth_imu_link.tum")
    bound = rotation_bound_rad((gt.stamps_ns - gt.stamps_ns[0]) * 1e-9, gt.poses[:, :3, :3], gt.poses[:, :3, 3],
                               T_true[:3, :3], gyro_density, accel_density)
    root_hz = np.sqrt(clean.rate_hz)
    errors, sigmas = [], []
    for seed in range(16):
        rng = np.random.default_rng(seed)
        imu = replace(clean, gyro_radps=clean.gyro_radps + rng.normal(0, gyro_density * root_hz, clean.gyro_radps.shape),
                      accel_mps2=clean.accel_mps2 + rng.normal(0, accel_density * root_hz, clean.accel_mps2.shape))
        est = estimate(inputs.poses, imu, np.eye(4), config)  # an identity prior: nothing held at the truth
        errors.append(Rotation.from_matrix(est.T_lidar_imu[:3, :3] @ T_true[:3, :3].T).as_rotvec())
        sigmas.append(est.observability.rotation.sigma)
    spread = np.sqrt(np.mean(np.square(errors), axis=0))
    claimed = np.median(sigmas, axis=0)
    assert np.radians(0.3) < np.linalg.norm(bound) < np.radians(0.45)
    assert 0.75 * np.linalg.norm(bound) <= np.linalg.norm(spread) <= 1.3 * np.linalg.norm(bound)
    assert 0.75 * np.linalg.norm(spread) <= np.linalg.norm(claimed) <= 1.3 * np.linalg.norm(spread)
    assert np.all(claimed >= 0.6 * spread)
