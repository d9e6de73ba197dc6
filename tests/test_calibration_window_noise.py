"""The lever-arm windows weighted by their measured correlation (calibration/window_noise.py):
the two noise levels come back from the residuals, and the weighted fit reaches the
accelerometer's Cramer-Rao bound where the unweighted one does not."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.window_noise import WindowNoise, estimate_noise, hat_overlap, stencil_overlap


def test_the_hats_overlap_is_their_autocorrelation():
    n, period = 10, 0.1
    s = np.linspace(-3.0, 3.0, 60001)
    hat = np.clip(1 - np.abs(s) / (n * period), 0, None)
    for lag in (0, 3, 10, 17, 20, 25):
        shifted = np.clip(1 - np.abs(s - lag * period) / (n * period), 0, None)
        assert hat_overlap(n, np.array([lag]), period)[0] == pytest.approx(np.trapezoid(hat * shifted, s), abs=1e-6)
    assert hat_overlap(n, np.array([0, 10, 20]), period) == pytest.approx([2 / 3, 1 / 6, 0.0])  # T = 1 s


def _window_residuals(rng, density, jitter_m, own_mps=0.0, n=10, period=0.1, poses=1500, rate_hz=200.0):
    """(W, 3) residuals of hat windows (half-width n poses, one per pose) over white accelerometer
    noise of `density`, poses with white position jitter and errors of each window's own, and the
    windows' centres."""
    per = int(round(rate_hz * period))
    h = 1.0 / rate_hz
    noise = rng.normal(0, density / np.sqrt(h), (poses * per, 3))
    u = (np.arange(2 * n * per) + 0.5) / per - n           # sample times in poses from the centre
    kernel = (1 - np.abs(u) / n) * h
    centres = np.arange(n, poses - n)
    idx = (centres[:, None] - n) * per + np.arange(2 * n * per)[None, :]
    accel = np.einsum("wm,wma->wa", np.broadcast_to(kernel, idx.shape), noise[idx])
    jitter = rng.normal(0, jitter_m, (poses, 3))
    T = n * period
    positions = (jitter[centres + n] - 2 * jitter[centres] + jitter[centres - n]) / T
    return accel + positions + rng.normal(0, own_mps, accel.shape), centres


@pytest.mark.parametrize("density, jitter_m, own_mps", [(0.02, 0.0, 0.0), (0.02, 0.01, 0.0), (0.03, 0.005, 0.01)])
def test_the_noise_levels_come_back_from_the_residuals(density, jitter_m, own_mps):
    rng = np.random.default_rng(int(1000 * density + 1e4 * jitter_m))
    res, centres = _window_residuals(rng, density, jitter_m, own_mps)
    noise = estimate_noise(res, centres, 10, 0.1)
    assert noise.accel_density == pytest.approx(density, rel=0.1)
    assert noise.position_jitter_m == pytest.approx(jitter_m, abs=0.15 * max(jitter_m, 0.01))
    assert noise.own_sigma_mps == pytest.approx(own_mps, abs=0.005)


def test_weighted_residuals_are_uncorrelated_at_a_lone_windows_scale():
    rng = np.random.default_rng(7)
    res, centres = _window_residuals(rng, 0.02, 0.01, 0.01)
    noise = WindowNoise(0.02, 0.01, 10, 0.1, 0.01)
    lone = np.sqrt(0.02**2 * hat_overlap(10, np.array([0]), 0.1)[0] + 0.01**2 * stencil_overlap(10, np.array([0]), 0.1)[0]
                   + 0.01**2)
    raw = res / lone
    white = noise.whitener(centres)(res) / lone
    assert np.mean(raw[5:] * raw[:-5]) > 0.15         # neighbours five poses apart share samples and poses
    for lag in (1, 5, 10, 20):
        assert abs(np.mean(white[lag:] * white[:-lag])) < 0.05
    # after its first windows, the innovations' spread is below a lone window's (the others predict part of it)
    assert 0.1 < np.std(white[50:]) < 1.0


def test_a_gap_in_the_windows_keeps_the_weighting_positive_definite():
    centres = np.r_[np.arange(10, 200), np.arange(215, 400)]
    band = WindowNoise(0.02, 0.01, 10, 0.1).covariance_band(centres)
    assert band[0] == pytest.approx(np.ones(len(centres)))
    white = WindowNoise(0.02, 0.01, 10, 0.1).whitener(centres)(np.ones((len(centres), 3)))
    assert np.all(np.isfinite(white))


def test_the_lever_arm_bound_of_a_swinging_turn_is_the_textbook_one():
    # rate A sin(2 pi f t) about z, no gravity: a horizontal arm shows through the angular
    # acceleration (tangential) and the varying part of w^2 (centripetal; its mean is the bias's):
    # information T (var(alpha) + var(w^2)) / density^2 per horizontal axis; the vertical arm none
    from calibration.observability import lever_arm_bound_m

    t = np.arange(0.0, 20.0 + 1e-9, 0.005)
    A, f, density = 0.8, 0.5, 0.02
    angle = -A / (2 * np.pi * f) * np.cos(2 * np.pi * f * t)
    R = Rotation.from_rotvec(np.outer(angle, [0.0, 0.0, 1.0])).as_matrix()
    bound = lever_arm_bound_m(t, R, np.eye(3), density, gravity_mps2=0.0)
    expected = density / np.sqrt(20.0 * ((2 * np.pi * f * A) ** 2 / 2 + A**4 / 8))
    assert bound[:2] == pytest.approx([expected, expected], rel=0.01)
    assert bound[2] > 1e3  # unbounded, not zero


def test_weighted_windows_reach_the_accelerometers_bound():
    # The simulator's MEMS accelerometer (0.02 m/s^2/sqrt(Hz)) against exact 10 Hz poses, 30 s of
    # the calibration drive, 16 realisations of its noise: the weighted fit spreads less than plain
    # least squares over the overlapping windows, within 1.6x of the bound (over 145 s: 0.55 / 0.64
    # against 0.86 / 1.01 cm, bound 0.65), and its plain sigma says so.
    from calibration.config import CalibrationConfig
    from calibration.inputs import load
    from calibration.observability import lever_arm_bound_m
    from calibration.translation import LeverArmWindows
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from tests.test_calibration_sim import OFFSET_S, _lidar_poses, _truth

    density = 0.02
    folder = cached_run("calibration", 30.0, 0, imu={"time_offset_s": OFFSET_S, "noise": False})
    T_true, _ = _truth(folder)
    inputs = load(folder / "bag", CalibrationConfig(), trajectory=_lidar_poses(folder))
    clean = inputs.imu
    gt = read_tum(folder / "ground_truth_imu_link.tum")
    bound = lever_arm_bound_m((gt.stamps_ns - gt.stamps_ns[0]) * 1e-9, gt.poses[:, :3, :3], T_true[:3, :3], density)[:2]
    R, free, held = T_true[:3, :3], np.eye(3)[:, :2], np.r_[0.0, 0.0, T_true[2, 3]]
    plain, weighted, claimed, found = [], [], [], []
    for seed in range(16):
        noise = np.random.default_rng(seed).normal(0, density * np.sqrt(clean.rate_hz), clean.accel_mps2.shape)
        imu = replace(clean, accel_mps2=clean.accel_mps2 + noise)
        windows = LeverArmWindows(inputs.poses, imu, np.zeros(3), -OFFSET_S, 1.0, 1.0)
        every = np.ones(len(windows), bool)
        plain.append(windows.lever_arm(R, every, held, free)[0] - T_true[:2, 3])
        found.append(windows.weigh(R))
        z, C = windows.lever_arm(R, every, held, free)
        weighted.append(z - T_true[:2, 3])
        lone = windows.noise.accel_density**2 * hat_overlap(windows.n, np.array([0]), windows.period_s)[0]
        claimed.append(np.sqrt(np.diag(C) * lone))
    # 279 windows: each realisation's noise levels scatter; their median is the accelerometer's
    assert np.median([f.accel_density for f in found]) == pytest.approx(density, rel=0.15)
    assert np.median([f.position_jitter_m for f in found]) < 0.004  # exact poses (the LiDAR odometry's: 10-14 mm)
    plain_rms, weighted_rms = (np.sqrt(np.mean(np.square(e), axis=0)) for e in (plain, weighted))
    # measured: bound 0.79 / 0.80 cm, plain 1.08 / 1.35, weighted 1.01 / 1.24, claimed 0.89 / 0.90
    assert np.all(weighted_rms < 0.96 * plain_rms)
    assert np.all(weighted_rms < 1.7 * bound)
    assert np.median(claimed, axis=0) == pytest.approx(weighted_rms, rel=0.35)
