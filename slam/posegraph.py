"""Pose-graph optimisation with GTSAM: an initialisation, then Levenberg-Marquardt (or GNC).

1. Initialise: the chordal relaxation or Shonan averaging for the rotations, then linear least
   squares for the translations (`slam.rotation_init`); or the poses composed along the odometry
   chain; or the poses the file gives.
2. Build the factor graph: one `BetweenFactorPose2/3` per edge. The noise model is the edge's
   full information (the g2o cost), or, with `isotropic`, SE-Sync's isotropic weights (the
   problem whose optima SE-Sync publishes): precision tau on the translation and 2 kappa on the
   rotation angle, since ||R(theta) - I||_F^2 = 2 theta^2 to second order.
3. Anchor the first vertex (or the FIX vertices) with a tight prior: the gauge.
4. Optimise with Levenberg-Marquardt, or with graduated non-convexity (truncated least squares,
   odometry edges known inliers, see `_robust_gnc`) when wrong loop closures are expected.

The library is shared by every job that owns a pose graph: it takes a `PoseGraph`
(datasets.g2o) and returns poses, objectives and per-edge inlier flags.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from datasets.g2o import PoseGraph, odometry_chain_poses
from slam.errors import SlamError
from slam.robust_init import calibrated_threshold_sq, robust_initial_poses
from slam.rotation_init import chordal_rotations, shonan_rotations, translations_given_rotations
from slam.sesync_objective import sesync_objective, sesync_weights

INITIALISATIONS = ("chordal", "shonan", "odometry", "file")
ROBUST = ("none", "gnc", "gnc-gtsam", "huber", "cauchy")
ANCHOR_SIGMA = 1e-6  # metres / radians: a gauge, not a measurement
GNC_INNER_ITERATIONS = 20
GNC_INNER_RELATIVE_TOL = 1e-5
MAX_RECLASSIFICATIONS = 8
READMIT_FACTOR = 10.0


@dataclass
class PoseGraphConfig:
    """Settings of `orchard-posegraph` and of the library call `optimise_pose_graph`.

    initialisation : chordal (default: chordal relaxation of the rotations), shonan (GTSAM's
        certifiable rotation averaging), odometry (compose the odometry chain) or file (the
        file's vertices, the odometry chain where it has none).
    isotropic : optimise SE-Sync's isotropic problem instead of the full-information g2o cost
        (on when comparing with the published SE-Sync optima).
    robust : none, gnc (graduated non-convexity with truncated least squares on the linear
        relaxations; odometry edges are known inliers), gnc-gtsam (the same first stage by
        GTSAM's GncLMOptimizer on the pose graph itself: slower), huber or cauchy (M-estimators
        on the loop edges).
    gnc_inlier_probability : a loop edge is an inlier while its whitened residual stays below
        the chi-square quantile of this probability.
    robust_kernel_width : Huber/Cauchy width in whitened units (sigmas).
    max_iterations / relative_error_tol / absolute_error_tol : Levenberg-Marquardt stopping.
    shonan_max_rank : highest rank Shonan averaging may lift to.
    """

    initialisation: str = "chordal"
    isotropic: bool = False
    robust: str = "none"
    gnc_inlier_probability: float = 0.99
    robust_kernel_width: float = 3.0
    max_iterations: int = 100
    relative_error_tol: float = 1e-10
    absolute_error_tol: float = 1e-12
    shonan_max_rank: int = 10

    def __post_init__(self):
        if self.initialisation not in INITIALISATIONS:
            raise ValueError(f"initialisation must be one of {', '.join(INITIALISATIONS)}, got {self.initialisation!r}")
        if self.robust not in ROBUST:
            raise ValueError(f"robust must be one of {', '.join(ROBUST)}, got {self.robust!r}")
        if not 0.0 < self.gnc_inlier_probability < 1.0:
            raise ValueError(f"gnc_inlier_probability must be in (0, 1), got {self.gnc_inlier_probability}")
        if self.robust_kernel_width <= 0:
            raise ValueError(f"robust_kernel_width must be positive, got {self.robust_kernel_width}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be at least 1, got {self.max_iterations}")
        if self.relative_error_tol < 0 or self.absolute_error_tol < 0:
            raise ValueError("error tolerances must be non-negative")
        if self.shonan_max_rank < 3:
            raise ValueError(f"shonan_max_rank must be at least 3, got {self.shonan_max_rank}")


@dataclass
class PoseGraphResult:
    """poses / initial_poses : (N, d+1, d+1) T_world_vertex; inliers : (M,) bool per edge
    (all True without GNC); summary : the figures (objectives, iterations, times)."""

    poses: np.ndarray
    initial_poses: np.ndarray
    inliers: np.ndarray
    summary: dict = field(default_factory=dict)


def odometry_edges(graph: PoseGraph) -> np.ndarray:
    """(M,) bool: edges between consecutive vertex ids (the odometry, not loop closures)."""
    return np.abs(graph.edges[:, 1] - graph.edges[:, 0]) == 1


# ---------------------------------------------------------------------------------------------
# 1. Initialisation


def initial_poses(graph: PoseGraph, config: PoseGraphConfig) -> tuple[np.ndarray, dict]:
    """(N, d+1, d+1) initial poses by `config.initialisation`, and a report of the step.

    With FIX vertices the poses are moved rigidly so that the first of them sits where the file
    puts it (the anchor then holds every FIX vertex there).
    """
    poses, report = _initial_poses(graph, config)
    if graph.fixed_ids:
        f = int(np.searchsorted(graph.ids, graph.fixed_ids[0]))
        poses = np.einsum("ab,nbc->nac", graph.poses[f] @ np.linalg.inv(poses[f]), poses)
    return poses, report


def _initial_poses(graph: PoseGraph, config: PoseGraphConfig) -> tuple[np.ndarray, dict]:
    d = graph.dim
    if config.initialisation == "file":
        return graph.poses.copy(), {}
    if config.initialisation == "odometry":
        return odometry_chain_poses(graph), {}
    idx = graph.edge_indices
    kappa, tau = sesync_weights(graph.information)
    R_meas, t_meas = graph.measurements[:, :d, :d], graph.measurements[:, :d, d]
    anchor = graph.poses[0]
    report = {}
    R = chordal_rotations(len(graph.ids), idx, R_meas, kappa, 0, anchor[:d, :d])
    if config.initialisation == "shonan":
        R_shonan, report = shonan_rotations(len(graph.ids), idx, R_meas, kappa, initial=R,
                                            p_max=config.shonan_max_rank)
        R = np.einsum("ab,nbc->nac", anchor[:d, :d], R_shonan)
    t = translations_given_rotations(R, idx, t_meas, tau, 0, anchor[:d, d])
    poses = np.tile(np.eye(d + 1), (len(R), 1, 1))
    poses[:, :d, :d], poses[:, :d, d] = R, t
    return poses, report


# ---------------------------------------------------------------------------------------------
# 2.-3. Factor graph


def _pose(d: int, T: np.ndarray):
    import gtsam

    if d == 2:
        return gtsam.Pose2(T[0, 2], T[1, 2], np.arctan2(T[1, 0], T[0, 0]))
    return gtsam.Pose3(T)


def to_values(poses: np.ndarray):
    """gtsam.Values with key k = row k of `poses` (N, d+1, d+1)."""
    import gtsam

    d = poses.shape[1] - 1
    values = gtsam.Values()
    for k in range(len(poses)):
        values.insert(k, _pose(d, poses[k]))
    return values


def from_values(values, n: int, d: int) -> np.ndarray:
    at = values.atPose2 if d == 2 else values.atPose3
    return np.array([at(k).matrix() for k in range(n)])


def edge_noise_models(graph: PoseGraph, isotropic: bool) -> list:
    """One GTSAM noise model per edge, in GTSAM's tangent order ((x, y, theta) / (rot, trans))."""
    import gtsam

    models = []
    if isotropic:
        kappa, tau = sesync_weights(graph.information)
        if graph.dim == 2:
            precisions = np.stack([tau, tau, 2.0 * kappa], axis=1)
        else:
            precisions = np.concatenate([np.repeat(2.0 * kappa[:, None], 3, 1), np.repeat(tau[:, None], 3, 1)], axis=1)
        for p in precisions:
            models.append(gtsam.noiseModel.Diagonal.Precisions(p))
        return models
    information = graph.information
    if graph.dim == 3:
        order = [3, 4, 5, 0, 1, 2]
        information = information[:, order][:, :, order]
    for info in information:
        models.append(gtsam.noiseModel.Gaussian.Information(info))
    return models


def _robust(model, kind: str, width: float):
    import gtsam

    if kind == "huber":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(width), model)
    if kind == "cauchy":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(width), model)
    return model


def build_factor_graph(graph: PoseGraph, isotropic: bool, robust: str = "none", kernel_width: float = 3.0):
    """gtsam.NonlinearFactorGraph: one between factor per edge (factor k = edge k), no anchor."""
    import gtsam

    d = graph.dim
    Between = gtsam.BetweenFactorPose2 if d == 2 else gtsam.BetweenFactorPose3
    idx = graph.edge_indices
    loops = ~odometry_edges(graph)
    factors = gtsam.NonlinearFactorGraph()
    for k, model in enumerate(edge_noise_models(graph, isotropic)):
        if loops[k] and robust in ("huber", "cauchy"):
            model = _robust(model, robust, kernel_width)
        factors.add(Between(int(idx[k, 0]), int(idx[k, 1]), _pose(d, graph.measurements[k]), model))
    return factors


def add_anchor(factors, graph: PoseGraph, poses: np.ndarray) -> None:
    """Hold the FIX vertices where the file puts them, or else the first vertex at `poses`: the gauge."""
    import gtsam

    d = graph.dim
    Prior = gtsam.PriorFactorPose2 if d == 2 else gtsam.PriorFactorPose3
    dof = 3 if d == 2 else 6
    if graph.fixed_ids:
        rows, held = np.searchsorted(graph.ids, graph.fixed_ids), graph.poses
    else:
        rows, held = [0], poses
    for r in rows:
        factors.add(Prior(int(r), _pose(d, held[r]), gtsam.noiseModel.Isotropic.Sigma(dof, ANCHOR_SIGMA)))


# ---------------------------------------------------------------------------------------------
# 4. Optimisation


def _lm_params(config: PoseGraphConfig):
    import gtsam

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(config.max_iterations)
    params.setRelativeErrorTol(config.relative_error_tol)
    params.setAbsoluteErrorTol(config.absolute_error_tol)
    return params


def _lm(factors, initial, config: PoseGraphConfig):
    """(values, iterations) of Levenberg-Marquardt."""
    import gtsam

    optimizer = gtsam.LevenbergMarquardtOptimizer(factors, initial, _lm_params(config))
    try:
        values = optimizer.optimize()
    except RuntimeError as exc:
        if "ndetermin" in str(exc):
            raise SlamError("the pose graph is under-constrained (indeterminant linear system)") from None
        raise
    return values, int(optimizer.iterations())


def _gnc_inliers(factors, initial, graph: PoseGraph, config: PoseGraphConfig) -> np.ndarray:
    """(M,) bool inlier edges by GNC with truncated least squares; odometry and anchors known inliers."""
    import gtsam

    n_edges = len(graph.edges)
    # Each GNC step re-solves the whole graph: a loose inner solve is enough to move the weights.
    inner = _lm_params(config)
    inner.setMaxIterations(GNC_INNER_ITERATIONS)
    inner.setRelativeErrorTol(GNC_INNER_RELATIVE_TOL)
    params = gtsam.GncLMParams(inner)
    params.setLossType(gtsam.GncLossType.TLS)
    known = np.flatnonzero(odometry_edges(graph)).tolist() + list(range(n_edges, factors.size()))
    params.setKnownInliers(known)
    optimizer = gtsam.GncLMOptimizer(factors, initial, params)
    optimizer.setInlierCostThresholdsAtProbability(config.gnc_inlier_probability)
    optimizer.optimize()
    return np.asarray(optimizer.getWeights())[:n_edges] > 0.5


def whitened_chi2(factors, values, n_edges: int) -> np.ndarray:
    """(M,) squared whitened residual of the first `n_edges` factors at `values`."""
    return np.array([2.0 * factors.at(k).error(values) for k in range(n_edges)])


def edge_subgraph(graph: PoseGraph, keep: np.ndarray) -> PoseGraph:
    """`graph` with only the edges where `keep` (M,) is True (vertices unchanged)."""
    return graph.with_edges(graph.edges[keep], graph.measurements[keep], graph.information[keep])


def _robust_gnc(graph: PoseGraph, config: PoseGraphConfig):
    """(start poses, values, inliers (M,)) of the three-stage outlier rejection.

    A. GNC from the odometry chain (odometry edges are trusted; a rotation relaxation over all
       edges would average the wrong ones in) gives a first inlier set: on the chordal and
       translation relaxations (`slam.robust_init`), or with `gnc-gtsam` GTSAM's GncLMOptimizer.
    B. The configured initialisation and LM on that inlier set alone: near the clean optimum.
    C. Every loop edge is re-judged by its chi-square at that estimate (the relaxations may drop
       true edges whose residual was large far from the optimum) against the chi-square quantile
       or twice the worst odometry residual, whichever is larger, and LM re-runs on the new set,
       until the set stops changing.
    """
    from scipy.stats import chi2

    d = graph.dim
    n_edges = len(graph.edges)
    factors = build_factor_graph(graph, config.isotropic)
    chain = odometry_chain_poses(graph)
    if config.robust == "gnc-gtsam":
        anchored = build_factor_graph(graph, config.isotropic)
        add_anchor(anchored, graph, chain)
        inliers = _gnc_inliers(anchored, to_values(chain), graph, config)
    else:
        kappa, tau = sesync_weights(graph.information)
        _, inliers = robust_initial_poses(len(graph.ids), graph.edge_indices, graph.measurements, kappa, tau,
                                          odometry_edges(graph), chain, config.gnc_inlier_probability)
    threshold = chi2.ppf(config.gnc_inlier_probability, 3 if d == 2 else 6)
    loops = ~odometry_edges(graph)
    start = None
    values = None
    tried = np.zeros(n_edges, dtype=bool)
    for _ in range(MAX_RECLASSIFICATIONS):
        sub = edge_subgraph(graph, inliers)
        if start is None:
            start, _ = initial_poses(sub, config)
            values = to_values(start)
        sub_factors = build_factor_graph(sub, config.isotropic)
        add_anchor(sub_factors, sub, start)
        values, _ = _lm(sub_factors, values, config)
        residual_sq = whitened_chi2(factors, values, n_edges)
        limit = calibrated_threshold_sq(threshold, residual_sq[~loops])
        keep = ~loops | (residual_sq <= limit)
        # Rejected edges not far beyond the limit get one more chance: a true edge left out of
        # an estimate it would have bent looks worse there than it is.
        candidates = loops & ~inliers & ~tried & (residual_sq <= READMIT_FACTOR * limit)
        tried |= candidates
        judged = keep | candidates
        if np.array_equal(judged, inliers):
            break
        inliers = judged
    return start, values, keep


def optimise_pose_graph(graph: PoseGraph, config: PoseGraphConfig | None = None) -> PoseGraphResult:
    """Optimise `graph` from the initialisation `config` asks for; see the module docstring."""
    config = config or PoseGraphConfig()
    d, n = graph.dim, len(graph.ids)
    idx = graph.edge_indices
    t0 = time.perf_counter()
    start, init_report = (None, {}) if config.robust.startswith("gnc") else initial_poses(graph, config)
    t_init = time.perf_counter() - t0

    t1 = time.perf_counter()
    n_edges = len(graph.edges)
    full = build_factor_graph(graph, isotropic=False)  # the g2o cost, for its chi-square
    if config.robust in ("gnc", "gnc-gtsam"):
        start, values, inliers = _robust_gnc(graph, config)
        initial = to_values(start)
        iterations = None
    else:
        if config.isotropic or config.robust != "none":
            factors = build_factor_graph(graph, config.isotropic, config.robust, config.robust_kernel_width)
        else:
            factors = full  # the anchor goes after the edges, which alone count in the chi-square
        add_anchor(factors, graph, start)
        initial = to_values(start)
        values, iterations = _lm(factors, initial, config)
        inliers = np.ones(n_edges, dtype=bool)
    t_opt = time.perf_counter() - t1
    poses = from_values(values, n, d)

    def objectives(P, V):
        return {"sesync": sesync_objective(P, idx, graph.measurements, graph.information),
                "g2o_chi2": float(whitened_chi2(full, V, n_edges).sum())}

    before, after = objectives(start, initial), objectives(poses, values)
    summary = {
        "dimension": d, "vertices": n, "edges": len(graph.edges),
        "loop_edges": int((~odometry_edges(graph)).sum()),
        "initialisation": config.initialisation, "isotropic": config.isotropic, "robust": config.robust,
        "sesync_objective_initial": before["sesync"], "sesync_objective": after["sesync"],
        "g2o_chi2_initial": before["g2o_chi2"], "g2o_chi2": after["g2o_chi2"],
        "iterations": iterations,
        "rejected_edges": int((~inliers).sum()),
        "time_init_s": t_init, "time_optimise_s": t_opt, "time_s": t_init + t_opt,
    }
    if init_report:
        summary["shonan"] = init_report
    return PoseGraphResult(poses, start, inliers, summary)


def refine_poses(graph: PoseGraph, poses: np.ndarray, robust: str = "none", kernel_width: float = 3.0,
                 max_iterations: int = 20) -> tuple[np.ndarray, int]:
    """Levenberg-Marquardt on `graph` (full-information cost, `robust` kernel on the loop edges)
    from `poses` (N, d+1, d+1), the first vertex held there -> (optimised poses, iterations).
    For a caller that keeps a good estimate between calls (an incremental SLAM front end)."""
    factors = build_factor_graph(graph, False, robust, kernel_width)
    add_anchor(factors, graph, poses)
    config = PoseGraphConfig(max_iterations=max_iterations, relative_error_tol=1e-6, absolute_error_tol=1e-9)
    values, iterations = _lm(factors, to_values(poses), config)
    return from_values(values, len(poses), graph.dim), iterations
