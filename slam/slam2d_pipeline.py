"""2D SLAM over a list of laser scans with odometry (or without: a constant-velocity guess), and its results files.

`run_slam2d` feeds `Slam2d` scan by scan; `write_slam2d_outputs` writes `loop_closures.csv`
(every verified candidate, accepted or rejected, with its figures) and `trajectory.png` (the
SLAM trajectory over the odometry, accepted closures green, rejected red).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

from datasets.atomic_write import written_atomically
from datasets.pictures import write_image
from datasets.records import LaserScan2D
from slam.pose2d import between, compose, from_matrix
from slam.slam2d import Slam2d, Slam2dResult, scan_points
from slam.slam2d_config import Slam2dConfig

LEGEND_PX = 80


def run_slam2d(scans: list[LaserScan2D], T_odom_laser: np.ndarray | None, config: Slam2dConfig | None = None,
               progress: Callable[[float, float], None] | None = None) -> Slam2dResult:
    """SLAM over `scans` (N) with the odometry's laser poses T_odom_laser (N, 4, 4) at their stamps;
    None: no odometry, every scan is matched from a constant-velocity guess (`ConstantVelocity`)."""
    cfg = config or Slam2dConfig()
    refuse_fields_beyond_memory(cfg)
    warnings, origin = [], None
    if T_odom_laser is not None and len(scans) > 1 and _never_moves(T_odom_laser):
        # A frozen odometry would pin every scan to one pose (no scan counts as moved): match them all
        warnings.append(f"the odometry never moves over the {len(scans)} scans (every pose at x {T_odom_laser[0, 0, 3]:.3f}"
                        f" y {T_odom_laser[0, 1, 3]:.3f} m): every scan matched from a constant-velocity guess, "
                        "as without odometry")
        origin, T_odom_laser = from_matrix(T_odom_laser[:1])[0], None
    if T_odom_laser is None:  # nothing else says the laser moved: every scan must be matched
        cfg = replace(cfg, min_motion_m=0.0, min_motion_rad=0.0)
    slam = Slam2d(cfg)
    odom = from_matrix(T_odom_laser) if T_odom_laser is not None else ConstantVelocity(slam, scans)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for k, scan in enumerate(scans):  # the scans arrive one by one, as on a robot
        slam.add_scan(scan_points(scan.ranges_m, scan.angles_rad, scan.valid_mask(), cfg), odom[k])
        if progress is not None and k % 100 == 0:
            progress(k, len(scans))
    result = slam.finish()
    result.warnings.extend(warnings)
    if origin is not None:  # the poses stay in the odometry's frame, from its one pose
        result = replace(result, poses_xyt=compose(origin, result.poses_xyt),
                         keyframe_poses_xyt=compose(origin, result.keyframe_poses_xyt),
                         odometry_xyt=compose(origin, result.odometry_xyt))
    result.summary["slam_cpu_s"] = time.process_time() - cpu0
    result.summary["slam_wall_s"] = time.perf_counter() - wall0
    if len(scans) > 1:
        result.summary["log_duration_s"] = (scans[-1].stamp_ns - scans[0].stamp_ns) * 1e-9
    return result


def refuse_fields_beyond_memory(cfg: Slam2dConfig) -> None:
    """A `resolution_m` too fine for this machine's memory fails before the first scan is matched,
    not with the run killed: the likelihood field of the square one scan may reach (max_range_m about
    the laser, the submap margin beyond) must fit, the local submap's field held while the next one
    is built (its levels in float32 and, measured, 17 more bytes a cell for the distance transform)."""
    from datasets.errors import ConfigError
    from datasets.memory import available_bytes, finest_fitting_m
    from slam.slam2d import LOCAL_MARGIN_M

    side_m = 2 * (cfg.max_range_m + LOCAL_MARGIN_M)
    cells = math.ceil(side_m / cfg.resolution_m) + 1
    cell_bytes = 2 * 4 * cfg.field_levels + 17
    need, available = cells**2 * cell_bytes, available_bytes()
    if need <= available:
        return
    finest = finest_fitting_m(side_m, cell_bytes, available)
    raise ConfigError(
        f"slam2d.resolution_m {cfg.resolution_m:g} makes the {side_m:g} x {side_m:g} m one scan may reach (max_range_m "
        f"{cfg.max_range_m:g} about the laser, {LOCAL_MARGIN_M:g} m margin) {cells} x {cells} cells, {need / 1e9:.1f} GB "
        f"for the scan matcher's likelihood fields ({cell_bytes} bytes a cell: one held, one built); "
        f"{available / 1e9:.1f} GB of memory is available: use {finest:.2g} m or coarser, or a "
        f"shorter slam2d.max_range_m")


def _never_moves(T_odom_laser: np.ndarray, tol_m: float = 1e-3, tol_rad: float = 1e-3) -> bool:
    """Whether every pose of (N, 4, 4) lies within tol_m and tol_rad of the first."""
    xyt = from_matrix(T_odom_laser)
    step = between(xyt[0], xyt)
    return bool((np.hypot(step[:, 0], step[:, 1]) <= tol_m).all() and (np.abs(step[:, 2]) <= tol_rad).all())


class ConstantVelocity:
    """The odometry of a laser without wheels: the last matched motion, scaled to the next scan's
    interval, as laser_scan_matcher and Hector SLAM predict. `[k]` is asked once per scan, in order."""

    def __init__(self, slam: Slam2d, scans: list[LaserScan2D]):
        self._slam, self._stamps_ns = slam, np.array([s.stamp_ns for s in scans], np.int64)
        self._before: np.ndarray | None = None  # the matched pose of scan k - 2 when scan k is asked
        self._odom = np.zeros(3)

    def __getitem__(self, k: int) -> np.ndarray:
        pose = self._slam.pose  # scan k - 1's
        if pose is not None and self._before is not None:
            t = self._stamps_ns
            ratio = (t[k] - t[k - 1]) / max(t[k - 1] - t[k - 2], 1)
            self._odom = compose(self._odom, between(self._before, pose) * min(max(ratio, 0.0), 3.0))  # a dropped scan: up to 3 intervals
        if pose is not None:
            self._before = pose.copy()
        return self._odom.copy()


def write_slam2d_outputs(out: Path, result: Slam2dResult) -> None:
    """loop_closures.csv and trajectory.png into `out`."""
    out = Path(out)
    rows = ["old_keyframe,new_keyframe,old_scan,new_scan,status,reason,score,inlier_share,rms_m,dx_m,dy_m,dtheta_rad"]
    for c in result.closures:
        rows.append(f"{c.old},{c.new},{result.keyframe_scans[c.old]},{result.keyframe_scans[c.new]},{c.status},"
                    f"{c.reason},{c.score:.4f},{c.inlier_share:.4f},{c.rms_m:.4f},"
                    f"{c.measured_xyt[0]:.4f},{c.measured_xyt[1]:.4f},{c.measured_xyt[2]:.5f}")
    with written_atomically(out / "loop_closures.csv") as tmp:  # whole or not at all; a full disk names the file
        tmp.write_text("\n".join(rows) + "\n")
    draw_closures(out / "trajectory.png", result)


def draw_closures(path: Path, result: Slam2dResult, max_side_px: int = 1000) -> None:
    import cv2

    kf = result.keyframe_poses_xyt[:, :2]
    xy = [result.poses_xyt[:, :2], result.odometry_xyt[:, :2]]
    lo = np.min([a.min(axis=0) for a in xy], axis=0) - 1.0
    hi = np.max([a.max(axis=0) for a in xy], axis=0) + 1.0
    scale = (max_side_px - 40) / max(hi - lo)
    w, h = (np.ceil((hi - lo) * scale) + 40).astype(int)
    h += LEGEND_PX  # the legend's band above the drawing
    canvas = np.full((h, w, 3), 255, np.uint8)

    def px(p):
        return np.column_stack([20 + (p[:, 0] - lo[0]) * scale, LEGEND_PX + 20 + (hi[1] - p[:, 1]) * scale]).round().astype(np.int32)

    cv2.polylines(canvas, [px(xy[1]).reshape(-1, 1, 2)], False, (180, 180, 180), 1, cv2.LINE_AA)
    for c in result.closures:  # one segment per closure
        colour = {"accepted": (0, 160, 0), "rejected": (0, 0, 220)}.get(c.status, (0, 160, 220))
        a, b = px(kf[[c.old, c.new]])
        cv2.line(canvas, tuple(int(v) for v in a), tuple(int(v) for v in b), colour, 1, cv2.LINE_AA)
    cv2.polylines(canvas, [px(xy[0]).reshape(-1, 1, 2)], False, (200, 80, 0), 2, cv2.LINE_AA)
    for i, (label, colour) in enumerate([("SLAM", (200, 80, 0)), ("odometry", (150, 150, 150)),
                                         ("closure accepted", (0, 160, 0)), ("closure rejected", (0, 0, 220))]):
        cv2.putText(canvas, label, (10, 20 + 18 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    write_image(path, canvas)
