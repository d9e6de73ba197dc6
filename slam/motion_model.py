"""Nav2's odometry motion model (differential and omni), sampled for all particles at once.

The odometry step from `odom_prev` to `odom_now` is decomposed as in Probabilistic Robotics
(rotate, translate, rotate for a differential drive; translate, strafe, rotate for an omni base),
each part perturbed with a standard deviation that grows with the motion (alpha1..alpha5).
"""

from __future__ import annotations

import numpy as np


def wrap_angle(a_rad: np.ndarray) -> np.ndarray:
    """Angles folded into [-pi, pi)."""
    return (np.asarray(a_rad) + np.pi) % (2.0 * np.pi) - np.pi


def compose(pose: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """(..., 3) pose (+) (..., 3) delta, both x, y, yaw."""
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    return np.stack([pose[..., 0] + c * delta[..., 0] - s * delta[..., 1],
                     pose[..., 1] + s * delta[..., 0] + c * delta[..., 1],
                     wrap_angle(pose[..., 2] + delta[..., 2])], axis=-1)


def relative(pose_a: np.ndarray, pose_b: np.ndarray) -> np.ndarray:
    """(3,) pose of b in the frame of a: a^-1 (+) b."""
    d = np.asarray(pose_b, float)[:2] - np.asarray(pose_a, float)[:2]
    c, s = np.cos(pose_a[2]), np.sin(pose_a[2])
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], wrap_angle(pose_b[2] - pose_a[2])])


def inverse(pose: np.ndarray) -> np.ndarray:
    """(3,) the inverse transform of a pose."""
    return relative(pose, np.zeros(3))


def _small_rotation(a_rad: np.ndarray) -> np.ndarray:
    # Driving backwards is a rotation of pi, not a large turn: noise on the nearer of 0 and pi.
    return np.minimum(np.abs(wrap_angle(a_rad)), np.abs(wrap_angle(a_rad - np.pi)))


def sample_motion(particles: np.ndarray, odom_prev: np.ndarray, odom_now: np.ndarray,
                  alphas: tuple[float, float, float, float, float], model: str,
                  rng: np.random.Generator) -> np.ndarray:
    """Particles (M, 3) moved by the odometry step odom_prev -> odom_now (each (3,), odom frame)."""
    a1, a2, a3, a4, a5 = alphas
    m = particles.shape[0]
    dx, dy = odom_now[0] - odom_prev[0], odom_now[1] - odom_prev[1]
    trans = float(np.hypot(dx, dy))
    theta = particles[:, 2]
    if model == "omni":
        rot = float(wrap_angle(odom_now[2] - odom_prev[2]))
        trans_hat = trans + rng.standard_normal(m) * np.sqrt(a3 * trans**2 + a1 * rot**2)
        rot_hat = rot + rng.standard_normal(m) * np.sqrt(a4 * rot**2 + a2 * trans**2)
        strafe_hat = rng.standard_normal(m) * np.sqrt(a1 * rot**2 + a5 * trans**2)
        bearing = wrap_angle(np.arctan2(dy, dx) - odom_prev[2]) + theta
        cb, sb = np.cos(bearing), np.sin(bearing)
        out = np.empty_like(particles)
        out[:, 0] = particles[:, 0] + trans_hat * cb + strafe_hat * sb
        out[:, 1] = particles[:, 1] + trans_hat * sb - strafe_hat * cb
        out[:, 2] = wrap_angle(theta + rot_hat)
        return out
    # Differential: a turn in place has no heading of travel (Nav2: below 1 cm).
    rot1 = 0.0 if trans < 0.01 else float(wrap_angle(np.arctan2(dy, dx) - odom_prev[2]))
    rot2 = float(wrap_angle(odom_now[2] - odom_prev[2] - rot1))
    r1n, r2n = _small_rotation(rot1), _small_rotation(rot2)
    rot1_hat = rot1 - rng.standard_normal(m) * np.sqrt(a1 * r1n**2 + a2 * trans**2)
    trans_hat = trans - rng.standard_normal(m) * np.sqrt(a3 * trans**2 + a4 * r1n**2 + a4 * r2n**2)
    rot2_hat = rot2 - rng.standard_normal(m) * np.sqrt(a1 * r2n**2 + a2 * trans**2)
    heading = theta + rot1_hat
    out = np.empty_like(particles)
    out[:, 0] = particles[:, 0] + trans_hat * np.cos(heading)
    out[:, 1] = particles[:, 1] + trans_hat * np.sin(heading)
    out[:, 2] = wrap_angle(heading + rot2_hat)
    return out
