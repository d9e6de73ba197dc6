"""Initial poses for pose-graph optimisation: rotations first, then translations.

- `chordal_rotations`: the chordal relaxation (Martinec & Pajdla 2007; Carlone et al. 2015):
  least squares over unconstrained d x d matrices, sum kappa ||R_j - R_i R~_ij||_F^2 with the
  first rotation held, then each matrix projected onto SO(d). The rows of the rotations decouple,
  so one sparse factorisation solves all d of them.
- `shonan_rotations`: GTSAM's Shonan averaging (Dellaert et al. 2020), certifiably the global
  optimum of the same rotation cost when its certificate holds.
- `translations_given_rotations`: sum tau ||t_j - t_i - R_i t~_ij||^2 is linear in the
  translations once the rotations are fixed; the coordinates decouple too.

Shapes: rotations (N, d, d), edge_indices (M, 2) into the vertex rows, measurements (M, d+1, d+1).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix, csc_matrix
from scipy.sparse.linalg import splu


def project_to_rotations(matrices: np.ndarray) -> np.ndarray:
    """(N, d, d) -> the nearest rotation matrices in Frobenius norm (SVD, det +1)."""
    U, _, Vt = np.linalg.svd(matrices)
    det = np.linalg.det(U @ Vt)
    U[:, :, -1] *= det[:, None]
    return U @ Vt


def _solve_normal(A: csc_matrix, rhs: np.ndarray) -> np.ndarray:
    """Least squares of A x = rhs (several right-hand sides) via the sparse normal equations."""
    AtA = (A.T @ A).tocsc()
    # Symmetric positive definite: no pivoting search, a symmetric ordering (1.6x faster).
    lu = splu(AtA, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve(np.asarray(A.T @ rhs))


def chordal_rotations(n_vertices: int, edge_indices: np.ndarray, R_meas: np.ndarray, kappa: np.ndarray,
                      anchor: int = 0, R_anchor: np.ndarray | None = None) -> np.ndarray:
    """(N, d, d) rotations from the chordal relaxation, vertex `anchor` held at `R_anchor`.

    For a row y_i of R_i (as a column), R_j = R_i R~ reads y_j - R~^T y_i = 0: the same sparse
    system for every row, solved once with d right-hand sides.
    """
    M, d = len(edge_indices), R_meas.shape[1]
    R_anchor = np.eye(d) if R_anchor is None else R_anchor
    w = np.sqrt(kappa)
    i, j = edge_indices[:, 0], edge_indices[:, 1]
    eq = (np.arange(M)[:, None] * d + np.arange(d)[None, :])  # (M, d) equation rows
    # +sqrt(kappa) I on y_j
    rows_j = eq.ravel()
    cols_j = (j[:, None] * d + np.arange(d)[None, :]).ravel()
    vals_j = np.repeat(w, d)
    # -sqrt(kappa) R~^T on y_i: equation row a, unknown column b gets -R~[b, a]
    rows_i = np.repeat(eq, d, axis=1).ravel()
    cols_i = np.tile(i[:, None] * d + np.arange(d)[None, :], (1, d)).ravel()
    vals_i = (-w[:, None, None] * np.transpose(R_meas, (0, 2, 1))).ravel()
    A = coo_matrix((np.concatenate([vals_j, vals_i]), (np.concatenate([rows_j, rows_i]),
                   np.concatenate([cols_j, cols_i]))), shape=(M * d, n_vertices * d)).tocsc()
    keep = np.ones(n_vertices * d, dtype=bool)
    keep[anchor * d:(anchor + 1) * d] = False
    # Known anchor rows move to the right-hand side: one column per row of R_anchor.
    rhs = -(A[:, ~keep] @ R_anchor.T)
    Y = _solve_normal(A[:, keep], rhs)
    full = np.zeros((n_vertices * d, d))
    full[keep] = Y
    full[~keep] = R_anchor.T
    # full[i*d + b, r] = R_i[r, b]
    R = full.reshape(n_vertices, d, d).transpose(0, 2, 1)
    return project_to_rotations(R)


def translations_given_rotations(rotations: np.ndarray, edge_indices: np.ndarray, t_meas: np.ndarray,
                                 tau: np.ndarray, anchor: int = 0, t_anchor: np.ndarray | None = None) -> np.ndarray:
    """(N, d) translations minimising sum tau ||t_j - t_i - R_i t~||^2, vertex `anchor` held."""
    n, d = rotations.shape[0], rotations.shape[1]
    t_anchor = np.zeros(d) if t_anchor is None else t_anchor
    M = len(edge_indices)
    w = np.sqrt(tau)
    i, j = edge_indices[:, 0], edge_indices[:, 1]
    rows = np.concatenate([np.arange(M), np.arange(M)])
    A = coo_matrix((np.concatenate([w, -w]), (rows, np.concatenate([j, i]))), shape=(M, n)).tocsc()
    b = w[:, None] * np.einsum("mab,mb->ma", rotations[i], t_meas)  # (M, d)
    keep = np.ones(n, dtype=bool)
    keep[anchor] = False
    rhs = b - A[:, [anchor]] @ t_anchor[None, :]
    out = np.empty((n, d))
    out[keep] = _solve_normal(A[:, keep], rhs)
    out[anchor] = t_anchor
    return out


def shonan_rotations(n_vertices: int, edge_indices: np.ndarray, R_meas: np.ndarray, kappa: np.ndarray,
                     initial: np.ndarray | None = None, p_max: int = 10) -> tuple[np.ndarray, dict]:
    """(N, d, d) rotations from GTSAM's Shonan averaging, and its report (rank reached, certificate).

    The rotations are returned in the frame where vertex 0 is the identity (its gauge).
    """
    import gtsam

    d = R_meas.shape[1]
    # Shonan's Frobenius cost weighs each edge by 1/sigma^2: 2 kappa, the SE-Sync weight up to a common factor.
    if d == 2:
        # The 2D bindings take pose factors and keep their rotation sigma.
        measurements = [gtsam.BetweenFactorPose2(
            int(edge_indices[k, 0]), int(edge_indices[k, 1]),
            gtsam.Pose2(0.0, 0.0, float(np.arctan2(R_meas[k, 1, 0], R_meas[k, 0, 0]))),
            gtsam.noiseModel.Diagonal.Precisions(np.array([1.0, 1.0, 2.0 * kappa[k]])))
            for k in range(len(edge_indices))]
        Shonan = gtsam.ShonanAveraging2
        params = gtsam.ShonanAveragingParameters2(gtsam.LevenbergMarquardtParams.CeresDefaults())
        make = lambda R: gtsam.Rot2.fromCosSin(R[0, 0], R[1, 0])  # noqa: E731
    else:
        measurements = gtsam.BinaryMeasurementsRot3()
        for k in range(len(edge_indices)):
            noise = gtsam.noiseModel.Isotropic.Precision(3, float(2.0 * kappa[k]))
            measurements.append(gtsam.BinaryMeasurementRot3(
                int(edge_indices[k, 0]), int(edge_indices[k, 1]), gtsam.Rot3(R_meas[k]), noise))
        Shonan = gtsam.ShonanAveraging3
        params = gtsam.ShonanAveragingParameters3(gtsam.LevenbergMarquardtParams.CeresDefaults())
        make = lambda R: gtsam.Rot3(R)  # noqa: E731
    params.setCertifyOptimality(True)
    shonan = Shonan(measurements, params)
    if initial is None:
        start = shonan.initializeRandomly()
    else:
        start = gtsam.Values()
        for k in range(n_vertices):
            start.insert(k, make(initial[k]))
    result, min_eigenvalue = shonan.run(start, d, max(p_max, d))
    get = result.atRot2 if d == 2 else result.atRot3
    R = np.array([get(k).matrix() for k in range(n_vertices)])
    R = np.einsum("ab,nbc->nac", R[0].T, R)
    return R, {"min_eigenvalue": float(min_eigenvalue), "certified": bool(min_eigenvalue > -1e-4)}
