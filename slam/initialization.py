"""The initial gravity direction and biases, from a static start or while already moving."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.config import ImuConfig


@dataclass(frozen=True)
class InitialState:
    """R_world_imu (3, 3) gravity-aligned with yaw 0; biases in the IMU frame."""

    R_world_imu: np.ndarray
    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray
    static: bool
    path: str  # "static" or "moving": which way gravity and velocity were found


def gravity_alignment(specific_force: np.ndarray) -> np.ndarray:
    """R_world_imu (3, 3) that turns the mean specific force (3,) onto world +z, with zero yaw."""
    f = specific_force / np.linalg.norm(specific_force)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(f, z)
    s, c = np.linalg.norm(axis), float(f @ z)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + s * K + (1 - c) * K @ K
    yaw = np.arctan2(R[1, 0], R[0, 0])
    cy, sy = np.cos(-yaw), np.sin(-yaw)
    return np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ R


def initialise(gyro: np.ndarray, accel: np.ndarray, config: ImuConfig,
               registered_speed_mps: float | None = None) -> InitialState:
    """gyro, accel : (N, 3) samples of the initial window.

    Static (gyro and specific force steady): gyro bias = mean rate, gravity = mean specific force,
    accelerometer bias = its excess over g along gravity. Moving: gravity from the mean specific
    force, biases zero under the usual bias priors; the velocity comes from the first
    registrations. The registered acceleration is not subtracted: from the positions of a 0.5 s
    window (6 scans) it is known to 0.33 m/s^2 per centimetre of registration jitter, more than a
    ground robot accelerates while it starts, so it would tilt gravity more than it corrects.
    A steady IMU alone cannot tell rest from constant velocity: `registered_speed_mps` (from the
    first scan registrations, when there are any) must also be below `static_speed_mps`.
    """
    mean_f = accel.mean(axis=0)
    static = bool(np.linalg.norm(gyro.std(axis=0)) < config.static_gyro_std_radps
                  and np.linalg.norm(accel.std(axis=0)) < config.static_accel_std_mps2
                  and (registered_speed_mps is None or registered_speed_mps < config.static_speed_mps))
    R = gravity_alignment(mean_f)
    if static:
        norm = np.linalg.norm(mean_f)
        return InitialState(R, gyro.mean(axis=0), (norm - config.gravity_mps2) * mean_f / norm, True, "static")
    return InitialState(R, np.zeros(3), np.zeros(3), False, "moving")
