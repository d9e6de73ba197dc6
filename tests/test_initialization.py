"""The start decision (slam.initialization.start_kind) on IMU windows made from the config's own noise
model at 200 Hz: rest with wandering registrations, an IMU that starts as the robot sets off, and a
set-off or a turn inside the window."""

import numpy as np

from slam.config import ImuConfig
from slam.initialization import initialise, start_kind, steps_within

RATE_HZ = 200.0
G = 9.80665


def window(rng, accel_world=lambda t: np.zeros((len(t), 3)), rate=lambda t: np.zeros((len(t), 3)), span_s=0.5):
    """(gyro, accel) (N, 3): a level IMU with the config's white noise, given the true acceleration
    and rate as functions of time over the window."""
    c = ImuConfig()
    t = np.arange(0.0, span_s, 1 / RATE_HZ)
    gyro = rate(t) + [0.003, -0.002, 0.001] + rng.normal(0, c.gyro_noise * np.sqrt(RATE_HZ), (len(t), 3))
    accel = accel_world(t) + [0.05, -0.03, G + 0.02] + rng.normal(0, c.accel_noise * np.sqrt(RATE_HZ), (len(t), 3))
    return gyro, accel


def test_at_rest_the_window_has_no_step_on_any_of_a_hundred_seeds():
    # 0.999 quantile per test: a hundred rest windows, two tests each, expect about 0.2 false steps
    steps = [steps_within(part) for seed in range(100) for part in window(np.random.default_rng(seed))]
    assert sum(steps) == 0


def test_at_rest_a_start_is_static_at_once_below_half_the_static_speed():
    c = ImuConfig()
    gyro, accel = window(np.random.default_rng(1))
    assert start_kind(gyro, accel, c, 0.4 * c.static_speed_mps, 0.5) == "static"
    init = initialise(gyro, accel, c, 0.4 * c.static_speed_mps, 0.5)
    assert init.static and init.path == "static"


def test_at_rest_with_registrations_wandering_the_start_waits_one_window_then_is_static():
    # LiDAR-only registrations at rest read up to 0.11 m/s over the window (test_lio's synthetic row)
    c = ImuConfig()
    gyro, accel = window(np.random.default_rng(2))
    assert start_kind(gyro, accel, c, 0.7 * c.static_speed_mps, 0.5) is None
    assert initialise(gyro, accel, c, 0.7 * c.static_speed_mps, 0.5) is None
    assert start_kind(gyro, accel, c, 0.7 * c.static_speed_mps, 2 * c.init_window_s) == "static"


def test_an_imu_that_starts_as_the_robot_sets_off_is_not_taken_for_rest():
    # Constant acceleration from the window's start: the IMU reads steady (a tilt), the registrations'
    # mean speed is half the speed at the end (1.2 m/s^2 over 0.5 s: mean 0.3 registered 0.17 m/s).
    c = ImuConfig()
    gyro, accel = window(np.random.default_rng(3), accel_world=lambda t: np.tile([1.2, 0.0, 0.0], (len(t), 1)))
    assert not steps_within(accel)
    assert start_kind(gyro, accel, c, 0.17, 0.5) is None
    # a window later it has left the band
    assert start_kind(gyro, accel, c, 0.45, 1.0) == "moving"
    assert initialise(gyro, accel, c, 0.45, 1.0).path == "moving"


def test_a_set_off_inside_the_window_is_seen_in_the_specific_force_and_never_taken_for_rest():
    # At rest for the first 0.3 s, then 1.2 m/s^2: the registrations still read 0.05 m/s.
    c = ImuConfig()
    gyro, accel = window(np.random.default_rng(4), accel_world=lambda t: np.outer(t > 0.3, [1.2, 0.0, 0.0]))
    assert steps_within(accel)
    assert start_kind(gyro, accel, c, 0.05, 0.5) is None
    assert start_kind(gyro, accel, c, 0.05, 1.0) == "moving"


def test_a_turn_starting_inside_the_window_is_seen_in_the_rate():
    c = ImuConfig()
    gyro, accel = window(np.random.default_rng(5), rate=lambda t: np.outer(t > 0.25, [0.0, 0.0, 0.2]))
    assert steps_within(gyro) and not steps_within(accel)
    assert start_kind(gyro, accel, c, 0.02, 1.0) == "moving"


def test_a_direct_call_without_registrations_decides_at_once():
    c = ImuConfig()
    gyro, accel = window(np.random.default_rng(6))
    assert start_kind(gyro, accel, c) == "static"
    gyro, accel = window(np.random.default_rng(7), accel_world=lambda t: np.outer(t > 0.3, [1.2, 0.0, 0.0]))
    assert start_kind(gyro, accel, c) == "moving"
