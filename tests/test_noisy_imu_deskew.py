"""A consumer-grade gyro (0.05 rad/s/sqrt(Hz), 0.71 rad/s per sample at 200 Hz) turns its knots
0.9 deg off over a 10 Hz sweep; the registrations' motion is off by a fraction of that. The knots'
rotations are blended with it by their variances (slam.preintegration.blend_rotations)."""

import numpy as np
from scipy.spatial.transform import Rotation

RATE_HZ, SWEEP_S, GYRO_DENSITY = 200, 0.1, 0.05
TRUE_RATE = np.array([0.02, -0.01, 0.4])  # rad/s, a turn
rng = np.random.default_rng(11)


def knots_of_a_noisy_gyro():
    """Knot times (K,) ns and poses (K, 4, 4) integrated from a noisy gyro turning at TRUE_RATE."""
    n = int(SWEEP_S * RATE_HZ)
    rates = TRUE_RATE + rng.normal(0, GYRO_DENSITY * np.sqrt(RATE_HZ), (n, 3))
    T = np.tile(np.eye(4), (n + 1, 1, 1))
    for k in range(n):
        T[k + 1, :3, :3] = T[k, :3, :3] @ Rotation.from_rotvec(rates[k] / RATE_HZ).as_matrix()
    return (np.arange(n + 1) * 1e9 / RATE_HZ).astype(np.int64), T


def errors_from_the_end_deg(knots_ns, T):
    """(K,) each knot's rotation relative to the last one against the true motion's: what deskews."""
    t = (knots_ns - knots_ns[0]) * 1e-9
    true = Rotation.from_rotvec(t[:, None] * TRUE_RATE)
    true_back = true[-1].inv() * true
    back = Rotation.from_matrix(T[-1, :3, :3].T @ T[:, :3, :3])
    return np.degrees((true_back.inv() * back).magnitude())


def test_a_noisy_gyros_knots_blended_with_a_truer_guess_deskew_closer_to_the_motion():
    from slam.preintegration import blend_rotations

    imu_var = GYRO_DENSITY**2 * SWEEP_S
    other_sigma = np.radians(0.1)  # per axis over the sweep
    before, after, end_before, end_after = [], [], [], []
    for _ in range(200):
        knots, T = knots_of_a_noisy_gyro()
        guess = Rotation.from_rotvec(SWEEP_S * TRUE_RATE + rng.normal(0, other_sigma, 3)).as_matrix()
        blended = blend_rotations(knots, T, guess, imu_var, other_sigma**2)
        before.append(errors_from_the_end_deg(knots, T).max())
        after.append(errors_from_the_end_deg(knots, blended).max())
        true_end = Rotation.from_rotvec(SWEEP_S * TRUE_RATE)
        end_before.append(np.degrees((true_end.inv() * Rotation.from_matrix(T[-1, :3, :3])).magnitude()))
        end_after.append(np.degrees((true_end.inv() * Rotation.from_matrix(blended[-1, :3, :3])).magnitude()))
        np.testing.assert_array_equal(blended[:, :3, 3], T[:, :3, 3])  # translations unchanged
    # The sweep's worst point: 1.7 deg off from the knots, 0.16 with the blend (the guess: 0.1 deg
    # per axis); the end (where the registration starts) likewise.
    assert np.mean(before) > 1.0 and np.mean(after) < 0.25, (np.mean(before), np.mean(after))
    assert np.mean(end_before) > 1.0 and np.mean(end_after) < 0.25, (np.mean(end_before), np.mean(end_after))


def test_the_knots_stand_without_a_measured_guess_or_without_noise_beyond_the_configured():
    from slam.preintegration import blend_rotations

    knots, T = knots_of_a_noisy_gyro()
    guess = Rotation.from_rotvec(SWEEP_S * TRUE_RATE).as_matrix()
    assert blend_rotations(knots, T, guess, GYRO_DENSITY**2 * SWEEP_S, np.inf) is T
    assert blend_rotations(knots, T, guess, 0.0, 1e-6) is T


def test_an_exact_gyro_keeps_its_knots_against_a_poor_guess():
    from slam.preintegration import blend_rotations

    knots, T = knots_of_a_noisy_gyro()
    guess = Rotation.from_rotvec(SWEEP_S * TRUE_RATE + 0.01).as_matrix()
    blended = blend_rotations(knots, T, guess, 1e-12, np.radians(1.0) ** 2)
    np.testing.assert_allclose(blended, T, atol=1e-9)
