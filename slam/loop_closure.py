"""Loop closure over keyframes: candidates, geometric verification, a robust pose graph.

1. Candidates (`slam.place_recognition`): radius search on the odometry ranked by scan context
   within a session; scan context alone across sessions.
2. Verification: point-to-plane ICP (Open3D, coarse to fine, Tukey kernel) of the two local
   clouds from the candidate's guess; accepted when both clouds overlap (share of points with a
   partner within `inlier_m`, each way) and the inlier RMSE is small. Sessions are placed in one
   frame by the verified cross-session closures that agree with each other.
3. The graph: one Pose3 per keyframe, odometry between-factors whose sigmas grow with the travel
   between keyframes (the odometry's drift model), the verified closures, a prior on the first
   keyframe. GNC with truncated least squares (odometry and prior known inliers, as in
   `slam.posegraph`), then Levenberg-Marquardt on the inliers and a chi-square check of each.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datasets.config import require
from datasets.records import Trajectory
from datasets.transforms import invert, make_T
from slam.deskew import poses_at_ns
from slam.errors import SlamError
from slam.keyframes import KeyframeConfig, Keyframes
from slam.place_recognition import PlaceRecognitionConfig


class SessionsDoNotOverlapError(SlamError):
    """Several recordings were given, but no verified place links one of them to the others."""


@dataclass
class VerificationConfig:
    voxel_m: float = 0.3             # clouds thinned to this for ICP
    scales_m: tuple[float, ...] = (2.0, 1.0, 0.5)  # correspondence distances, coarse to fine
    iterations: int = 30
    inlier_m: float = 0.3            # overlap: a point with a partner this close
    min_overlap: float = 0.55        # share of points with a partner, each way
    max_rmse_m: float = 0.15
    normal_radius_m: float = 1.0

    def __post_init__(self):
        for name in ("voxel_m", "inlier_m", "max_rmse_m", "normal_radius_m"):
            require(getattr(self, name) > 0, f"verification {name} must be positive")
        require(self.iterations >= 1, "verification iterations must be >= 1")
        require(0 < self.min_overlap <= 1, "verification min_overlap must lie in (0, 1]")


@dataclass
class GraphConfig:
    translation_drift: float = 0.01        # odometry sigma per metre of travel (share)
    rotation_drift_rad_per_m: float = 0.002
    rotation_drift_per_rad: float = 0.01
    min_translation_sigma_m: float = 0.02
    min_rotation_sigma_rad: float = 0.002
    closure_translation_sigma_m: float = 0.10
    closure_rotation_sigma_rad: float = 0.01
    inlier_probability: float = 0.99
    session_agreement_m: float = 3.0       # cross-session closures agreeing on the frames' offset
    session_agreement_rad: float = 0.15

    def __post_init__(self):
        for name in ("translation_drift", "rotation_drift_rad_per_m", "rotation_drift_per_rad", "min_translation_sigma_m",
                     "min_rotation_sigma_rad", "closure_translation_sigma_m", "closure_rotation_sigma_rad",
                     "session_agreement_m", "session_agreement_rad"):
            require(getattr(self, name) > 0, f"graph {name} must be positive")
        require(0 < self.inlier_probability < 1, "graph inlier_probability must lie in (0, 1)")


@dataclass
class LoopClosureConfig:
    """Settings of the back end. enabled: run it; off below `min_run_length_m` of odometry
    travel (a loop needs more path than `place.min_separation_m`); several sessions always run it."""

    enabled: bool = True
    min_run_length_m: float = 40.0
    keyframes: KeyframeConfig = field(default_factory=KeyframeConfig)
    place: PlaceRecognitionConfig = field(default_factory=PlaceRecognitionConfig)
    verification: VerificationConfig = field(default_factory=VerificationConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)

    def __post_init__(self):
        require(self.min_run_length_m >= 0, "min_run_length_m must be >= 0")


@dataclass
class Verification:
    T_i_j: np.ndarray        # (4, 4) keyframe j in keyframe i
    overlap: float           # the smaller of the two ways
    rmse_m: float
    accepted: bool


@dataclass
class LoopClosureResult:
    """poses (K, 4, 4) optimised T_map_base per keyframe (map = session 0's odometry frame);
    closures : one dict per verified candidate (the rows of loop_closures.csv);
    T_map_session (S, 4, 4) : each session's odometry frame in the map (the initial alignment)."""

    poses: np.ndarray
    closures: list
    T_map_session: np.ndarray
    summary: dict = field(default_factory=dict)


# --- 2. verification -------------------------------------------------------------------------
def _o3d_cloud(points: np.ndarray, voxel_m: float, normal_radius_m: float | None = None):
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    cloud = cloud.voxel_down_sample(voxel_m)
    if normal_radius_m is not None:
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius_m, max_nn=20))
    return cloud


def verify(cloud_i: np.ndarray, cloud_j: np.ndarray, T_guess_i_j: np.ndarray, config: VerificationConfig) -> Verification:
    """Register keyframe j's cloud (N, 3) onto keyframe i's (M, 3) from `T_guess_i_j` (4, 4)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    target = _o3d_cloud(cloud_i, config.voxel_m, config.normal_radius_m)
    source = _o3d_cloud(cloud_j, config.voxel_m)
    T = np.asarray(T_guess_i_j, np.float64)
    if len(source.points) < 100 or len(target.points) < 100:
        return Verification(T, 0.0, np.inf, False)
    criteria = reg.ICPConvergenceCriteria(max_iteration=config.iterations)
    for d in config.scales_m:
        method = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=d))
        T = reg.registration_icp(source, target, d, T, method, criteria).transformation
    forward = reg.evaluate_registration(source, target, config.inlier_m, T)
    backward = reg.evaluate_registration(target, source, config.inlier_m, np.linalg.inv(T))
    overlap = float(min(forward.fitness, backward.fitness))
    rmse = float(forward.inlier_rmse) if forward.fitness > 0 else np.inf
    ok = overlap >= config.min_overlap and rmse <= config.max_rmse_m
    return Verification(np.asarray(T), overlap, rmse, bool(ok))


# --- 1 + 2. candidates and their verification --------------------------------------------------
def _yaw(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


def _planar_T(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return make_T(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3))


def find_closures(kf: Keyframes, config: LoopClosureConfig, progress=None) -> tuple[list, dict]:
    """Verified candidates -> (closure rows, candidate counts). Within a session the guess is the
    odometry's relative pose; across sessions the descriptor's yaw and no offset."""
    from slam.place_recognition import (descriptor_candidates, radius_candidates, rank_by_descriptor,
                                        scan_context, shift_to_yaw_rad)

    pc = config.place
    descs = np.stack([scan_context(c, pc) for c in kf.clouds])
    near = radius_candidates(kf.poses[:, :3, 3], kf.travelled_m, kf.session, pc)
    within, d_within, _ = rank_by_descriptor(near, descs, pc, pc.max_descriptor_distance_within)
    cross = descriptor_candidates(descs, kf.travelled_m, kf.session, pc, cross_session_only=True)
    across, d_across, s_across = rank_by_descriptor(cross, descs, pc, pc.max_descriptor_distance)
    counts = {"radius_candidates": int(len(near)), "radius_ranked": int(len(within)),
              "cross_session_candidates": int(len(cross)), "cross_session_ranked": int(len(across))}
    rows = []
    jobs = [(i, j, "radius", d, invert(kf.poses[i]) @ kf.poses[j]) for (i, j), d in zip(within, d_within)]
    jobs += [(i, j, "descriptor", d, _planar_T(shift_to_yaw_rad(s, pc.sectors)))
             for (i, j), d, s in zip(across, d_across, s_across)]
    for n, (i, j, source, dist, guess) in enumerate(jobs):
        v = verify(kf.clouds[i], kf.clouds[j], guess, config.verification)
        rows.append({"i": int(i), "j": int(j), "session_i": int(kf.session[i]), "session_j": int(kf.session[j]),
                     "stamp_i_ns": int(kf.stamps_ns[i]), "stamp_j_ns": int(kf.stamps_ns[j]), "source": source,
                     "descriptor_distance": float(dist), "overlap": v.overlap, "rmse_m": v.rmse_m,
                     "T_i_j": v.T_i_j, "status": "verified" if v.accepted else "rejected: registration"})
        if progress is not None:
            progress(n + 1, len(jobs))
    return rows, counts


# --- sessions in one frame -----------------------------------------------------------------
def _session_offsets(kf: Keyframes, rows: list, config: GraphConfig, n_sessions: int) -> np.ndarray:
    """(S, 4, 4) T_map_session from the largest group of mutually agreeing cross-session closures
    per session (session 0 is the map); closures outside the group are marked rejected."""
    T_map = [np.eye(4)] + [None] * (n_sessions - 1)
    for _ in range(n_sessions):
        for s in range(1, n_sessions):
            if T_map[s] is not None:
                continue
            links = [r for r in rows if r["status"] == "verified" and {r["session_i"], r["session_j"]} & {s}
                     and T_map[r["session_j"] if r["session_i"] == s else r["session_i"]] is not None
                     and r["session_i"] != r["session_j"]]
            if not links:
                continue
            estimates = []
            for r in links:  # T_map_s through this closure
                i, j, T_i_j = r["i"], r["j"], r["T_i_j"]
                if r["session_j"] == s:
                    estimates.append(T_map[r["session_i"]] @ kf.poses[i] @ T_i_j @ invert(kf.poses[j]))
                else:
                    estimates.append(T_map[r["session_j"]] @ kf.poses[j] @ invert(T_i_j) @ invert(kf.poses[i]))
            E = np.stack(estimates)
            dt = np.linalg.norm(E[:, None, :2, 3] - E[None, :, :2, 3], axis=2)
            yaw = np.arctan2(E[:, 1, 0], E[:, 0, 0])
            dyaw = np.abs(np.angle(np.exp(1j * (yaw[:, None] - yaw[None, :]))))
            agree = (dt <= config.session_agreement_m) & (dyaw <= config.session_agreement_rad)
            best = int(np.argmax(agree.sum(axis=1)))
            members = agree[best]
            T_map[s] = E[best]
            for r, ok in zip(links, members):
                if not ok:
                    r["status"] = "rejected: disagrees with the session alignment"
    missing = [s for s in range(1, n_sessions) if T_map[s] is None]
    if missing:
        names = ", ".join(kf.frames[s] if s < len(kf.frames) else str(s) for s in missing)
        raise SessionsDoNotOverlapError(f"session(s) {names} share no verified place with the others: "
                                        "the recordings do not overlap (or look too different to match)")
    return np.stack(T_map)


# --- 3. the pose graph -----------------------------------------------------------------------
def _odometry_noise(T_rel: np.ndarray, config: GraphConfig):
    import gtsam

    d = float(np.linalg.norm(T_rel[:3, 3]))
    angle = float(np.arccos(np.clip((np.trace(T_rel[:3, :3]) - 1) / 2, -1.0, 1.0)))
    st = max(config.min_translation_sigma_m, config.translation_drift * d)
    sr = max(config.min_rotation_sigma_rad, config.rotation_drift_rad_per_m * d + config.rotation_drift_per_rad * angle)
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([sr, sr, sr, st, st, st]))


def optimise(kf: Keyframes, rows: list, T_map_session: np.ndarray, config: GraphConfig) -> np.ndarray:
    """(K, 4, 4) optimised poses; rows whose closure GNC or the chi-square check rejects are marked."""
    import gtsam
    from scipy.stats import chi2

    initial_poses = np.einsum("kab,kbc->kac", T_map_session[kf.session], kf.poses)
    factors = gtsam.NonlinearFactorGraph()
    factors.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(initial_poses[0]), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    for k in range(len(kf) - 1):
        if kf.session[k] == kf.session[k + 1]:
            T_rel = invert(kf.poses[k]) @ kf.poses[k + 1]
            factors.add(gtsam.BetweenFactorPose3(k, k + 1, gtsam.Pose3(T_rel), _odometry_noise(T_rel, config)))
    known = list(range(factors.size()))
    loop_model = gtsam.noiseModel.Diagonal.Sigmas(np.array([config.closure_rotation_sigma_rad] * 3 +
                                                           [config.closure_translation_sigma_m] * 3))
    used = [r for r in rows if r["status"] == "verified"]
    for r in used:
        factors.add(gtsam.BetweenFactorPose3(r["i"], r["j"], gtsam.Pose3(r["T_i_j"]), loop_model))
    values = gtsam.Values()
    for k, T in enumerate(initial_poses):
        values.insert(k, gtsam.Pose3(T))
    if not used:
        return initial_poses
    # GNC (truncated least squares) over the closures, the odometry and the prior known inliers.
    params = gtsam.GncLMParams()
    params.setLossType(gtsam.GncLossType.TLS)
    params.setKnownInliers(known)
    gnc = gtsam.GncLMOptimizer(factors, values, params)
    gnc.setInlierCostThresholdsAtProbability(config.inlier_probability)
    gnc.optimize()
    weights = np.asarray(gnc.getWeights())[len(known):]
    inlier = weights > 0.5
    threshold = chi2.ppf(config.inlier_probability, 6)
    for _ in range(5):  # LM on the inliers, then every closure judged by its chi-square there
        sub = gtsam.NonlinearFactorGraph()
        for k in known:
            sub.add(factors.at(k))
        for n in np.flatnonzero(inlier):
            sub.add(factors.at(len(known) + n))
        values = gtsam.LevenbergMarquardtOptimizer(sub, values, gtsam.LevenbergMarquardtParams()).optimize()
        chi = np.array([2.0 * factors.at(len(known) + n).error(values) for n in range(len(used))])
        judged = chi <= threshold
        if np.array_equal(judged, inlier):
            break
        inlier = judged
    for r, ok, c in zip(used, inlier, chi):
        r["chi2"] = float(c)
        r["status"] = "accepted" if ok else "rejected: graph (chi-square)"
    return np.stack([values.atPose3(k).matrix() for k in range(len(kf))])


def close_loops(kf: Keyframes, config: LoopClosureConfig, progress=None) -> LoopClosureResult:
    """Candidates, verification, session alignment and the optimised keyframe poses of `kf`."""
    n_sessions = int(kf.session.max()) + 1
    rows, counts = find_closures(kf, config, progress)
    T_map_session = _session_offsets(kf, rows, config.graph, n_sessions)
    poses = optimise(kf, rows, T_map_session, config.graph)
    status = [r["status"] for r in rows]
    summary = {**counts, "keyframes": len(kf), "sessions": n_sessions, "verified": len(rows),
               "accepted": status.count("accepted"),
               "rejected": len(rows) - status.count("accepted")}
    return LoopClosureResult(poses, rows, T_map_session, summary)


def corrected_trajectory(trajectory: Trajectory, kf_stamps_ns: np.ndarray, kf_odometry: np.ndarray,
                         kf_optimised: np.ndarray, frame: str) -> Trajectory:
    """The scan-rate `trajectory` moved by the keyframes' corrections T_opt T_odom^-1 (K, 4, 4),
    interpolated between keyframes (held beyond the first and last)."""
    corrections = np.einsum("kab,kbc->kac", kf_optimised, invert(kf_odometry))
    if len(kf_stamps_ns) == 1:
        C = np.repeat(corrections, len(trajectory), axis=0)
    else:
        C = poses_at_ns(np.asarray(kf_stamps_ns, np.int64), corrections, trajectory.stamps_ns)
    return Trajectory(trajectory.stamps_ns, np.einsum("nab,nbc->nac", C, trajectory.poses), frame, trajectory.body)
