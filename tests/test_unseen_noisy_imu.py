"""A consumer-grade IMU: ten times the default white noise (gyro 0.05 rad/s/sqrt(Hz), accelerometer
0.2 m/s^2/sqrt(Hz)). Before, its start at rest was taken for a moving one (the samples' scatter,
1.2 rad/s, above the static limit of 0.3), the preintegration trusted it at the configured noise,
and KISS-ICP's adaptive threshold turned its predictions' rotation errors into metres at the 60 m
maximum range (1 deg: 1.05 m; the threshold grew to 1.8 m against 0.17 m with the default IMU).
On the 12 s orchard-rows bag (seed 1) the odometry's ATE was 0.345 m, LiDAR-only 0.0185 m. Now the
white noise is measured from consecutive samples' differences at the initialisation
(slam.initialization.noise_density, used where clearly above the configured one), the static test
allows for it, and the threshold's rotation term is taken at the range 90 % of the first scan's
points are within (15 m): 0.147 m. Most of the rest was the sweeps deskewed with the noisy gyro's
knots (1.7 deg off at a sweep's start) and registered from its prediction: the knots' rotations
are now blended with the LiDAR step's motion guess by their variances, the preintegrated
rotation's beyond the configured noise against the guess's measured spread
(slam.preintegration.blend_rotations): 0.030 m (LiDAR-only 0.017). The static start's gyro bias,
the mean of its 0.5 s window, is known only to the density over the root of the window (0.07
rad/s): its prior takes that sigma rather than the configured 0.01, which held the bias 0.06 rad/s
off for the whole run (GTSAM then solves by QR: its Cholesky calls such a prior indeterminate).
The first LIO step had no measured spread of the motion guess yet and took the gyro's knots alone
(0.9 deg off over 0.1 s): its sweep went into the map 1.4 deg off, and 20 scans later, searchable,
it drew the drive-off's registrations 10 cm astray. The LiDAR-only steps before the initialisation
measure that spread (slam.lio_start.replay_guesses)."""

import numpy as np
import pytest

from slam.config import ImuConfig

rng = np.random.default_rng(3)
GYRO_DENSITY, ACCEL_DENSITY = 0.05, 0.2


def imu_at(rate_hz, gyro_density, accel_density, seconds=0.5, turn_radps=0.0):
    """(stamps_ns, gyro, accel) of an IMU at `rate_hz` with these white-noise densities; the gyro
    turning at a rate rising to `turn_radps` over the window (a smooth motion)."""
    n = int(seconds * rate_hz)
    t = np.arange(n) / rate_hz
    gyro = rng.normal(0, gyro_density * np.sqrt(rate_hz), (n, 3))
    gyro[:, 2] += turn_radps * t / seconds
    accel = rng.normal(0, accel_density * np.sqrt(rate_hz), (n, 3)) + [0.1, -0.05, 9.80665]
    return (t * 1e9).astype(np.int64) + 10**18, gyro, accel


@pytest.mark.parametrize("rate_hz", [200, 1000])
@pytest.mark.parametrize("turn_radps", [0.0, 0.5])
def test_the_white_noise_density_is_measured_at_rest_or_turning(rate_hz, turn_radps):
    from slam.initialization import noise_density

    t, gyro, accel = imu_at(rate_hz, GYRO_DENSITY, ACCEL_DENSITY, turn_radps=turn_radps)
    assert noise_density(t, gyro) == pytest.approx(GYRO_DENSITY, rel=0.1)
    assert noise_density(t, accel) == pytest.approx(ACCEL_DENSITY, rel=0.1)


def test_the_configured_density_stands_unless_the_samples_show_more():
    from slam.initialization import density_in_use, noise_density

    c = ImuConfig()
    t, gyro, accel = imu_at(200, c.gyro_noise, c.accel_noise)
    assert density_in_use(noise_density(t, gyro), c.gyro_noise, len(t)) == c.gyro_noise
    assert density_in_use(noise_density(t, accel), c.accel_noise, len(t)) == c.accel_noise
    assert density_in_use(0.5 * c.gyro_noise, c.gyro_noise, len(t)) == c.gyro_noise  # a quieter IMU
    t, gyro, _ = imu_at(200, GYRO_DENSITY, ACCEL_DENSITY)
    assert density_in_use(noise_density(t, gyro), c.gyro_noise, len(t)) == pytest.approx(GYRO_DENSITY, rel=0.1)


@pytest.mark.parametrize("rate_hz, gyro_density, accel_density", [
    (200, GYRO_DENSITY, ACCEL_DENSITY),   # before: scatter 1.2 rad/s against the limit 0.3: "moving"
    (1000, 5e-3, 3e-2),                   # the default IMU at 1 kHz: accelerometer scatter 1.6 against 1.0
])
def test_a_noisy_or_fast_imu_at_rest_starts_static(rate_hz, gyro_density, accel_density):
    from slam.initialization import start_kind

    _, gyro, accel = imu_at(rate_hz, gyro_density, accel_density)
    assert start_kind(gyro, accel, ImuConfig(), 0.0) == "static"


def test_a_smooth_turn_is_still_no_rest():
    from slam.initialization import start_kind

    _, gyro, accel = imu_at(200, 5e-3, 3e-2, turn_radps=1.5)
    assert start_kind(gyro, accel, ImuConfig(), 0.0) == "moving"


@pytest.mark.parametrize("gyro_bias_sigma", [0.01, 0.07])
def test_a_static_start_solves_under_a_wide_gyro_bias_prior(gyro_bias_sigma):
    """0.5 s of a consumer gyro at rest gives its bias to 0.07 rad/s; under that prior GTSAM's
    Cholesky called the first step indeterminate (the prior against one step's bias walk spans more
    than 2^12 in its factor), so the smoother reset. The bias is pulled toward the step's rate."""
    import gtsam

    from slam.backend import Backend, NavEstimate
    from slam.config import BackendConfig
    from slam.preintegration import combined_params

    c = ImuConfig()
    params = combined_params(c)
    params.setGyroscopeCovariance(np.eye(3) * GYRO_DENSITY**2)
    backend = Backend(BackendConfig(), params)
    start = NavEstimate(np.eye(4), np.zeros(3), np.array([0.05, -0.04, 0.03]), np.zeros(3))
    backend.start(0.0, start, 0.02, gyro_bias_sigma)
    pim = gtsam.PreintegratedCombinedMeasurements(params, gtsam.imuBias.ConstantBias(np.zeros(3), start.gyro_bias_radps))
    for _ in range(20):  # 0.1 s at rest, 200 Hz, a true bias of zero
        pim.integrateMeasurement(np.array([0.0, 0.0, c.gravity_mps2]), np.zeros(3), 0.005)
    est = backend.add_scan(0.1, pim, start, np.eye(4), np.diag([1e6] * 3 + [1e4] * 3))
    assert np.all(np.abs(est.gyro_bias_radps) < np.abs(start.gyro_bias_radps))


def test_the_guess_spread_before_the_imu_joins_is_measured_from_the_registrations():
    """Registrations at rest jittering by 1 mrad per axis: the constant-velocity guess errs by their
    second difference, 6 mrad^2 per axis, over each 0.1 s interval; unmeasured it was infinite."""
    from slam.lio_start import replay_guesses
    from slam.lio_step import GuessSpread
    from slam.scan_poses import ScanPoses
    from scipy.spatial.transform import Rotation

    jitter, local = 1e-3, np.random.default_rng(17)

    def measured(spread: GuessSpread) -> float:
        scans = ScanPoses()
        for k in range(40):
            T = np.eye(4)
            T[:3, :3] = Rotation.from_rotvec(local.normal(0, jitter, 3)).as_matrix()
            scans.append(10**18 + k * 10**8, T)
        replay_guesses(spread, scans, 2.0)
        return spread.variance_rad2(0.1)

    assert GuessSpread().variance_rad2(0.1) == np.inf
    # One 2 s window measures it within 0.44-2.1x (1-99 %); the mean of 100 within 5 % (0.95-1.05
    # over three generators): 15 % is 4 standard errors.
    ratios = np.array([measured(GuessSpread()) for _ in range(100)]) / (6 * jitter**2)
    assert ratios.mean() == pytest.approx(1.0, rel=0.15)


@pytest.fixture(scope="module")
def consumer_run():
    from datasets.sim import cached_run
    from slam.pipeline import run_odometry

    run = cached_run("orchard-rows", 12.0, 1, imu={"gyro_noise_density": GYRO_DENSITY, "accel_noise_density": ACCEL_DENSITY})
    return run, run_odometry(run / "bag", None, ground_truth=run / "ground_truth.tum")


def test_the_first_lio_step_at_rest_keeps_the_registered_attitude(consumer_run):
    """At rest the LiDAR-only poses agree to 0.1 deg; the first LIO step turned 1.37 deg from them."""
    from scipy.spatial.transform import Rotation

    _, result = consumer_run
    first = int(np.argmax(np.asarray(result.diagnostics["mode"]) == "lio"))
    R = result.trajectory.poses[first - 1:first + 1, :3, :3]
    assert first > 0 and np.degrees(Rotation.from_matrix(R[0].T @ R[1]).magnitude()) < 0.3


def test_odometry_with_a_consumer_imu(consumer_run):
    run, result = consumer_run
    assert any("initialised from a static start" in e for e in result.events), result.events
    measured = [e for e in result.events if "IMU white noise measured" in e]
    assert len(measured) == 1, result.events
    gyro, accel = (float(w) for w in measured[0].split("measured at ")[1].replace(",", "").split()[0:3:2])
    assert gyro == pytest.approx(GYRO_DENSITY, rel=0.15) and accel == pytest.approx(ACCEL_DENSITY, rel=0.15)
    assert result.summary["resets"] == 0
    threshold = np.asarray(result.diagnostics["threshold_m"], float)
    # 1.8 m, then 0.68 m, now 0.27 m (from the blended prediction); 0.17 m with the default IMU
    assert np.median(threshold[threshold > 0]) < 0.35
    # 0.345 m, then 0.147 m, then 0.030 m, then 0.034 m (the bias prior below), now 0.0135 m (the
    # first step's guess spread measured). LiDAR-only: 0.017 m.
    assert result.metrics["ate"]["rmse_m"] < 0.02, result.metrics["ate"]
    # The start's gyro bias, the mean of 0.5 s at rest, is 0.07 rad/s off; under the configured prior
    # (0.01) it stayed 0.058 rad/s off (RMS over 6-12 s), under 0.07 rad/s it is 0.018 off.
    truth = np.loadtxt(run / "ground_truth_imu_biases.csv", delimiter=",", skiprows=1)
    t, gyro_bias = np.asarray(result.biases["stamp_ns"]), np.asarray(result.biases["gyro_radps"])
    true_bias = np.column_stack([np.interp(t, truth[:, 0], truth[:, k]) for k in (1, 2, 3)])
    late = (t - t[0]) * 1e-9 >= 6.0
    assert np.sqrt(np.mean(np.sum((gyro_bias - true_bias)[late] ** 2, axis=1))) < 0.03
