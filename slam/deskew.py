"""Motion compensation: every point moved into the body frame at the scan's state time."""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial.transform import Rotation

from datasets.transforms import exp_so3, invert

BUCKETS = 1024  # poses evaluated across the sweep (0.1 ms apart at 10 Hz); each point takes its bucket's pose


def interpolate_poses(knots_s: np.ndarray, poses: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """Poses (K, 4, 4) at ascending knot times (K,) -> (M, 4, 4) at `times_s` (clamped to the knots)."""
    if len(knots_s) == 1:
        return np.repeat(poses, len(times_s), axis=0)
    t = np.clip(times_s, knots_s[0], knots_s[-1])
    out = np.tile(np.eye(4), (len(t), 1, 1))
    if len(t) == 0:
        return out
    # Slerp: R_j Exp(f log(R_j^T R_j+1)) on each knot interval, one Rodrigues formula for all times.
    # Only the intervals from the first to the last one used: a sweep's few of a whole trajectory's.
    R = poses[:, :3, :3]
    j = np.clip(np.searchsorted(knots_s, t, side="right") - 1, 0, len(knots_s) - 2)
    first, last = int(j.min()), int(j.max())
    steps = Rotation.from_matrix(np.einsum("kji,kjl->kil", R[first:last + 1], R[first + 1:last + 2])).as_rotvec()
    f = (t - knots_s[j]) / np.maximum(knots_s[j + 1] - knots_s[j], 1e-15)
    out[:, :3, :3] = R[j] @ exp_so3(steps[j - first] * f[:, None])
    span = slice(first, last + 2)   # every time lies within these knots: np.interp's same numbers
    for axis in range(3):
        out[:, axis, 3] = np.interp(t, knots_s[span], poses[span, axis, 3])
    return out


def poses_at_ns(stamps_ns: np.ndarray, poses: np.ndarray, times_ns: np.ndarray) -> np.ndarray:
    """`interpolate_poses` on nanosecond stamps (K,) -> poses (M, 4, 4) at `times_ns` (M,), seconds
    counted from the first stamp so that epoch-sized stamps keep their precision."""
    stamps_ns, times_ns = np.asarray(stamps_ns, np.int64), np.asarray(times_ns, np.int64)
    origin = int(stamps_ns[0])
    if len(stamps_ns) > 2 and len(times_ns):
        # Only the knots around the times, one spare either side (the same clamping and the same
        # intervals): converting a long trajectory's every stamp would cost more than the rest.
        a = max(int(np.searchsorted(stamps_ns, times_ns.min(), side="right")) - 2, 0)
        b = min(int(np.searchsorted(stamps_ns, times_ns.max(), side="right")) + 2, len(stamps_ns))
        stamps_ns, poses = stamps_ns[a:b], poses[a:b]
    return interpolate_poses((stamps_ns - origin) * 1e-9, poses, (times_ns - origin) * 1e-9)


def deskew(points: np.ndarray, stamps_ns: np.ndarray, knots_ns: np.ndarray, T_world_body_knots: np.ndarray,
           T_world_body_ref: np.ndarray, T_body_sensor: np.ndarray) -> np.ndarray:
    """points : (N, 3) sensor frame, each at its stamp (N,) ns -> (N, 3) in the body frame at the reference pose.

    knots_ns (K,) with T_world_body_knots (K, 4, 4): the predicted motion across the sweep (IMU or
    constant velocity). Points outside the knots take the nearest knot's pose.
    """
    origin = int(knots_ns[0])
    knots_s = (knots_ns - origin) * 1e-9
    times_s = (stamps_ns - origin) * 1e-9
    lo, hi = float(times_s.min()), float(times_s.max())
    T_ref_world = invert(T_world_body_ref)
    if hi - lo < 1e-6:
        T = T_ref_world @ interpolate_poses(knots_s, T_world_body_knots, np.array([lo]))[0] @ T_body_sensor
        return points @ T[:3, :3].T + T[:3, 3]
    bucket_s = np.linspace(lo, hi, BUCKETS)
    T = T_ref_world @ interpolate_poses(knots_s, T_world_body_knots, bucket_s) @ T_body_sensor
    idx = np.rint((times_s - lo) / (hi - lo) * (BUCKETS - 1)).astype(np.int64)
    return transform_each(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(T), idx)


@njit(cache=True, nogil=True)
def transform_each(points, T, which):
    """points (N, 3), T (K, 4, 4), which (N,) -> (N, 3): point n moved by T[which[n]]. One compiled
    pass instead of gathering a matrix per point."""
    out = np.empty_like(points)
    for n in range(points.shape[0]):
        k = which[n]
        x, y, z = points[n, 0], points[n, 1], points[n, 2]
        for i in range(3):
            out[n, i] = T[k, i, 0] * x + T[k, i, 1] * y + T[k, i, 2] * z + T[k, i, 3]
    return out


def load_kernels() -> None:
    """Load (or compile) the deskewing's kernel once per process, on a few points: on first use it
    costs tens of milliseconds of loading from numba's cache, which would fall on one scan."""
    global _kernels_loaded
    if _kernels_loaded:
        return
    knots = np.array([0, 100_000_000], np.int64)
    poses = np.tile(np.eye(4), (2, 1, 1))
    poses[1, 0, 3] = 0.1
    deskew(np.ones((3, 3)), np.array([0, 40_000_000, 100_000_000], np.int64), knots, poses, poses[-1], np.eye(4))
    _kernels_loaded = True


_kernels_loaded = False
