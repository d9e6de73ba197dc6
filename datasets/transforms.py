"""Rigid transforms as 4x4 matrices. Quaternions are always named by order: `xyzw` here."""

from __future__ import annotations

import math

import numpy as np

from datasets.errors import ConfigError


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(3, 3) rotation and (3,) translation -> (4, 4) transform."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of one (4, 4) or a stack (..., 4, 4) of rigid transforms."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def exp_so3(rotvec: np.ndarray) -> np.ndarray:
    """(3,) or (M, 3) rotation vectors -> (3, 3) or (M, 3, 3) matrices (Rodrigues; series near zero).
    Much cheaper than a Rotation object for the small batches of an ICP or deskewing step."""
    v = np.asarray(rotvec, dtype=np.float64)
    single = v.ndim == 1
    v = v.reshape(-1, 3)
    theta = np.linalg.norm(v, axis=1)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6, np.sin(theta) / safe)
    b = np.where(small, 0.5 - theta**2 / 24, (1.0 - np.cos(theta)) / safe**2)
    K = np.zeros((len(v), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    R = np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)
    return R[0] if single else R


def rotation_angle_rad(R: np.ndarray) -> float:
    """The angle (rad) of the rotation (3, 3), from its trace."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def nearest_rigid(T: np.ndarray) -> np.ndarray:
    """(4, 4) -> the nearest rigid transform (rotation by SVD, last row exact): round-off removed
    (KISS-ICP's Sophus refuses rotations off by round-off)."""
    out = np.array(T, dtype=np.float64)
    U, _, Vt = np.linalg.svd(out[:3, :3])
    if np.linalg.det(U @ Vt) < 0:
        U[:, -1] *= -1
    out[:3, :3] = U @ Vt
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def _unit_quat_matrix_entries(x, y, z, w) -> tuple:
    """The 9 entries (row-major) of the rotation of the unit quaternion (x, y, z, w): floats, or arrays."""
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return (x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw),
            2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw),
            2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2)


def _zero_norm() -> ValueError:
    return ValueError("Found zero norm quaternions in `quat`.")


def from_xyz_quat_xyzw(xyz, quat_xyzw) -> np.ndarray:
    """Translation (3,) and quaternion (qx, qy, qz, qw) -> (4, 4); stacks (N, 3), (N, 4) -> (N, 4, 4).

    The quaternion is normalised and turned into a matrix with the arithmetic of scipy's
    Rotation.from_quat(q).as_matrix(), bit for bit (the estimator amplifies 1e-16 differences),
    without its per-call overhead (80 us a pose: a bag's wheel odometry decodes one per message)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    quat = np.asarray(quat_xyzw, dtype=np.float64)
    if quat.shape[-1:] != (4,):
        raise ValueError(f"Expected `quat` to have shape (..., 4), got {quat.shape}.")
    if quat.ndim == 1 and xyz.shape == (3,):  # one pose: Python floats, the same IEEE double arithmetic
        x, y, z, w = quat.tolist()
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if not norm > 0:  # zero or not a number, as scipy refuses them
            raise _zero_norm()
        r = _unit_quat_matrix_entries(x / norm, y / norm, z / norm, w / norm)
        t = xyz.tolist()
        return np.array([[r[0], r[1], r[2], t[0]], [r[3], r[4], r[5], t[1]], [r[6], r[7], r[8], t[2]],
                         [0.0, 0.0, 0.0, 1.0]])
    x, y, z, w = np.moveaxis(quat, -1, 0)
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.all(norm > 0):
        raise _zero_norm()
    with np.errstate(invalid="ignore"):  # an infinite component gives NaNs, as scipy's, without a warning
        entries = _unit_quat_matrix_entries(x / norm, y / norm, z / norm, w / norm)
    T = np.zeros(xyz.shape[:-1] + (4, 4))
    T[..., :3, :3] = np.stack(entries, axis=-1).reshape(quat.shape[:-1] + (3, 3))
    T[..., :3, 3] = xyz
    T[..., 3, 3] = 1.0
    return T


def to_xyz_quat_xyzw(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(…, 4, 4) -> translation (…, 3) and quaternion (…, 4) in (qx, qy, qz, qw) order, qw >= 0."""
    quat = quat_xyzw_of(T[..., :3, :3])
    quat = np.where(quat[..., 3:4] < 0, -quat, quat)
    return T[..., :3, 3].copy(), quat


def quat_xyzw_of(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (…, 3, 3) -> unit quaternions (…, 4) in (qx, qy, qz, qw) order: scipy's
    Rotation.from_matrix(R).as_quat() to the bit, in numpy. Without scipy's import (a third of a
    second, most of a short command's start), where the matrices are clearly rotations; scipy's own
    (which projects the others onto SO(3) first, or rejects them) elsewhere."""
    R = np.asarray(R, dtype=np.float64)
    few = _few_quats(R)
    if few is not None:
        return few
    if not _clearly_rotations(R):
        from scipy.spatial.transform import Rotation

        return Rotation.from_matrix(R).as_quat()
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    # Markley's branches: the first maximum of (m00, m11, m22, trace) picks one, as scipy's argmax does
    choice = np.argmax(np.stack([m00, m11, m22, trace], axis=-1), axis=-1)[..., None]
    branches = [np.stack(q, axis=-1) for q in (
        (1.0 - trace + 2.0 * m00, m10 + m01, m20 + m02, m21 - m12),
        (m10 + m01, 1.0 - trace + 2.0 * m11, m21 + m12, m02 - m20),
        (m20 + m02, m21 + m12, 1.0 - trace + 2.0 * m22, m10 - m01),
        (m21 - m12, m02 - m20, m10 - m01, 1.0 + trace))]
    q = np.select([choice == i for i in range(4)], branches)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return q / np.sqrt(x * x + y * y + z * z + w * w)[..., None]


def rotvec_of(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (…, 3, 3) -> rotation vectors (…, 3) (rad): scipy's
    Rotation.from_matrix(R).as_rotvec() to the bit (its series below 1e-3 rad), as quat_xyzw_of."""
    R = np.asarray(R, dtype=np.float64)
    few = _few_quats(R)
    if few is not None:   # a few matrices: plain floats all the way
        return np.array([_rotvec_of_quat(*q) for q in few.reshape(-1, 4).tolist()]).reshape(R.shape[:-2] + (3,))
    q = quat_xyzw_of(R)
    q = np.where(q[..., 3:4] < 0, -q, q)
    x, y, z, w = np.moveaxis(q, -1, 0)
    angle = 2.0 * np.arctan2(np.sqrt(x * x + y * y + z * z), w)
    a2 = angle * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(angle <= 1e-3, 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0, angle / np.sin(angle / 2.0))
    return scale[..., None] * q[..., :3]


def radians_check(yaw: float, what: str) -> str | None:
    """Why a yaw is not radians, or None: beyond a full turn it was most likely written in degrees."""
    if abs(yaw) <= 2 * math.pi + 1e-9:
        return None
    return f"{what} {yaw:g} is beyond a full turn (2 pi): yaws are radians ({yaw:g} deg is {math.radians(yaw):.4f})"


def rotvec_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vectors (…, 3) (rad) -> matrices (…, 3, 3): scipy's Rotation.from_rotvec(v).as_matrix()
    to the bit (its series below 1e-3 rad, the quaternion used as it comes), on plain floats for up to
    _FEW vectors; scipy's own for more or for non-finite ones."""
    v = np.asarray(rotvec, dtype=np.float64)
    if v.size > 3 * _FEW or v.shape[-1:] != (3,) or not np.isfinite(v).all():
        from scipy.spatial.transform import Rotation

        return Rotation.from_rotvec(v).as_matrix()
    entries = []
    for x, y, z in v.reshape(-1, 3).tolist():
        angle = math.sqrt(x * x + y * y + z * z)
        if angle <= 1e-3:
            a2 = angle * angle
            scale = 0.5 - a2 / 48 + a2 * a2 / 3840
        else:
            scale = math.sin(angle / 2) / angle
        entries.append(_unit_quat_matrix_entries(scale * x, scale * y, scale * z, math.cos(angle / 2)))
    return np.array(entries).reshape(v.shape[:-1] + (3, 3))


# Up to this many matrices the conversions run on plain floats, the same arithmetic: numpy's ~20 calls
# on tiny arrays cost ~0.25 ms whatever the count, plain floats ~4 us a matrix (the odometry converts
# 1-3 a scan, its deskew one per IMU interval of the sweep, ~20 at 200 Hz).
_FEW = 48


def _few_quats(R: np.ndarray) -> np.ndarray | None:
    """quat_xyzw_of on plain floats for at most _FEW matrices (…, 3, 3); None for more, or where one
    is not clearly a rotation."""
    if R.size > 9 * _FEW or R.shape[-2:] != (3, 3):
        return None
    quats = []
    for m in R.reshape(-1, 9).tolist():
        q = _quat_of_rotation(*m)
        if q is None:
            return None
        quats.append(q)
    return np.array(quats).reshape(R.shape[:-2] + (4,))


_DIAGONAL_TOLERANCE = 0.5e-12 + 0.5e-5


def _quat_of_rotation(m00, m01, m02, m10, m11, m12, m20, m21, m22) -> tuple | None:
    """One matrix's quaternion (qx, qy, qz, qw) as quat_xyzw_of computes it, or None where the matrix
    is not clearly a rotation (_clearly_rotations' bounds)."""
    # R R^T: the three diagonal and three off-diagonal entries, written out (a loop over the rows cost
    # as much as the rest of the conversion)
    diagonal = (m00 * m00 + m01 * m01 + m02 * m02, m10 * m10 + m11 * m11 + m12 * m12, m20 * m20 + m21 * m21 + m22 * m22)
    off = (m00 * m10 + m01 * m11 + m02 * m12, m00 * m20 + m01 * m21 + m02 * m22, m10 * m20 + m11 * m21 + m12 * m22)
    if not (abs(diagonal[0] - 1) <= _DIAGONAL_TOLERANCE and abs(diagonal[1] - 1) <= _DIAGONAL_TOLERANCE
            and abs(diagonal[2] - 1) <= _DIAGONAL_TOLERANCE and abs(off[0]) <= 0.5e-12 and abs(off[1]) <= 0.5e-12
            and abs(off[2]) <= 0.5e-12):
        return None
    if not m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20) + m02 * (m10 * m21 - m11 * m20) > 0.5:
        return None
    trace = m00 + m11 + m22
    if m00 >= m11 and m00 >= m22 and m00 >= trace:  # the first maximum, as argmax picks it
        q = (1.0 - trace + 2.0 * m00, m10 + m01, m20 + m02, m21 - m12)
    elif m11 >= m22 and m11 >= trace:
        q = (m10 + m01, 1.0 - trace + 2.0 * m11, m21 + m12, m02 - m20)
    elif m22 >= trace:
        q = (m20 + m02, m21 + m12, 1.0 - trace + 2.0 * m22, m10 - m01)
    else:
        q = (m21 - m12, m02 - m20, m10 - m01, 1.0 + trace)
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm


def _rotvec_of_quat(x, y, z, w) -> tuple:
    """rotvec_of's arithmetic for one quaternion, on plain floats (w made >= 0 first, as there)."""
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    angle = 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), w)
    a2 = angle * angle
    scale = 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0 if angle <= 1e-3 else angle / math.sin(angle / 2.0)
    return scale * x, scale * y, scale * z


def _clearly_rotations(R: np.ndarray) -> bool:
    """Whether every matrix (…, 3, 3) has a positive determinant and R R^T within half of scipy's
    tolerance of the identity (atol 1e-12, rtol 1e-5): far from its bounds, round-off cannot change
    what its own check finds, so the matrices are used as they are."""
    eye = np.eye(3)
    with np.errstate(invalid="ignore", over="ignore"):
        off = np.abs(R @ np.swapaxes(R, -1, -2) - eye)
        return bool(np.all(off <= 0.5e-12 + 0.5e-5 * eye) and np.all(np.linalg.det(R) > 0.5))


def from_xyz_rpy(x=0.0, y=0.0, z=0.0, roll=0.0, pitch=0.0, yaw=0.0) -> np.ndarray:
    """Translation in metres and roll/pitch/yaw in radians (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    return make_T(R, [x, y, z])


def se2(x: float, y: float, yaw: float) -> np.ndarray:
    """Planar pose as a (4, 4) transform."""
    return from_xyz_rpy(x, y, 0.0, 0.0, 0.0, yaw)


def yaw_of(T: np.ndarray) -> np.ndarray:
    """Heading (rad) of one or a stack of transforms."""
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


def parse_pose(text: str, what: str = "pose") -> np.ndarray:
    """Parse 'x,y,z,qx,qy,qz,qw' (the command-line form of an extrinsic) into (4, 4)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 7:
        raise ConfigError(f"{what} must be 'x,y,z,qx,qy,qz,qw', got '{text}'")
    quat = np.asarray(values[3:])
    norm = np.linalg.norm(quat)
    if not np.isfinite(norm) or abs(norm - 1.0) > 1e-3:
        raise ConfigError(f"{what}: quaternion (qx,qy,qz,qw) must have unit norm, got {norm:.6f}")
    return from_xyz_quat_xyzw(values[:3], quat / norm)
