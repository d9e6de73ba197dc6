"""The base's tilt (roll and pitch) over a recording, to level each sweep before it is sliced.

A planar map holds the trees' trunks where they stand, upright. A sweep taken on a slope, sliced
in base_link, leans with the robot: a LiDAR 0.8 m up on a 4 % slope stands 3-6 cm off the base's
vertical and every band point moves with it, so the filter's pose is off by as much (simulated
orchard rows, 0.8 m mast, slope and hill: 0.058 m RMSE tilted, 0.018 m levelled by the true tilt).

Two sources: the attitude of LiDAR-inertial odometry (its odom frame is levelled on gravity), or
an IMU: the specific force in base_link, less the acceleration of the base the odometry drove
(forward, centripetal, and at the IMU's lever arm), averaged over a short window, points up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datasets.messages import STANDARD_GRAVITY_MPS2
from datasets.transforms import yaw_of
from slam.errors import SlamError

GRID_S = 0.02     # the tilt's time step
DIFF_S = 0.05     # half the span of the odometry's central differences


def level_rotation(up_base: np.ndarray) -> np.ndarray:
    """(K, 3, 3) R_level_base = Ry(pitch) Rx(roll): turns base_link so that `up_base` (K, 3),
    the vertical seen in base_link, becomes +z, keeping the heading."""
    u = up_base / np.linalg.norm(up_base, axis=1, keepdims=True)
    pitch = np.arcsin(np.clip(-u[:, 0], -1.0, 1.0))
    roll = np.arctan2(u[:, 1], u[:, 2])
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    zero, one = np.zeros_like(cp), np.ones_like(cp)
    Ry = np.stack([np.stack([cp, zero, sp], -1), np.stack([zero, one, zero], -1),
                   np.stack([-sp, zero, cp], -1)], 1)
    Rx = np.stack([np.stack([one, zero, zero], -1), np.stack([zero, cr, -sr], -1),
                   np.stack([zero, sr, cr], -1)], 1)
    return Ry @ Rx


@dataclass(frozen=True)
class TiltTrack:
    """The vertical in base_link, `up_base` (K, 3) unit vectors at `stamps_ns` (K,); `source`
    says where it came from."""

    stamps_ns: np.ndarray
    up_base: np.ndarray
    source: str

    def __post_init__(self):
        object.__setattr__(self, "_rotations", level_rotation(self.up_base))

    def rotation_at(self, stamp_ns: int) -> np.ndarray:
        """(3, 3) R_level_base at the nearest of the track's stamps to `stamp_ns` (GRID_S apart
        from the IMU; the tilt hardly changes in 10 ms)."""
        j = int(np.searchsorted(self.stamps_ns, stamp_ns))
        if j == len(self.stamps_ns) or (j > 0 and stamp_ns - self.stamps_ns[j - 1] < self.stamps_ns[j] - stamp_ns):
            j -= 1
        return self._rotations[j]

    def tilt_deg(self) -> np.ndarray:
        """(K,) the angle between base_link's z and the vertical."""
        return np.degrees(np.arccos(np.clip(self.up_base[:, 2], -1.0, 1.0)))


def tilt_from_attitude(stamps_ns: np.ndarray, R_odom_base: np.ndarray, source: str) -> TiltTrack:
    """The vertical of poses (K, 3, 3) in a frame whose z is up (LiDAR-inertial odometry's odom)."""
    return TiltTrack(np.asarray(stamps_ns, np.int64), np.asarray(R_odom_base)[:, 2, :].copy(), source)


def _box_mean(t_s: np.ndarray, values: np.ndarray, centres_s: np.ndarray, half_s: float) -> np.ndarray:
    """(K, 3) the mean of `values` (N, 3) at times t_s (N,) within half_s of each centre (K,)."""
    csum = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    lo = np.searchsorted(t_s, centres_s - half_s, side="left")
    hi = np.searchsorted(t_s, centres_s + half_s, side="right")
    n = np.maximum(hi - lo, 1)[:, None]
    return (csum[hi] - csum[lo]) / n


def _base_motion(odometry, t_ns: np.ndarray, r_imu: np.ndarray) -> np.ndarray:
    """(K, 3) the acceleration of the point `r_imu` (3,) of the base in base_link at stamps t_ns
    (K,), from the planar odometry: dv/dt + w x v of the base, and the turn's centripetal and
    tangential parts at the lever arm. Zero where the odometry does not cover +-DIFF_S."""
    d_ns = int(DIFF_S * 1e9)
    out = np.zeros((len(t_ns), 3))
    ok = odometry.covers(t_ns - d_ns) & odometry.covers(t_ns + d_ns)
    if ok.sum() < 3:
        return out
    t = t_ns[ok]
    before, after = odometry.poses_at(t - d_ns), odometry.poses_at(t + d_ns)
    yaw_b, yaw_a = yaw_of(before), yaw_of(after)
    dyaw = np.angle(np.exp(1j * (yaw_a - yaw_b)))
    mid_yaw = yaw_b + 0.5 * dyaw
    step = after[:, :2, 3] - before[:, :2, 3]
    c, s = np.cos(mid_yaw), np.sin(mid_yaw)
    v = np.stack([c * step[:, 0] + s * step[:, 1], -s * step[:, 0] + c * step[:, 1]], 1) / (2.0 * DIFF_S)
    w = dyaw / (2.0 * DIFF_S)
    ts = (t - t[0]) * 1e-9
    dv = np.stack([np.gradient(v[:, 0], ts), np.gradient(v[:, 1], ts)], 1)
    dw = np.gradient(w, ts)
    a = np.zeros((len(t), 3))
    a[:, 0] = dv[:, 0] - w * v[:, 1] - w * w * r_imu[0] - dw * r_imu[1]
    a[:, 1] = dv[:, 1] + w * v[:, 0] - w * w * r_imu[1] + dw * r_imu[0]
    out[ok] = a
    return out


def tilt_from_imu(stamps_ns: np.ndarray, accel_imu: np.ndarray, T_base_imu: np.ndarray, odometry,
                  window_s: float, source: str) -> TiltTrack:
    """The vertical in base_link every GRID_S from IMU samples: stamps (N,), specific force
    (N, 3) in the IMU frame (m/s^2 or g: the scale is taken from the median magnitude), the IMU's
    mount (4, 4), and the odometry (an OdometryHistory) for the base's own acceleration."""
    t_ns = np.asarray(stamps_ns, np.int64)
    order = np.argsort(t_ns, kind="stable")
    t_ns = t_ns[order]
    force = np.asarray(accel_imu, np.float64)[order] @ np.asarray(T_base_imu)[:3, :3].T
    finite = np.isfinite(force).all(axis=1)
    t_ns, force = t_ns[finite], force[finite]
    if len(t_ns) < 2:
        raise SlamError(f"{source}: fewer than two IMU samples to level the sweeps with")
    force *= STANDARD_GRAVITY_MPS2 / float(np.median(np.linalg.norm(force, axis=1)))
    grid_ns = np.arange(t_ns[0], t_ns[-1] + 1, int(GRID_S * 1e9), dtype=np.int64)
    t_s, grid_s = (t_ns - t_ns[0]) * 1e-9, (grid_ns - t_ns[0]) * 1e-9
    mean_force = _box_mean(t_s, force, grid_s, 0.5 * window_s)
    motion = _base_motion(odometry, grid_ns, np.asarray(T_base_imu)[:3, 3])
    mean_motion = _box_mean(grid_s, motion, grid_s, 0.5 * window_s)
    up = mean_force - mean_motion
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    return TiltTrack(grid_ns, up, source)


def checked_tilt(track: TiltTrack, max_tilt_deg: float) -> TiltTrack:
    """The track, refused when the median tilt exceeds max_tilt_deg: an IMU whose mount is wrong
    (or whose gravity is on another axis) would tip every sweep over."""
    median_deg = float(np.median(track.tilt_deg()))
    if median_deg > max_tilt_deg:
        raise SlamError(f"{track.source}: gravity lies {median_deg:.1f} deg from base_link's z (median over the "
                        f"recording; more than level_max_tilt_deg {max_tilt_deg:g}): is the IMU's mount "
                        "(/tf_static, --T-base-imu) right? Set level_sweeps: false to slice the sweeps untilted")
    return track
