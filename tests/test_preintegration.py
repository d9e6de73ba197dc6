"""`slam.preintegration.knot_poses`: the IMU's world poses at the knots, all at once, with the numbers
of the formula taken knot by knot."""

import numpy as np
from scipy.spatial.transform import Rotation

from slam.preintegration import knot_poses


def test_knot_poses_equal_the_formula_knot_by_knot_to_the_bit():
    rng = np.random.default_rng(5)
    g = np.array([0.0, 0.0, -9.80665])
    for k in (1, 2, 21):
        t0_ns = 1_700_000_000_000_000_000
        knots_ns = t0_ns + np.sort(rng.integers(0, 100_000_000, k)).astype(np.int64)
        deltas = [(Rotation.from_rotvec(rng.normal(size=3) * 0.05).as_matrix(), rng.normal(size=3), rng.normal(size=3))
                  for _ in range(k)]
        R_i, p_i, v_i = Rotation.from_rotvec(rng.normal(size=3)).as_matrix(), rng.normal(size=3) * 100, rng.normal(size=3)
        expected = np.tile(np.eye(4), (k, 1, 1))
        for j, (dR, dP, _dV) in enumerate(deltas):
            dt = (knots_ns[j] - t0_ns) * 1e-9
            expected[j, :3, :3] = R_i @ dR
            expected[j, :3, 3] = p_i + v_i * dt + 0.5 * g * dt * dt + R_i @ dP
        np.testing.assert_array_equal(knot_poses(deltas, t0_ns, knots_ns, R_i, p_i, v_i, 9.80665), expected)
