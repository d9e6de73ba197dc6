"""2D SLAM for a planar laser with odometry: scan-to-submap matching, keyframes, a GTSAM pose
graph with verified loop closures (Olson 2009 matching, Cartographer-style submaps). Without
odometry `slam2d_pipeline.ConstantVelocity` stands in for it and every scan is matched.

Per scan (`Slam2d.add_scan`):
1. Predict the laser pose from the odometry increment since the last matched scan.
2. Scans that barely moved are not matched; they ride on the odometry.
3. Correlative search around the prediction on the submap of the last keyframes (their points
   that another keyframe seen from elsewhere confirms, `slam.submap2d`), then Gauss-Newton
   point-to-line with the odometry as prior, on the scan points near the submap.
4. A scan far enough from the last keyframe becomes one: an edge to the previous keyframe (the
   front end's relative pose, the match's information), the submap is rebuilt.
5. Loop closure (`slam.closures2d`): the nearest old keyframe within the search radius is
   verified against its own submap; consistent closures join the graph and the graph is
   re-optimised (Levenberg-Marquardt, robust kernel on loop edges, `slam.posegraph`).
`finish` optimises once more and gives every scan its pose, relative to its keyframe; then every
keyframe, and every scan after it, is refined against the keyframes around it in time placed by
the optimised poses (`final_refinement`): the front end matched a scan against the keyframes
before it, as they were placed then, while the final map also holds the later ones.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from slam.closures2d import Closure, nearest_candidate, search_radius_m, select_consistent, verify
from slam.pose2d import between, compose, to_matrix3, transform_points
from slam.scan_matcher2d import correlative_match
from slam.scan_refine2d import refine_pose
from slam.slam2d_config import Slam2dConfig
from slam.submap2d import Submap, build_submap, refinement_points, voxel_subsample

PENDING_KEYFRAMES = 10          # a closure waits this many keyframes for a consistent partner
LOCAL_MARGIN_M = 1.0
SMALL_CORRECTION_BATCH = 20     # closures that move nothing are optimised in batches
FINAL_PRIOR_SIGMA = np.array([0.05, 0.05, 0.02])  # m, m, rad: the final refinement stays near the graph's pose


@dataclass
class Slam2dResult:
    """poses_xyt : (N, 3) laser pose of every scan (world = the first scan's odometry frame);
    keyframe_scans : (K,) scan index of each keyframe; keyframe_poses_xyt : (K, 3);
    odometry_xyt : (N, 3) the input odometry; closures : every verified candidate;
    warnings : lines for the user about the inputs."""

    poses_xyt: np.ndarray
    keyframe_scans: np.ndarray
    keyframe_poses_xyt: np.ndarray
    odometry_xyt: np.ndarray
    closures: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)


def scan_points(ranges_m: np.ndarray, angles_rad: np.ndarray, valid: np.ndarray, cfg: Slam2dConfig) -> np.ndarray:
    """(M, 2) sensor-frame endpoints of valid beams within max_range_m, one per voxel."""
    keep = valid & (ranges_m <= cfg.max_range_m)
    r, a = ranges_m[keep], angles_rad[keep]
    points = np.column_stack([r * np.cos(a), r * np.sin(a)])
    return voxel_subsample(points, cfg.scan_voxel_m) if len(points) else points


class Slam2d:
    """Incremental 2D SLAM; see the module docstring."""

    def __init__(self, config: Slam2dConfig | None = None):
        self.cfg = config or Slam2dConfig()
        self.kf_poses: list[np.ndarray] = []
        self.kf_points: list[np.ndarray] = []
        self.kf_scans: list[int] = []
        self.edges: list[tuple[int, int, np.ndarray, np.ndarray]] = []   # (i, j, T_i_j, information)
        self.closures: list[Closure] = []
        self.pending: list[Closure] = []
        self.scan_keyframe: list[int] = []
        self.scan_rel: list[np.ndarray] = []
        self.odometry: list[np.ndarray] = []
        self.scan_points: list[np.ndarray] = []   # every scan's, for the final refinement
        self.pose = None
        self.last_odom = None
        self.submap: Submap | None = None
        self.since_closure_m = 0.0
        self.unoptimised_loops = 0
        self.stats = {"matched": 0, "lost": 0, "optimisations": 0, "match_cpu_s": 0.0, "submap_cpu_s": 0.0,
                      "closure_cpu_s": 0.0, "optimise_cpu_s": 0.0, "refine_cpu_s": 0.0}

    # -- per scan ---------------------------------------------------------------------------
    def add_scan(self, points_xy: np.ndarray, odom_xyt: np.ndarray) -> None:
        """One scan: points (M, 2) in the laser frame, odometry laser pose (3,) at its stamp."""
        odom_xyt = np.asarray(odom_xyt, np.float64)
        self.odometry.append(odom_xyt)
        self.scan_points.append(points_xy if self.cfg.final_refinement else points_xy[:0])
        if self.pose is None:
            self.pose, self.last_odom = odom_xyt.copy(), odom_xyt
            self._add_keyframe(points_xy, None, len(self.odometry) - 1)
            self._record_scan(self.pose)
            return
        # 1. Predict.
        u = between(self.last_odom, odom_xyt)
        guess = compose(self.pose, u)
        # 2. Barely moved: the odometry carries it.
        if np.hypot(u[0], u[1]) < self.cfg.min_motion_m and abs(u[2]) < self.cfg.min_motion_rad:
            self._record_scan(guess)
            return
        # 3. Match.
        pose, information = self._match(points_xy, guess, u)
        self.pose, self.last_odom = pose, odom_xyt
        self._record_scan(pose)
        # 4. Keyframe.
        step = between(self.kf_poses[-1], pose)
        if np.hypot(step[0], step[1]) >= self.cfg.keyframe_m or abs(step[2]) >= self.cfg.keyframe_rad:
            self.since_closure_m += float(np.hypot(step[0], step[1]))
            self._add_keyframe(points_xy, information, len(self.odometry) - 1)
            self.scan_keyframe[-1], self.scan_rel[-1] = len(self.kf_poses) - 1, np.zeros(3)  # it is the keyframe
            # 5. Loop closure.
            if self.cfg.loop_closure and (len(self.kf_poses) - 1) % self.cfg.loop_every == 0:
                self._close_loops()

    def _record_scan(self, pose_xyt: np.ndarray) -> None:
        self.scan_keyframe.append(len(self.kf_poses) - 1)
        self.scan_rel.append(between(self.kf_poses[-1], pose_xyt))

    def _match(self, points_xy: np.ndarray, guess: np.ndarray, u: np.ndarray):
        cfg = self.cfg
        t0 = time.process_time()
        if self.submap is None or len(points_xy) < 10:
            self.stats["lost"] += 1
            return guess, None
        cand, score = correlative_match(self.submap.field, points_xy, guess, cfg.local_window_m, cfg.local_window_rad,
                                        cfg.angle_step_rad, cfg.min_local_score)
        if score < 0:
            self.stats["lost"] += 1
            return guess, None
        d = float(np.hypot(u[0], u[1]))
        sigma_xy = cfg.odometry_sigma_m + cfg.odometry_sigma_per_m * d
        sigma_t = cfg.odometry_sigma_rad + cfg.odometry_sigma_per_rad * abs(u[2])
        fit = refine_pose(self.submap.points, points_xy, cand, guess, np.array([sigma_xy, sigma_xy, sigma_t]),
                          max_distance_m=cfg.match_pair_m)
        self.stats["matched"] += 1
        self.stats["match_cpu_s"] += time.process_time() - t0
        return fit.pose_xyt, fit.information

    # -- keyframes and submaps --------------------------------------------------------------
    def _edge_information(self, H_scan) -> np.ndarray:
        cfg = self.cfg
        cov = np.diag([cfg.edge_sigma_m ** 2, cfg.edge_sigma_m ** 2, cfg.edge_sigma_rad ** 2])
        if H_scan is None:
            return np.linalg.inv(cov * 25.0)  # unmatched: odometry-grade
        try:
            cov = cov + np.linalg.inv(H_scan)
        except np.linalg.LinAlgError:
            cov = cov * 25.0
        return np.linalg.inv(cov)

    def _add_keyframe(self, points_xy: np.ndarray, H_scan, scan_index: int) -> None:
        if self.kf_poses:
            k = len(self.kf_poses)
            self.edges.append((k - 1, k, between(self.kf_poses[-1], self.pose), self._edge_information(H_scan)))
        self.kf_poses.append(self.pose.copy())
        self.kf_points.append(points_xy)
        self.kf_scans.append(scan_index)
        self._rebuild_local_submap()

    def _rebuild_local_submap(self) -> None:
        cfg = self.cfg
        t0 = time.process_time()
        n = len(self.kf_poses)
        keyframes = np.arange(max(0, n - cfg.submap_keyframes), n)
        self.submap = build_submap(self.kf_points, np.asarray(self.kf_poses), keyframes, cfg.resolution_m,
                                   cfg.field_sigma_m, LOCAL_MARGIN_M, cfg.field_levels, cfg.scan_voxel_m,
                                   cfg.confirm_radius_m, cfg.confirm_baseline_m)
        self.stats["submap_cpu_s"] += time.process_time() - t0

    # -- loop closure -----------------------------------------------------------------------
    def _close_loops(self) -> None:
        cfg = self.cfg
        t0 = time.process_time()
        new = len(self.kf_poses) - 1
        self.pending = [c for c in self.pending if self._keep_pending(c, new)]
        poses = np.asarray(self.kf_poses)
        radius = search_radius_m(cfg, self.since_closure_m)
        old = nearest_candidate(poses, new, radius, cfg.loop_min_gap)
        if old < 0:
            self.stats["closure_cpu_s"] += time.process_time() - t0
            return
        lo, hi = max(0, old - cfg.loop_submap_half), min(new - cfg.loop_min_gap, old + cfg.loop_submap_half + 1)
        # All the old points: the closure's inlier share counts the query's points against them
        # (with only the confirmed ones Intel kept 482 of 589 closures).
        submap = build_submap(self.kf_points, poses, np.arange(lo, hi), cfg.resolution_m, cfg.field_sigma_m,
                              LOCAL_MARGIN_M, cfg.field_levels, cfg.scan_voxel_m)
        query = np.vstack([transform_points(between(poses[new], poses[m]), self.kf_points[m])
                           for m in range(max(0, new - 2), new + 1)])  # the last three keyframes
        if submap is None or len(query) < 10:
            self.stats["closure_cpu_s"] += time.process_time() - t0
            return
        closure = verify(submap, query, poses, old, new, radius, cfg)
        self.closures.append(closure)
        if closure.status == "rejected":
            self.stats["closure_cpu_s"] += time.process_time() - t0
            return
        accept = select_consistent(self.pending, closure, poses[new], cfg)
        if not accept:
            self.pending.append(closure)
            self.stats["closure_cpu_s"] += time.process_time() - t0
            return
        small = len(accept) == 1 and accept[0] is closure and not self.pending and \
            np.hypot(*closure.correction_xyt[:2]) < 0.5 * cfg.consistency_m
        for c in accept:
            c.status = "accepted"
            self.edges.append((c.old, c.new, c.measured_xyt, c.information))
        for c in self.pending:
            if c not in accept:  # their corrections refer to the estimate about to change
                c.status, c.reason = "rejected", "no consistent partner"
        self.pending = []
        self.since_closure_m = 0.0
        self.unoptimised_loops += len(accept)
        self.stats["closure_cpu_s"] += time.process_time() - t0
        if not small or self.unoptimised_loops >= SMALL_CORRECTION_BATCH:
            self._optimise()

    def _keep_pending(self, closure: Closure, new: int) -> bool:
        if new - closure.new <= PENDING_KEYFRAMES:
            return True
        closure.status, closure.reason = "rejected", "no consistent partner"
        return False

    def _graph(self):
        from datasets.g2o import PoseGraph

        n = len(self.kf_poses)
        edges = np.array([(i, j) for i, j, _, _ in self.edges], np.int64).reshape(-1, 2)
        measurements = to_matrix3(np.array([m for _, _, m, _ in self.edges]).reshape(-1, 3))
        information = np.array([info for _, _, _, info in self.edges]).reshape(-1, 3, 3)
        return PoseGraph("G2O_2D", np.arange(n), to_matrix3(np.asarray(self.kf_poses)), edges, measurements,
                         information, vertices_from_file=False)

    def _optimise(self, max_iterations: int = 20) -> None:
        from slam.pose2d import from_matrix
        from slam.posegraph import refine_poses

        t0 = time.process_time()
        graph = self._graph()
        robust = "none" if self.cfg.robust_loops == "none" else self.cfg.robust_loops
        poses, _ = refine_poses(graph, graph.poses, robust, self.cfg.robust_kernel_width, max_iterations)
        new = from_matrix(poses)
        # The current pose keeps its place relative to the last keyframe.
        self.pose = compose(new[-1], between(self.kf_poses[-1], self.pose))
        self.kf_poses = [p for p in new]
        self.unoptimised_loops = 0
        self.stats["optimisations"] += 1
        self.stats["optimise_cpu_s"] += time.process_time() - t0
        self._rebuild_local_submap()

    # -- the end ------------------------------------------------------------------------------
    def finish(self) -> Slam2dResult:
        for c in self.pending:
            c.status, c.reason = "rejected", "no consistent partner"
        self.pending = []
        if any(i + 1 != j for i, j, _, _ in self.edges):
            self._optimise(max_iterations=100)
        kf = np.asarray(self.kf_poses)
        if self.cfg.final_refinement:
            kf, poses = self._refine_on_final_map(kf)
        else:
            poses = compose(kf[np.asarray(self.scan_keyframe)], np.asarray(self.scan_rel))
        accepted = sum(c.status == "accepted" for c in self.closures)
        summary = {"scans": len(poses), "keyframes": len(kf), "loop_closures_accepted": accepted,
                   "loop_closures_rejected": len(self.closures) - accepted, **self.stats}
        return Slam2dResult(poses, np.asarray(self.kf_scans), kf, np.asarray(self.odometry), list(self.closures),
                            summary)

    def _refine_on_final_map(self, kf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, 3) keyframe and (N, 3) scan poses, each refined against the keyframes within
        `final_window_keyframes` of its keyframe, before and after it, at the optimised poses `kf`."""
        cfg = self.cfg
        t0 = time.process_time()
        n, window = len(kf), cfg.final_window_keyframes
        confirm = (cfg.scan_voxel_m, cfg.confirm_radius_m, cfg.confirm_baseline_m)  # as the local submaps

        def around(k: int, own: bool) -> list[int]:
            return [m for m in range(max(0, k - window), min(n, k + window + 1)) if own or m != k]

        # 1. Each keyframe against its neighbours, itself left out (its own points would hold it).
        refined = np.array([self._refined(refinement_points(self.kf_points, kf, around(k, False), *confirm),
                                           self.kf_points[k], kf[k]) for k in range(n)]).reshape(-1, 3)
        refined[:1] = kf[:1]   # the first keyframe fixes the map's frame (the odometry's)
        # 2. Each scan that is no keyframe against its keyframe's neighbourhood, that keyframe included.
        scan_kf = np.asarray(self.scan_keyframe)
        poses = compose(refined[scan_kf], np.asarray(self.scan_rel))
        bounds = np.searchsorted(scan_kf, np.arange(n + 1))   # a keyframe's scans follow it
        for k in range(n):  # one map per keyframe, shared by its scans
            members = [s for s in range(bounds[k], bounds[k + 1]) if s != self.kf_scans[k]]
            if not members:
                continue
            submap = refinement_points(self.kf_points, refined, around(k, True), *confirm)
            for s in members:
                poses[s] = self._refined(submap, self.scan_points[s], poses[s])
        self.stats["refine_cpu_s"] += time.process_time() - t0
        return refined, poses

    def _refined(self, submap, points_xy: np.ndarray, pose_xyt: np.ndarray) -> np.ndarray:
        """The pose of scan points (M, 2) refined on `submap` from `pose_xyt` (3,), which it keeps
        when the submap is empty or pairs too few of the points."""
        if submap is None or len(points_xy) < 10:
            return pose_xyt
        fit = refine_pose(submap, points_xy, pose_xyt, pose_xyt, FINAL_PRIOR_SIGMA, max_distance_m=self.cfg.match_pair_m)
        return fit.pose_xyt if fit.inlier_share >= self.cfg.min_local_score else pose_xyt
