"""Motion compensation: every point of a sweep moved with the pose at its own stamp, into the body
frame at the scan's state time (the odometry: `deskew`, over knots across the sweep) or into a
trajectory's frame (the map's grid pass: `deskew_along`). Both take the pose of the nearest of a few
bucket times across the sweep, interpolated by `interpolate_poses`."""

from __future__ import annotations

import functools

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from datasets.transforms import invert, rotvec_of

BUCKETS = 1024  # the odometry's poses across the sweep (0.1 ms apart at 10 Hz); each point takes its bucket's pose


def interpolate_poses(knots_s: np.ndarray, poses: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """Poses (K, 4, 4) at ascending knot times (K,) -> (M, 4, 4) at `times_s` (clamped to the knots)."""
    if len(knots_s) == 1:
        return np.repeat(poses, len(times_s), axis=0)
    if len(times_s) == 0:
        return np.zeros((0, 4, 4))
    # Slerp: R_j Exp(f log(R_j^T R_j+1)) on each knot interval, translation as np.interp. The
    # per-time arithmetic in compiled passes (numpy's temporaries and batched 3 x 3 products over
    # 1024 bucket times cost more than the deskewing); the log of the few intervals used (scipy's
    # formula, datasets.transforms.rotvec_of) and numpy's sin and cos stay, the products round as
    # numpy's do (`_matmul`).
    knots_s = np.ascontiguousarray(knots_s, dtype=np.float64)
    poses = np.ascontiguousarray(poses, dtype=np.float64)
    out, j, f, first, last = _intervals(knots_s, poses, np.ascontiguousarray(times_s, dtype=np.float64))
    R = poses[:, :3, :3]
    relative = np.einsum("kji,kjl->kil", R[first:last + 1], R[first + 1:last + 2])
    steps = rotvec_of(relative)
    v, theta = _fractions(steps, j - first, f)
    _rotations(out, poses, j, v, theta, np.sin(theta), np.cos(theta), _numpy_fuses())
    return out


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (llvm.fma)."""
    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return types.float64(types.float64, types.float64, types.float64), codegen


@njit(cache=True, inline="always")
def _matmul(A, B, out, n, fused):
    """out = A @ B over the leading n x n blocks, each entry summed in order from zero as numpy's
    BLAS sums it (`_numpy_fuses`): the poses stay those of the numpy formula, and the estimator
    amplifies 1e-16 differences."""
    for r in range(n):
        for c in range(n):
            s = 0.0
            for i in range(n):
                s = _fma(A[r, i], B[i, c], s) if fused else s + A[r, i] * B[i, c]
            out[r, c] = s


@functools.cache
def _numpy_fuses() -> bool:
    """Whether numpy's small matrix products round as fused multiply-adds (OpenBLAS's kernels on a
    CPU with FMA) rather than a product and a sum per term, found on random 4 x 4 products."""
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(64, 4, 4)), rng.normal(size=(4, 4))
    return np.array_equal(A @ B, _products(np.eye(4), A, B, False, True))


@njit(cache=True, nogil=True)
def _fractions(steps, interval, f):
    """The rotation vectors f * steps[interval] (M, 3) and their angles (M,)."""
    n = len(f)
    v, theta = np.empty((n, 3)), np.empty(n)
    for k in range(n):
        for a in range(3):
            v[k, a] = steps[interval[k], a] * f[k]
        theta[k] = np.sqrt(v[k, 0] * v[k, 0] + v[k, 1] * v[k, 1] + v[k, 2] * v[k, 2])
    return v, theta


@njit(cache=True, nogil=True)
def _rotations(out, poses, j, v, theta, sin, cos, fused):
    """out[k, :3, :3] = R_j[k] Exp(v[k]): Rodrigues' formula I + a K + b K^2 (series near zero),
    as datasets.transforms.exp_so3."""
    K, KK, E, RE = np.zeros((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for k in range(len(theta)):
        K[0, 1], K[0, 2], K[1, 2] = -v[k, 2], v[k, 1], -v[k, 0]
        K[1, 0], K[2, 0], K[2, 1] = v[k, 2], -v[k, 1], v[k, 0]
        _matmul(K, K, KK, 3, fused)
        if theta[k] < 1e-8:
            a, b = 1.0 - theta[k] * theta[k] / 6, 0.5 - theta[k] * theta[k] / 24
        else:
            a, b = sin[k] / theta[k], (1.0 - cos[k]) / (theta[k] * theta[k])
        for r in range(3):
            for c in range(3):
                E[r, c] = ((1.0 if r == c else 0.0) + a * K[r, c]) + b * KK[r, c]
        _matmul(poses[j[k]], E, RE, 3, fused)
        out[k, :3, :3] = RE


@njit(cache=True, nogil=True)
def _intervals(knots, poses, times):
    """Per time (clamped to the knots): the output with its translation (np.interp's arithmetic)
    and last row, its knot interval j and the fraction f into it, and the first and last j."""
    n, last = len(times), len(knots) - 1
    out = np.zeros((n, 4, 4))
    interval, f = np.empty(n, np.int64), np.empty(n)
    for k in range(n):
        t = min(max(times[k], knots[0]), knots[last])
        i = np.searchsorted(knots, t, side="right") - 1
        j = min(max(i, 0), last - 1)
        interval[k] = j
        f[k] = (t - knots[j]) / max(knots[j + 1] - knots[j], 1e-15)
        for a in range(3):
            if i == last or t == knots[j]:
                out[k, a, 3] = poses[i, a, 3]
            else:
                slope = (poses[j + 1, a, 3] - poses[j, a, 3]) / (knots[j + 1] - knots[j])
                out[k, a, 3] = slope * (t - knots[j]) + poses[j, a, 3]
        out[k, 3, 3] = 1.0
    return out, interval, f, interval.min(), interval.max()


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
           T_world_body_ref: np.ndarray, T_body_sensor: np.ndarray, buckets: int = BUCKETS) -> np.ndarray:
    """points : (N, 3) sensor frame, each at its stamp (N,) ns -> (N, 3) in the body frame at the reference pose.

    knots_ns (K,) with T_world_body_knots (K, 4, 4): the predicted motion across the sweep (IMU or
    constant velocity). Points outside the knots take the nearest knot's pose.
    """
    origin = int(knots_ns[0])
    knots_s = (knots_ns - origin) * 1e-9
    return _by_buckets(points, (stamps_ns - origin) * 1e-9, lambda t: interpolate_poses(knots_s, T_world_body_knots, t),
                       invert(T_world_body_ref), T_body_sensor, buckets)


def deskew_along(trajectory_stamps_ns: np.ndarray, trajectory_poses: np.ndarray, points: np.ndarray,
                 stamps_ns: np.ndarray, T_body_sensor: np.ndarray, buckets: int, at_ns: int):
    """points : (N, 3) sensor frame, each at its stamp (N,) ns -> (N, 3) in the frame of a trajectory
    of body poses (K,) ns, (K, 4, 4) taken at `buckets` times across the sweep, and the trajectory's
    pose (4, 4) at `at_ns` (the scan stamp). Interpolated by `poses_at_ns`, on whole nanoseconds."""
    held = {}

    def poses_at(bucket_ns):  # and the pose at `at_ns`: one interpolation (scipy's) instead of two
        T = poses_at_ns(trajectory_stamps_ns, trajectory_poses, np.append(bucket_ns.astype(np.int64), at_ns))
        held["at"] = T[-1]
        return T[:-1]

    points = _by_buckets(points, np.asarray(stamps_ns, np.int64), poses_at, None, T_body_sensor, buckets)
    return points, held["at"]


def _by_buckets(points, times, poses_at, T_left, T_right, buckets) -> np.ndarray:
    """points (N, 3) at `times` (N,), seconds or nanoseconds: each moved by T_left @ T(t) @ T_right,
    T(t) = poses_at(t) at the nearest of `buckets` times spread evenly from the first time to the last.
    T_left None: the identity."""
    lo, hi = times.min(), times.max()
    if hi - lo < 1e-6:
        T = _product(T_left, poses_at(np.array([lo]))[0], T_right)
        return points @ T[:3, :3].T + T[:3, 3]
    T = _product(T_left, poses_at(np.linspace(lo, hi, buckets)), T_right)
    idx = np.rint((times - lo) / (hi - lo) * (buckets - 1)).astype(np.int64)
    return transform_each(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(T), idx)


def _product(T_left, T, T_right):
    """(T_left @ T) @ T_right in this order (round-off), T_left None: the identity; T (4, 4) or (K, 4, 4)."""
    if T.ndim == 2:
        return (T if T_left is None else T_left @ T) @ T_right
    T_right = np.ascontiguousarray(T_right, dtype=np.float64)
    if T_left is None:
        return _products(np.eye(4), T, T_right, False, _numpy_fuses())
    return _products(np.ascontiguousarray(T_left, dtype=np.float64), T, T_right, True, _numpy_fuses())


@njit(cache=True, nogil=True)
def _products(T_left, T, T_right, left, fused):
    """(K, 4, 4): (T_left @ T[k]) @ T_right, or T[k] @ T_right without `left`, rounded as numpy's."""
    out = np.empty_like(T)
    LT = np.empty((4, 4))
    for k in range(len(T)):
        if left:
            _matmul(T_left, T[k], LT, 4, fused)
            _matmul(LT, T_right, out[k], 4, fused)
        else:
            _matmul(T[k], T_right, out[k], 4, fused)
    return out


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
