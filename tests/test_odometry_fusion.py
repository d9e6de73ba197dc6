"""What each sensor adds, on one simulated scenario where the orchard degeneracy bites: the robot
starts from rest in the headland beside the first row and drives 28 m along it (30 s bag). No fence
and no building: across the track the ground and the row's trunks constrain the scan, along it only
the trunks, 2.5 m apart, do. Each run is compared with the same bag's ground truth.

The segment is chaotic: millimetre changes to the first registrations at rest (a static robot's
scans register 2-4 cm apart; a change of rounding is enough) swing one bag's LiDAR-inertial ATE
between 0.066 and 0.126 m. So the ratios are taken on several seeds of the scenario (the same
layout and drive; each seed its own trees, terrain and sensor noise) and their mean is asserted.
The accelerometer bias, which a straight drive cannot tell from a tilt, is also checked on a run
that turns 180 degrees at the end of a row."""

import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from datasets.cores import usable_cores
from slam.config import OdometryConfig
from slam.pipeline import run_odometry

HEADLAND = {"kind": "waypoints", "start_xy": [-4.0, -4.0], "start_yaw_rad": 0.0, "waypoints_xy": [[34.0, -4.0]]}
SEEDS = (0, 1, 2, 3)
SETTINGS = {"lio": {"use_wheel_odometry": False}, "lidar_only": {"use_imu": False, "use_wheel_odometry": False},
            "lio_wheels": {}, "lidar_only_wheels": {"use_imu": False}}
TURN = ("lio_turn", 0)  # the lawnmower over 12 m rows: along a row, then a 180 deg headland turn (25-47 s), 55 s
SIGMA_EVERY = 10        # scans between two records of the bias's marginal covariance


def headland_run(seed: int):
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 30.0, seed, trajectory=HEADLAND, world={"fence": False, "buildings": 0})


def turn_run(seed: int):
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 55.0, seed, world={"rows": 4, "row_length_m": 12.0})


def odometry(run, after_step=None, **settings):
    return run_odometry(run / "bag", config=OdometryConfig(**settings), ground_truth=run / "ground_truth.tum",
                        after_step=after_step)


def _figures(seed: int, name: str) -> dict:
    """One run's figures (a spawned process's return value); for the LiDAR-inertial runs also the
    smoother's marginal standard deviations of the bias (accel m/s^2, then gyro rad/s) every
    SIGMA_EVERY scans: stamp_ns (K,), sigma (K, 6)."""
    sigmas = []

    def record_sigma(odo, state):
        if state.mode == "lio" and len(odo.scans) % SIGMA_EVERY == 0:
            sigmas.append((state.stamp_ns, np.sqrt(np.diag(odo.backend.bias_covariance()))))

    lio = SETTINGS.get(name, {}).get("use_imu", True)
    run = turn_run(seed) if name == TURN[0] else headland_run(seed)
    result = odometry(run, record_sigma if lio else None, **SETTINGS.get(name, {"use_wheel_odometry": False}))
    return {"ate": result.metrics["ate"]["rmse_m"], "rpe": result.metrics["rpe_frame"]["trans_rmse_m"],
            "mode": result.mode, "resets": result.summary["resets"], "odom": result.topics["odom"],
            "biases": result.biases, "sigma_stamp_ns": np.array([t for t, _ in sigmas], np.int64),
            "sigma": np.array([s for _, s in sigmas]).reshape(-1, 6)}


@pytest.fixture(scope="module")
def runs():
    """{(seed, setting): figures} of every seed and setting, in spawned processes on the usable cores."""
    for seed in SEEDS:  # simulated here, once, not by two processes at a time
        headland_run(seed)
    turn_run(TURN[1])
    jobs = [(TURN[1], TURN[0])] + [(seed, name) for seed in SEEDS for name in SETTINGS]
    workers = min(2, usable_cores())
    if workers == 1:
        return {job: _figures(*job) for job in jobs}
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        return dict(zip(jobs, pool.map(_figures, *zip(*jobs))))


def mean_ratio(runs, worse: str, better: str, figure: str = "ate") -> tuple[float, list[float]]:
    """Mean over the seeds of worse / better (ATE or per-frame RPE), and the per-seed ratios."""
    each = [runs[seed, worse][figure] / runs[seed, better][figure] for seed in SEEDS]
    return float(np.mean(each)), each


def test_lidar_inertial_beats_lidar_only_per_frame_along_the_headland(runs):
    # Measured, seeds 0-3: per-frame RPE ratios 8.0, 11.7, 11.3, 4.5 (mean 8.9), no resets. An IMU
    # that stops contributing brings the ratio to about 1.
    for seed in SEEDS:
        assert runs[seed, "lio"]["mode"] == "lio" and runs[seed, "lidar_only"]["mode"] == "lidar"
        assert runs[seed, "lio"]["resets"] == 0 and runs[seed, "lidar_only"]["resets"] == 0, seed
    rpe_ratio, each = mean_ratio(runs, "lidar_only", "lio", "rpe")
    assert rpe_ratio > 5.0, f"per-frame RPE LiDAR-only / LiDAR-inertial = {rpe_ratio:.2f} (seeds: {each})"


def test_lidar_inertial_beats_lidar_only_along_the_headland(runs):
    # Measured, seeds 0-3: ATE LiDAR-only / LiDAR-inertial 0.095/0.089, 0.169/0.057, 0.084/0.024,
    # 0.182/0.263 m: ratios 1.07, 2.96, 3.53, 0.69 (mean 2.06). On seed 3 LiDAR-inertial drifts more
    # than LiDAR-only along the row.
    ate_ratio, each = mean_ratio(runs, "lidar_only", "lio")
    assert ate_ratio > 1.4, f"ATE LiDAR-only / LiDAR-inertial = {ate_ratio:.2f} (seeds: {each})"


@pytest.fixture(scope="module")
def lio(runs):
    return runs[SEEDS[0], "lio"]


def test_the_headland_bias_estimates_settle_within_the_noise_model_of_the_run(lio):
    # The bias is constant up to its random walk, so over T seconds its estimate is limited by the
    # white noise: sigma = noise_density / sqrt(T) per axis (the simulator's densities: gyro
    # 0.005 rad/s/sqrt(Hz), accel 0.02 m/s^2/sqrt(Hz)), plus the walk over T (5e-5 rad/s^2/sqrt(Hz)
    # * sqrt(T), 5e-4 m/s^3/sqrt(Hz) * sqrt(T)). Bound: 3 sigma of both. Measured on seed 0 at the
    # end (t = 29.9 s): |gyro error| 1.28e-3 rad/s; accel z about 5e-3 m/s^2.
    truth = np.loadtxt(headland_run(SEEDS[0]) / "ground_truth_imu_biases.csv", delimiter=",", skiprows=1)
    stamps = lio["biases"]["stamp_ns"]
    span_s = (stamps[-1] - stamps[0]) * 1e-9
    j = min(np.searchsorted(truth[:, 0], stamps[-1]), len(truth) - 1)
    gyro_bound = 3 * math.hypot(0.005 / math.sqrt(span_s), 5e-5 * math.sqrt(span_s))
    accel_bound = 3 * math.hypot(0.02 / math.sqrt(span_s), 5e-4 * math.sqrt(span_s))
    gyro_err = np.abs(lio["biases"]["gyro_radps"][-1] - truth[j, 1:4])
    accel_err = np.abs(lio["biases"]["accel_mps2"][-1] - truth[j, 4:7])
    assert np.all(gyro_err < gyro_bound), (gyro_err, gyro_bound)
    assert accel_err[2] < accel_bound, (accel_err, accel_bound)
    # The gyro truth (|b| = 2.9e-3 rad/s) lies inside that bound, so also beat the zero-bias peer:
    # measured |error| = 0.44 |b|; an estimate stuck at zero gives 1, one frozen at its 0.5 s start about 4.
    assert np.linalg.norm(gyro_err) < 0.7 * np.linalg.norm(truth[j, 1:4]), (gyro_err, truth[j, 1:4])


def accel_bias_check(figures, run) -> dict:
    """The accelerometer bias at the run's last record of its marginal covariance, against the
    simulator's truth: error (3,), the smoother's sigma (3,) there and at the first record a quarter
    of the way in, the random-walk bound (3 sigma of the noise model, as above) and spans (s)."""
    truth = np.loadtxt(run / "ground_truth_imu_biases.csv", delimiter=",", skiprows=1)
    stamps, t0 = figures["sigma_stamp_ns"], figures["biases"]["stamp_ns"][0]
    span_s = (stamps - t0) * 1e-9
    q = int(np.searchsorted(span_s, span_s[-1] / 4))
    end = stamps[-1]
    at = np.searchsorted(figures["biases"]["stamp_ns"], end)
    j = min(np.searchsorted(truth[:, 0], end), len(truth) - 1)
    return {"error": figures["biases"]["accel_mps2"][at] - truth[j, 4:7], "truth": truth[j, 4:7],
            "sigma": figures["sigma"][-1, :3], "sigma_quarter": figures["sigma"][q, :3],
            "span_s": span_s[-1], "span_quarter_s": span_s[q],
            "walk_bound": 3 * math.hypot(0.02 / math.sqrt(span_s[-1]), 5e-4 * math.sqrt(span_s[-1]))}


def assert_the_accelerometer_bias_is_known_as_well_as_the_smoother_says(c: dict, axes=slice(0, 3)) -> None:
    """Within 3 sigma of the smoother's own marginal; and that sigma is the white noise averaged
    down, OdometryConfig().imu.accel_noise / sqrt(T), at a quarter of the run and at its end (a
    covariance that stayed at a constant, the prior's or any other, misses one of them)."""
    density = OdometryConfig().imu.accel_noise
    for sigma, span in ((c["sigma"], c["span_s"]), (c["sigma_quarter"], c["span_quarter_s"])):
        ratio = sigma * math.sqrt(span) / density
        assert np.all((ratio > 0.8) & (ratio < 1.3)), (ratio, span)
    assert np.all(np.abs(c["error"][axes]) < 3 * c["sigma"][axes]), (c["error"], c["sigma"])


def test_after_a_headland_turn_the_accelerometer_bias_settles_within_the_noise_model_and_its_own_sigma(runs):
    # Turning 180 deg reverses the horizontal bias in the world frame while a tilt stays put: the
    # motion separates the two. Measured (seed 0, the last record, 54.9 s after the first estimate,
    # past the turn): errors -0.0060, 0.0037, -0.0029 m/s^2 against a random-walk bound of 0.0138
    # and a marginal sigma of 0.0046 (1.3, 0.8, 0.6 sigma); sigma x sqrt(T) / density 1.14 at the
    # end, 1.06 at 13.9 s. An estimate stuck at zero (the truth 0.024, -0.007, -0.039) or at its
    # static start (errors -0.023, 0.008, 0.041) misses the bound on x and z and the horizontal norm
    # check; a sigma held at the prior's 0.2, or at its value at either time, misses the ratio.
    run = runs[TURN[1], TURN[0]]
    assert run["mode"] == "lio" and run["resets"] == 0
    c = accel_bias_check(run, turn_run(TURN[1]))
    assert np.all(np.abs(c["error"]) < c["walk_bound"]), (c["error"], c["walk_bound"])
    assert np.linalg.norm(c["error"][:2]) < 0.5 * np.linalg.norm(c["truth"][:2]), (c["error"], c["truth"])
    assert_the_accelerometer_bias_is_known_as_well_as_the_smoother_says(c)


def test_along_the_straight_headland_the_vertical_accelerometer_bias_lies_within_its_own_sigma(lio):
    # Measured (seed 0, 29.9 s after the first estimate): z error -0.0049 m/s^2, sigma 0.0058 (0.85
    # sigma; zero or the static start's estimate are 6.6 and 7.1 sigma off); sigma x sqrt(T) / density
    # 1.06 at the end, 1.07 at 7.9 s.
    c = accel_bias_check(lio, headland_run(SEEDS[0]))
    assert_the_accelerometer_bias_is_known_as_well_as_the_smoother_says(c, axes=slice(2, 3))


@pytest.mark.xfail(strict=True, reason="on a straight drive the horizontal accelerometer bias trades against tilt "
                   "(g * angle), and the smoother does not know it: its marginal sigma is the same on all three axes "
                   "(0.0058 m/s^2 at 29.9 s, seed 0), as the registrations hold the map's level, set by the first "
                   "scan, as known. Measured errors -0.061, -0.028 m/s^2 (10.4, 4.8 sigma; the random-walk bound "
                   "is 0.014)")
def test_along_the_straight_headland_the_horizontal_accelerometer_bias_lies_within_its_own_sigma(lio):
    c = accel_bias_check(lio, headland_run(SEEDS[0]))
    assert_the_accelerometer_bias_is_known_as_well_as_the_smoother_says(c, axes=slice(0, 2))


def test_wheel_odometry_improves_lidar_inertial_odometry_along_the_headland(runs):
    # The wheel factor's sigmas grow with the distance and turn of the increment (BackendConfig).
    # Measured, seeds 0-3: ATE with / without wheels 0.054/0.089, 0.025/0.057, 0.018/0.024,
    # 0.110/0.263 m: ratios 1.65, 2.28, 1.33, 2.39 (mean 1.91). With the former fixed 0.05 m /
    # 0.02 rad per interval (10-50x the increments' errors, which are millimetres and tenths of a
    # milliradian) the factor carried next to nothing: 0.111, 0.063, 0.023, 0.369 m, mean 0.86.
    for seed in SEEDS:
        assert runs[seed, "lio_wheels"]["odom"] == "/odom" and runs[seed, "lio_wheels"]["mode"] == "lio"
    ate_ratio, each = mean_ratio(runs, "lio", "lio_wheels")
    assert ate_ratio > 1.2, f"ATE without / with wheels = {ate_ratio:.2f} (seeds: {each})"


def test_wheel_odometry_improves_lidar_only_odometry_along_the_headland(runs):
    # The wheels' increment is the registration's guess; along the row the registration keeps near it.
    # Measured, seeds 0-3: ATE with / without wheels 0.073/0.095, 0.051/0.169, 0.043/0.084,
    # 0.075/0.182 m: ratios 1.29, 3.33, 1.95, 2.43 (mean 2.25). The constant-velocity guess alone
    # gives 1.00x (seed 0).
    for seed in SEEDS:
        assert runs[seed, "lidar_only_wheels"]["odom"] == "/odom" and runs[seed, "lidar_only_wheels"]["mode"] == "lidar"
    ate_ratio, each = mean_ratio(runs, "lidar_only", "lidar_only_wheels")
    assert ate_ratio > 1.2, f"ATE without / with wheels = {ate_ratio:.2f} (seeds: {each})"


def test_a_scan_waits_for_the_wheel_odometry_of_its_sweep_end():
    # A bag writes a scan at its sweep start, before the sweep's wheel records: released at once
    # (as before, without an IMU), the nearest record lay 120 ms off and no wheel odometry reached
    # LiDAR-only odometry.
    from datasets.records import LidarScan, WheelOdometry
    from datasets.transforms import make_T
    from slam.pipeline import ScanSync

    def wheels(t_s):
        return WheelOdometry(int(t_s * 1e9), make_T(np.eye(3), np.array([2.0 * t_s, 0.0, 0.0])))

    stamps = np.array([0, 50_000_000, 99_000_000], np.int64)
    sync = ScanSync(has_imu=False, has_odom=True)
    for t in (0.0, 0.02, 0.04, 0.06, 0.08):
        sync.add_odom(wheels(t))
    sync.add_scan(LidarScan(0, np.ones((3, 3)), stamps))
    assert list(sync.ready()) == []
    sync.add_odom(wheels(0.1))
    (_, _, odom), = sync.ready()
    assert odom.stamp_ns == 99_000_000
    assert odom.T_odom_base[0, 3] == pytest.approx(2.0 * 0.099, abs=1e-9)
