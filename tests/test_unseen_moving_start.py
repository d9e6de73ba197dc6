"""A bag that starts while the robot accelerates: a recording begun during the drive-off, or
`orchard-odometry BAG --start T` with T inside the speed-up (the simulator's drive-off: 1.23 m/s^2,
2.04-2.65 s). The moving start takes the mean specific force of its first 0.5 s window for gravity,
and that force holds the robot's own acceleration too (slam.initialization.initialise).

Measured on the 20 s orchard-rows bag (seed 0): cut at 2.1 s the odometry ran tilted by 5.0 deg
against the truth (4.7 deg over the run); cut at 5.0 s, at constant speed, by 0.3 deg. Subtracting
the acceleration of a quadratic fit to the window's registered positions (6 scans) tilts the
constant-speed cut by 4.3 deg instead; the odometry now levels the start again once the
registrations span 1.5 s (slam.lio_start.StartLeveller.level_again), and both cuts come within
0.6 deg."""

import numpy as np
import pytest

G = 9.80665
# Tilt bound, 3 sigma of what a gravity fitted over 1.5 s of registrations (16 scans) leaves: the
# fit (2.65 m/s^2 per metre of jitter per axis, the registrations jitter by up to 1 cm before the IMU
# joins), the simulator's accelerometer bias, which a moving start cannot tell from a tilt (0.03
# m/s^2 per axis), the white noise over 1.5 s (0.02 m/s^2/sqrt(Hz): 0.016 m/s^2) and the truth's own
# view through the registered rotation (0.1 deg): 1.1 deg.
SIGMA_MPS2 = np.hypot(np.hypot(2.65 * 0.01, 0.03), 0.016) * np.sqrt(2)  # two horizontal axes
TILT_BOUND_DEG = 3 * np.hypot(np.degrees(SIGMA_MPS2 / G), 0.1)


def tilt_deg(poses, truth_poses):
    """(N,) angle between each pose's up and the truth's, seen in the body frame (yaw-free)."""
    return np.degrees(np.arccos(np.clip((poses[:, 2, :3] * truth_poses[:, 2, :3]).sum(axis=1), -1, 1)))


@pytest.fixture(scope="module")
def sim_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)


def cut_run(sim_run, start_s):
    """The odometry of 3 s of the bag from `start_s` and its tilt against the truth per scan."""
    from datasets.trajectory_io import read_tum
    from slam.map_pipeline import poses_at
    from slam.pipeline import run_odometry

    result = run_odometry(sim_run / "bag", start_s=start_s, end_s=start_s + 3.0, ground_truth=sim_run / "ground_truth.tum")
    _, truth = poses_at(read_tum(sim_run / "ground_truth.tum"), result.trajectory.stamps_ns, 10**9)
    return result, tilt_deg(result.trajectory.poses, truth)


def test_a_bag_cut_inside_the_drive_off_starts_level_within_the_fit_noise(sim_run):
    # Before: 5.0 deg first pose, 4.7 over the run (the window's force alone).
    result, tilt = cut_run(sim_run, 2.1)
    assert any("initialised from a moving start" in e for e in result.events) and result.summary["resets"] == 0
    assert tilt[0] < TILT_BOUND_DEG and tilt.mean() < TILT_BOUND_DEG, (tilt[0], tilt.mean(), TILT_BOUND_DEG)


def test_a_bag_cut_at_constant_speed_starts_level(sim_run):
    # Measured 0.3 deg first pose, 0.4 over the run; the window's fitted acceleration subtracted: 4.3 deg.
    # No acceleration to take out: the second levelling must not add its own scatter.
    result, tilt = cut_run(sim_run, 5.0)
    assert any("initialised from a moving start" in e for e in result.events) and result.summary["resets"] == 0
    assert tilt[0] < TILT_BOUND_DEG and tilt.mean() < TILT_BOUND_DEG, (tilt[0], tilt.mean(), TILT_BOUND_DEG)


def test_the_registered_acceleration_is_taken_out_of_the_specific_force():
    # A constant drive-off acceleration seen by 16 scans over 1.5 s with 1 cm jitter, and 300 force
    # samples (200 Hz) with the config's white noise: up within 3 sigma of the fit (2.65 m/s^2 per
    # metre of jitter, per axis) and of the mean force, where the force alone is 7 deg off.
    from slam.initialization import MOVING_FIT_S, moving_gravity_direction, registered_acceleration

    rng = np.random.default_rng(3)
    accel = np.array([1.2, 0.3, 0.0])
    t = np.arange(16) * 0.1
    stamps = (1_700_000_000 * 10**9 + t * 1e9).astype(np.int64)
    positions = np.array([1.0, 2.0, 0.5]) + np.outer(t, [0.1, 0.0, 0.0]) + 0.5 * np.outer(t**2, accel)
    positions += rng.normal(0, 0.01, positions.shape)
    force = accel + [0, 0, G] + rng.normal(0, 0.03 * np.sqrt(200), (300, 3))
    assert (stamps[-1] - stamps[0]) * 1e-9 == pytest.approx(MOVING_FIT_S)
    fit_sigma = 2.65 * 0.01
    assert np.abs(registered_acceleration(stamps, positions) - accel).max() < 3 * fit_sigma
    up = moving_gravity_direction(force, stamps, positions)
    sigma = np.hypot(fit_sigma, 0.03 * np.sqrt(200) / np.sqrt(300)) * np.sqrt(2)  # two horizontal axes
    assert np.degrees(np.arccos(up[2] / np.linalg.norm(up))) < np.degrees(3 * sigma / G)
    alone = force.mean(axis=0)
    assert np.degrees(np.arccos(alone[2] / np.linalg.norm(alone))) > 6.0
