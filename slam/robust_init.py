"""Outlier-robust initial poses: graduated non-convexity on the linear relaxations.

GNC with truncated least squares (Yang et al., RA-L 2020) applied first to the chordal rotation
relaxation, then to the translations given those rotations. Every inner problem is one sparse
linear solve with a global optimum, so the continuation from the convex surrogate to the
truncated cost is cheap (tens of milliseconds a step) and has no local minima of its own; a
wrong loop edge ends with weight 0. Odometry edges are trusted (weight 1 throughout).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from slam.rotation_init import chordal_rotations, translations_given_rotations

MU_STEP = 2.0  # a faster continuation than the usual 1.4: each step is a full sparse solve
MAX_STEPS = 300
MAX_SCALE_PASSES = 4
TRUSTED_RESIDUAL_MARGIN = 2.0


def tls_weights(residual_sq: np.ndarray, threshold_sq: float, mu: float) -> np.ndarray:
    """(M,) GNC-TLS surrogate weights for squared residuals at continuation parameter `mu`."""
    upper = (mu + 1.0) / mu * threshold_sq
    lower = mu / (mu + 1.0) * threshold_sq
    w = threshold_sq ** 0.5 * np.sqrt(mu * (mu + 1.0)) / np.sqrt(np.maximum(residual_sq, 1e-300)) - mu
    w = np.where(residual_sq >= upper, 0.0, np.where(residual_sq <= lower, 1.0, w))
    return np.clip(w, 0.0, 1.0)


def gnc_tls(solve, residual_sq_of, trusted: np.ndarray, threshold_sq: float, start,
            excluded: np.ndarray | None = None) -> tuple[object, np.ndarray]:
    """Generic GNC-TLS loop: (solution, final weights (M,)).

    solve(weights) -> solution; residual_sq_of(solution) -> (M,) squared whitened residuals;
    trusted : (M,) bool edges held at weight 1; excluded : (M,) bool edges held at weight 0.
    `start` is the solution the first residuals use.
    """
    r2 = residual_sq_of(start)
    excluded = np.zeros_like(trusted) if excluded is None else excluded
    weights = np.where(excluded, 0.0, 1.0)
    free = ~trusted & ~excluded
    r_max_sq = float(r2[free].max()) if free.any() else 0.0
    if r_max_sq <= threshold_sq:  # nothing looks wrong: plain least squares
        return solve(weights), weights
    mu = threshold_sq / max(2.0 * r_max_sq - threshold_sq, 1e-12)
    solution = start
    for _ in range(MAX_STEPS):
        weights = tls_weights(r2, threshold_sq, mu)
        weights[trusted] = 1.0
        weights[excluded] = 0.0
        solution = solve(weights)
        r2 = residual_sq_of(solution)
        binary = np.all((weights[free] < 1e-6) | (weights[free] > 1 - 1e-6))
        if binary and mu > 1.0:
            break
        mu *= MU_STEP
    final = ((r2 <= threshold_sq) | trusted) & ~excluded
    return solve(final.astype(float)), final.astype(float)


def calibrated_threshold_sq(base_threshold_sq: float, trusted_residual_sq: np.ndarray) -> float:
    """The inlier threshold: the chi-square quantile, or twice the worst trusted residual if larger.

    Information matrices are often overconfident (manhattan's by a factor of 2 to 3 in chi-square):
    a fixed quantile then cuts true loop edges, and the optimum without them is another one. The
    trusted odometry edges show the real noise level: at the optimum the worst of them is as large
    as the worst true loop edge on every benchmark graph, while wrong edges sit orders of magnitude
    higher.
    """
    worst = float(trusted_residual_sq.max()) if trusted_residual_sq.size else 0.0
    return max(base_threshold_sq, TRUSTED_RESIDUAL_MARGIN * worst)


def gnc_tls_scaled(solve, residual_sq_of, trusted: np.ndarray, base_threshold_sq: float, start,
                   excluded: np.ndarray | None = None) -> tuple[object, np.ndarray]:
    """`gnc_tls` whose threshold follows `calibrated_threshold_sq` at its own solution (a few passes)."""
    threshold_sq = base_threshold_sq
    solution, weights = gnc_tls(solve, residual_sq_of, trusted, threshold_sq, start, excluded)
    for _ in range(MAX_SCALE_PASSES - 1):
        new_threshold_sq = calibrated_threshold_sq(base_threshold_sq, residual_sq_of(solution)[trusted])
        if new_threshold_sq <= threshold_sq * 1.01:
            break
        threshold_sq = new_threshold_sq
        solution, new_weights = gnc_tls(solve, residual_sq_of, trusted, threshold_sq, start, excluded)
        same = np.array_equal(new_weights > 0, weights > 0)
        weights = new_weights
        if same:
            break
    return solution, weights


def robust_initial_poses(n_vertices: int, edge_indices: np.ndarray, measurements: np.ndarray,
                         kappa: np.ndarray, tau: np.ndarray, trusted: np.ndarray, start_poses: np.ndarray,
                         inlier_probability: float = 0.99) -> tuple[np.ndarray, np.ndarray]:
    """(N, d+1, d+1) poses and (M,) bool inlier edges, vertex 0 held at `start_poses[0]`.

    start_poses : (N, d+1, d+1) the first residuals are taken there (the odometry chain).
    kappa, tau : (M,) SE-Sync rotation / translation weights; trusted : (M,) bool.
    The thresholds are the chi-square quantiles of `inlier_probability`: kappa ||R_j - R_i R~||_F^2
    is 2 kappa theta^2 to second order, chi-square with the rotation's degrees of freedom.
    """
    d = measurements.shape[1] - 1
    R_meas, t_meas = measurements[:, :d, :d], measurements[:, :d, d]
    i, j = edge_indices[:, 0], edge_indices[:, 1]
    anchor = start_poses[0]
    rot_dof = 1 if d == 2 else 3

    # 1. Rotations.
    def rotation_r2(R):
        return kappa * np.sum((R[j] - R[i] @ R_meas) ** 2, axis=(1, 2))

    # Edges at weight 0 leave the system altogether: wrong edges join random vertex pairs, and
    # even at a tiny weight their fill-in made each factorisation 5-10x slower. The trusted
    # odometry keeps the graph connected.
    def solve_rotations(w):
        on = w > 0
        return chordal_rotations(n_vertices, edge_indices[on], R_meas[on], kappa[on] * w[on], 0, anchor[:d, :d])

    R, w_rot = gnc_tls_scaled(solve_rotations, rotation_r2, trusted, chi2.ppf(inlier_probability, rot_dof),
                              start_poses[:, :d, :d])

    # 2. Translations, with the rotation outliers left out.
    def translation_r2(t):
        return tau * np.sum((t[j] - t[i] - np.einsum("mab,mb->ma", R[i], t_meas)) ** 2, axis=1)

    def solve_translations(w):
        on = w > 0
        return translations_given_rotations(R, edge_indices[on], t_meas[on], tau[on] * w[on], 0, anchor[:d, d])

    t, w_t = gnc_tls_scaled(solve_translations, translation_r2, trusted, chi2.ppf(inlier_probability, d),
                            start_poses[:, :d, d], excluded=w_rot == 0)
    poses = np.tile(np.eye(d + 1), (n_vertices, 1, 1))
    poses[:, :d, :d], poses[:, :d, d] = R, t
    return poses, (w_rot > 0) & (w_t > 0)
