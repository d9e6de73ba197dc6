"""LioOdometry on a synthetic orchard row: trunks, canopy and bumpy ground, an analytic trajectory,
IMU samples derived from it (with biases and noise) and sweeps skewed by the motion."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets.records import ImuSample, LidarScan
from datasets.transforms import from_xyz_rpy, invert
from slam.config import ImuConfig, OdometryConfig
from slam.deskew import deskew
from slam.errors import EmptyScanError
from slam.initialization import gravity_alignment, initialise
from slam.lio import LioOdometry
from slam.registration import ScanMatcher

G = 9.80665
GYRO_BIAS = np.array([0.003, -0.002, 0.001])
ACCEL_BIAS = np.array([0.05, -0.03, 0.02])
T_IMU_LIDAR = from_xyz_rpy(0.2, 0.0, 0.3, 0.01, -0.02, 0.03)


def orchard_points(rng, length_m):
    """(N, 3) world points: gently waving ground, rows of 0.1 m trunks every 1.5 m with canopies."""
    gx, gy = np.meshgrid(np.arange(-10, length_m + 10, 0.2), np.arange(-8, 8, 0.2))
    parts = [np.column_stack([gx.ravel(), gy.ravel(), 0.02 * np.sin(gx.ravel())])]
    xs = np.arange(-10, length_m + 10, 1.5)
    for row_y in (-2.5, 2.5, -7.5, 7.5):
        x = np.repeat(xs + rng.uniform(-0.2, 0.2, xs.size), 200)
        th, z = rng.uniform(0, 2 * np.pi, x.size), rng.uniform(0, 1.4, x.size)
        parts.append(np.column_stack([x + 0.1 * np.cos(th), row_y + 0.1 * np.sin(th), z]))
        u = rng.normal(size=(x.size, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        parts.append(np.column_stack([x, np.full(x.size, row_y), np.full(x.size, 2.2)]) + u * [0.9, 0.9, 0.7])
    return np.vstack(parts)


def pose_at(t):
    """T_world_imu (M, 4, 4) at times t (M,) s: at rest for 1 s, then accelerating along the row."""
    t = np.asarray(t, float)
    s = np.clip(t - 1.0, 0, None)
    ramp = 1 - np.exp(-s)
    x = 1.2 * (s - ramp)
    T = np.tile(np.eye(4), (len(t), 1, 1))
    yaw, roll, pitch = 0.1 * np.sin(0.3 * t) * ramp, 0.02 * np.sin(1.7 * x), 0.02 * np.cos(1.3 * x)
    T[:, :3, :3] = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll])).as_matrix()
    T[:, :3, 3] = np.column_stack([x, 0.3 * np.sin(0.3 * t) * ramp, 0.5 + 0.03 * np.sin(2.0 * x)])
    return T


def imu_samples(t0, t1, rng, rate_hz=200.0):
    ts = np.arange(t0, t1, 1.0 / rate_hz)
    h = 1e-3
    Tm, T0, Tp = pose_at(ts - h), pose_at(ts), pose_at(ts + h)
    accel_world = (Tp[:, :3, 3] - 2 * T0[:, :3, 3] + Tm[:, :3, 3]) / h**2
    force = np.einsum("nji,nj->ni", T0[:, :3, :3], accel_world + [0, 0, G])
    rate = Rotation.from_matrix(np.einsum("nji,njk->nik", Tm[:, :3, :3], Tp[:, :3, :3])).as_rotvec() / (2 * h)
    gyro = rate + GYRO_BIAS + rng.normal(0, 5e-4 * np.sqrt(rate_hz), rate.shape)
    accel = force + ACCEL_BIAS + rng.normal(0, 3e-3 * np.sqrt(rate_hz), force.shape)
    return [ImuSample(int(round(t * 1e9)), w, a) for t, w, a in zip(ts, gyro, accel)]


def sweep(world, t_start, rng, period_s=0.1, n_points=8000, max_range_m=40.0):
    """A rotating sweep: each point seen from the sensor pose at its own azimuth's time."""
    T_c = pose_at([t_start + period_s / 2])[0] @ T_IMU_LIDAR
    local = (world - T_c[:3, 3]) @ T_c[:3, :3]
    r = np.linalg.norm(local, axis=1)
    near = np.flatnonzero((r < max_range_m) & (r > 1.5))
    near = near[rng.choice(near.size, min(n_points, near.size), replace=False)]
    t_point = t_start + (np.arctan2(local[near, 1], local[near, 0]) + np.pi) / (2 * np.pi) * period_s
    T = pose_at(t_point) @ T_IMU_LIDAR
    pts = np.einsum("nji,nj->ni", T[:, :3, :3], world[near] - T[:, :3, 3]) + rng.normal(0, 0.01, (near.size, 3))
    return LidarScan(int(round(t_start * 1e9)), pts, np.round(t_point * 1e9).astype(np.int64), "lidar")


def run(t0_s, duration_s, use_imu=True, seed=0, fault=None):
    """Feed the sequence to LioOdometry; returns (odometry, stamps_ns, T_world_imu estimates)."""
    rng = np.random.default_rng(seed)
    world = orchard_points(rng, 1.2 * (t0_s + duration_s) + 2)
    imu = imu_samples(t0_s - 0.6 if t0_s > 0 else 0.0, t0_s + duration_s + 0.2, rng)
    imu_t = np.array([s.stamp_ns for s in imu])
    odo = LioOdometry(OdometryConfig(), T_base_lidar=T_IMU_LIDAR, T_base_imu=np.eye(4) if use_imu else None)
    if fault:
        fault(odo)
    j = np.searchsorted(imu_t, int(t0_s * 1e9) - 500_000_000) if t0_s > 0 else 0
    for t in np.arange(t0_s, t0_s + duration_s, 0.1):
        scan = sweep(world, t, rng)
        k = np.searchsorted(imu_t, scan.point_stamps_ns.max(), side="right")
        odo.step(scan, imu[j:k] if use_imu else [])
        j = k
    stamps, poses = odo.trajectory_body()
    return odo, stamps, poses


def position_errors_m(stamps, poses):
    """Errors after aligning the first pose with the truth (the odometry frame's origin)."""
    truth = pose_at(stamps * 1e-9)
    aligned = truth[0] @ invert(poses[0]) @ poses
    return np.linalg.norm(aligned[:, :3, 3] - truth[:, :3, 3], axis=1)


SIGMA_EVERY = 10  # scans between two records of the bias's marginal covariance


def record_bias_sigma(odo):
    """Keep the smoother's marginal standard deviations of the bias (accel m/s^2, then gyro rad/s)
    every SIGMA_EVERY scans, in odo.bias_sigma as (t_s, (6,)); the estimate is not touched."""
    add_scan, odo.bias_sigma = odo.backend.add_scan, []

    def recording_add_scan(t_s, *args, **kwargs):
        est = add_scan(t_s, *args, **kwargs)
        if odo.backend.key % SIGMA_EVERY == 0:
            odo.bias_sigma.append((t_s, np.sqrt(np.diag(odo.backend.bias_covariance()))))
        return est

    odo.backend.add_scan = recording_add_scan


@pytest.fixture(scope="module")
def static_start():
    return run(0.0, 8.0, fault=record_bias_sigma)


def bias_bounds(span_s):
    """3-sigma per-axis bounds (gyro rad/s, accel m/s^2) on a constant bias seen for span_s: the
    generator's white noise (5e-4 rad/s/sqrt(Hz), 3e-3 m/s^2/sqrt(Hz); no random walk) averages
    down as density / sqrt(span_s) while the LiDAR pins the motion."""
    return 3 * 5e-4 / np.sqrt(span_s), 3 * 3e-3 / np.sqrt(span_s)


def test_a_static_start_estimates_the_biases_and_tracks_the_row_within_five_centimetres(static_start):
    # Measured after 8 s: gyro errors 2.6e-4, 0.3e-4, 3.0e-4 rad/s (bound 5.3e-4); accel z 1.2e-3 m/s^2
    # (bound 3.2e-3). A bias stuck at its start value misses both (GYRO_BIAS x 3e-3, ACCEL_BIAS z 0.02).
    odo, stamps, poses = static_start
    assert odo.init_path == "static"
    err = position_errors_m(stamps, poses)
    assert np.sqrt(np.mean(err**2)) < 0.05
    gyro_bound, accel_bound = bias_bounds((stamps[-1] - stamps[0]) * 1e-9)
    assert np.all(np.abs(odo._nav.gyro_bias_radps - GYRO_BIAS) < gyro_bound), odo._nav.gyro_bias_radps
    assert abs(odo._nav.accel_bias_mps2[2] - ACCEL_BIAS[2]) < accel_bound, odo._nav.accel_bias_mps2


@pytest.mark.xfail(strict=True, reason="from rest the horizontal accelerometer bias trades against the initial "
                   "tilt (g * angle), 0.1 rad of yaw swing does not separate them, and the smoother does not know it: "
                   "its marginal sigma is the same on all three axes (0.0116 m/s^2 after 8 s), as the registrations "
                   "hold the map's level, set by the first scan, as known. Measured errors -0.042, +0.076 m/s^2 "
                   "(3.6, 6.5 sigma; the generator's noise bound is 3.2e-3)")
def test_a_static_start_knows_the_horizontal_accelerometer_bias_as_well_as_its_sigma_says(static_start):
    # The check of tests/test_odometry_fusion.py: within 3 sigma of the smoother's marginal, and that
    # sigma the configured white noise averaged down (accel_noise / sqrt(T) from the smoother's start,
    # at half the run and at its end; measured 1.11 and 1.06 of it): a constant covariance misses one.
    odo, stamps, _ = static_start
    t0_s = odo.backend._anchor[0]  # the static start's anchor (0.5 s)
    t_half, sigma_half = odo.bias_sigma[len(odo.bias_sigma) // 2]
    t_end, sigma_end = stamps[-1] * 1e-9, np.sqrt(np.diag(odo.backend.bias_covariance()))
    for t_s, sigma in ((t_half, sigma_half), (t_end, sigma_end)):
        ratio = sigma[:3] * np.sqrt(t_s - t0_s) / OdometryConfig().imu.accel_noise
        assert np.all((ratio > 0.8) & (ratio < 1.3)), (ratio, t_s)
    error = odo._nav.accel_bias_mps2 - ACCEL_BIAS
    assert np.all(np.abs(error[:2]) < 3 * sigma_end[:2]), (error, sigma_end)


def test_a_start_while_moving_takes_the_moving_path_and_still_tracks(tmp_path):
    odo, stamps, poses = run(4.0, 4.0, seed=1)
    assert odo.init_path == "moving"
    assert any("moving start" in e for e in odo.events)
    err = position_errors_m(stamps, poses)
    assert np.sqrt(np.mean(err**2)) < 0.08


def test_lidar_only_mode_runs_on_constant_velocity_and_stays_within_ten_centimetres():
    odo, stamps, poses = run(1.0, 5.0, use_imu=False, seed=2)
    assert odo.init_path is None and not odo.use_imu
    err = position_errors_m(stamps, poses)
    assert np.sqrt(np.mean(err**2)) < 0.10


def test_an_indeterminant_system_is_recovered_with_a_logged_reset():
    def fail_once(odo):
        original = odo.backend.add_scan
        calls = {"n": 0}

        def add_scan(*args, **kwargs):
            calls["n"] += 1
            if calls["n"] == 15:
                raise RuntimeError("Indeterminant linear system detected while working near variable 1234")
            return original(*args, **kwargs)

        odo.backend.add_scan = add_scan

    odo, stamps, poses = run(0.0, 4.0, seed=3, fault=fail_once)
    assert sum("reset (indeterminant linear system)" in e for e in odo.events) == 1
    err = position_errors_m(stamps, poses)
    assert np.sqrt(np.mean(err**2)) < 0.08


def test_a_reset_restarts_the_smoother_from_the_last_accepted_biases():
    seen = {}

    def fail_once(odo):
        add_scan, start = odo.backend.add_scan, odo.backend.start
        calls = {"n": 0}

        def failing_add_scan(*args, **kwargs):
            calls["n"] += 1
            if calls["n"] == 15:
                seen["accepted"] = (odo._nav.gyro_bias_radps.copy(), odo._nav.accel_bias_mps2.copy())
                raise RuntimeError("Indeterminant linear system detected while working near variable 1234")
            return add_scan(*args, **kwargs)

        def recording_start(t_s, nav, velocity_sigma):
            if "accepted" in seen and "restart" not in seen:
                seen["restart"] = nav
            return start(t_s, nav, velocity_sigma)

        odo.backend.add_scan, odo.backend.start = failing_add_scan, recording_start

    run(0.0, 4.0, seed=3, fault=fail_once)
    gyro, accel = seen["accepted"]
    # estimated by scan 15 (1.4 s), not the zero start, towards the truth: measured gyro error 1.1e-3 of a
    # 3.7e-3 rad/s bias, accel z 0.014 against 0.02 m/s^2 (the horizontal axes trade against the tilt)
    assert np.linalg.norm(gyro - GYRO_BIAS) < 0.5 * np.linalg.norm(GYRO_BIAS), gyro
    assert abs(accel[2] - ACCEL_BIAS[2]) < 0.01, accel
    np.testing.assert_array_equal(seen["restart"].gyro_bias_radps, gyro)
    np.testing.assert_array_equal(seen["restart"].accel_bias_mps2, accel)


def make_singular_once(odo, at_call=15):
    """On the `at_call`-th scan, GTSAM's own solver meets a pose whose translation nothing constrains
    (a rotation-only prior): a genuine indeterminate linear system, raised from inside add_scan."""
    import gtsam
    from gtsam.symbol_shorthand import L

    original = odo.backend.add_scan
    calls = {"n": 0}

    def add_scan(t_s, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == at_call:
            smoother = odo.backend.smoother
            update = smoother.update

            def singular_update(graph, values, stamps):
                graph.add(gtsam.PriorFactorPose3(L(0), gtsam.Pose3(),
                                                 gtsam.noiseModel.Diagonal.Precisions(np.r_[1.0, 1.0, 1.0, 0.0, 0.0, 0.0])))
                values.insert(L(0), gtsam.Pose3())
                return update(graph, values, {**stamps, L(0): t_s})

            odo.backend.smoother = type("SingularOnce", (), {"update": staticmethod(singular_update),
                                                             "__getattr__": lambda self, name: getattr(smoother, name)})()
        return original(t_s, *args, **kwargs)

    odo.backend.add_scan = add_scan


def test_a_genuinely_singular_graph_is_recovered_with_a_logged_reset():
    odo, stamps, poses = run(0.0, 4.0, seed=3, fault=make_singular_once)
    assert sum("reset (indeterminant linear system)" in e for e in odo.events) == 1
    err = position_errors_m(stamps, poses)
    assert np.sqrt(np.mean(err**2)) < 0.08


def test_a_scan_without_usable_points_is_rejected_by_name():
    odo = LioOdometry(OdometryConfig(), np.eye(4), None)
    scan = LidarScan(1_500_000_000, np.full((10, 3), 0.1), np.full(10, 1_500_000_000), "lidar")
    with pytest.raises(EmptyScanError, match=r"scan at 1.500 s has 0 usable points \(need 50 within 1.0-60.0 m\)"):
        odo.step(scan)


def test_gravity_alignment_levels_a_tilted_specific_force_with_zero_yaw():
    R_true = Rotation.from_euler("ZYX", [0.0, 0.1, -0.2]).as_matrix()
    force_imu = R_true.T @ [0, 0, G]
    R = gravity_alignment(force_imu)
    np.testing.assert_allclose(R @ force_imu, [0, 0, G], atol=1e-9)
    np.testing.assert_allclose(R, R_true, atol=1e-9)


def test_a_static_window_gives_gyro_bias_and_accel_bias_along_gravity():
    rng = np.random.default_rng(4)
    gyro = GYRO_BIAS + rng.normal(0, 1e-3, (100, 3))
    accel = np.array([0, 0, G + 0.08]) + rng.normal(0, 1e-2, (100, 3))
    init = initialise(gyro, accel, ImuConfig())
    assert init.static and init.path == "static"
    np.testing.assert_allclose(init.gyro_bias_radps, GYRO_BIAS, atol=3e-4)
    np.testing.assert_allclose(init.accel_bias_mps2, [0, 0, 0.08], atol=3e-3)


def test_deskew_undoes_a_known_rotation_and_translation_within_a_millimetre():
    rng = np.random.default_rng(5)
    world = rng.uniform(-10, 10, (2000, 3))
    times_ns = np.sort(rng.integers(0, 100_000_000, 2000))
    knots_ns = np.array([0, 50_000_000, 100_000_000])
    knots = np.stack([from_xyz_rpy(0.1 * k, 0, 0, 0, 0, 0.05 * k) for k in range(3)])
    t = times_ns * 1e-9 / 0.05
    truth = np.stack([from_xyz_rpy(0.1 * s, 0, 0, 0, 0, 0.05 * s) for s in t])
    seen = np.einsum("nji,nj->ni", truth[:, :3, :3], world - truth[:, :3, 3])
    out = deskew(seen, times_ns, knots_ns, knots, knots[-1], np.eye(4))
    expected = (world - knots[-1][:3, 3]) @ knots[-1][:3, :3]
    assert np.abs(out - expected).max() < 1e-3


def test_a_corridor_of_walls_is_degenerate_along_its_axis_and_the_information_says_so():
    rng = np.random.default_rng(6)
    x = rng.uniform(-30, 30, 40000)
    walls = np.column_stack([x, np.where(rng.random(x.size) < 0.5, -3.0, 3.0), rng.uniform(0, 3, x.size)])
    ground = np.column_stack([rng.uniform(-30, 30, 20000), rng.uniform(-3, 3, 20000), np.zeros(20000)])
    pts = np.vstack([walls, ground])
    config = OdometryConfig()
    matcher = ScanMatcher(config.scan, config.icp)
    source, insert = matcher.voxelize(pts)
    matcher.update_map(insert, np.eye(4))
    reg = matcher.register(source, np.eye(4))
    assert reg.degenerate
    cov = np.linalg.inv(reg.information + np.eye(6) * 1e-3)
    sigma_xyz = np.sqrt(np.diag(cov)[3:])
    assert sigma_xyz[0] > 10 * max(sigma_xyz[1], sigma_xyz[2])
    _, vectors = np.linalg.eigh(reg.information[3:, 3:])
    assert abs(vectors[0, 0]) > np.cos(np.radians(5.0))  # the weakest direction is the corridor's axis


def test_the_map_changes_in_its_own_thread_and_a_reader_sees_every_change_asked_before():
    import threading

    rng = np.random.default_rng(3)
    config = OdometryConfig()
    threaded, inline = ScanMatcher(config.scan, config.icp), ScanMatcher(config.scan, config.icp)
    threads = set()
    original = threaded._update_map

    def update_map(insert, T):
        threads.add(threading.current_thread())
        original(insert, T)

    threaded._update_map = update_map
    for k in range(30):
        points = rng.uniform(-10, 10, (3000, 3))
        T = from_xyz_rpy(0.1 * k, 0.0, 0.0, 0.0, 0.0, 0.01 * k)
        threaded.update_map(points, T)
        inline.update_map(points, T)
        inline._settle()
    assert threading.current_thread() not in threads
    np.testing.assert_array_equal(threaded.map_points(), inline.map_points())
    source = rng.uniform(-10, 10, (800, 3))
    np.testing.assert_array_equal(threaded.register(source, np.eye(4)).T_world_body, inline.register(source, np.eye(4)).T_world_body)


def test_an_error_in_the_maps_thread_is_raised_by_the_next_call_that_reads_the_map():
    config = OdometryConfig()
    matcher = ScanMatcher(config.scan, config.icp)
    matcher.update_map(np.zeros((5, 2)), np.eye(4))  # not (N, 3)
    with pytest.raises(ValueError):
        matcher.map_points()
    matcher.update_map(np.zeros((5, 3)), np.eye(4))  # the error was handed over once
    assert len(matcher.map_points()) == 1


def test_an_imu_fault_that_makes_the_velocity_implausible_is_recovered_with_a_logged_reset():
    def spike(odo):
        original = odo.imu.append

        def append(samples):
            bad = [ImuSample(s.stamp_ns, s.gyro, s.accel + [800.0, 0, 0]) if 2.0e9 < s.stamp_ns - 0 <= 2.1e9 else s
                   for s in samples]
            original(bad)

        odo.imu.append = append

    odo, stamps, poses = run(0.0, 4.0, seed=7, fault=spike)
    assert any("reset (implausible velocity" in e for e in odo.events)
    err = position_errors_m(stamps, poses)
    assert np.sqrt(np.mean(err**2)) < 0.08
