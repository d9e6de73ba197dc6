"""A heading drift laid over an odometry trajectory, as an uncompensated gyro bias would give.

The LiDAR-inertial odometry barely drifts on the simulated orchards (centimetres over minutes),
so the loop-closure back end is exercised on its trajectory with a known yaw-rate error added:
each step's motion is turned by `yaw_rate_radps` times the step's duration, in the body frame.
"""

from __future__ import annotations

import numpy as np

from datasets.records import Trajectory
from datasets.transforms import invert


def with_heading_drift(trajectory: Trajectory, yaw_rate_radps: float) -> Trajectory:
    """`trajectory` (T_odom_base) re-composed from its steps, each turned by the drift's yaw."""
    poses = trajectory.poses
    steps = np.einsum("nab,nbc->nac", invert(poses[:-1]), poses[1:])
    yaw = np.diff(trajectory.stamps_ns) * 1e-9 * yaw_rate_radps
    c, s = np.cos(yaw), np.sin(yaw)
    turn = np.tile(np.eye(4), (len(yaw), 1, 1))
    turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1] = c, -s, s, c
    out = np.empty_like(poses)
    out[0] = poses[0]
    for k, step in enumerate(np.einsum("nab,nbc->nac", turn, steps)):  # a chain: one product per pose
        out[k + 1] = out[k] @ step
    return Trajectory(trajectory.stamps_ns, out, trajectory.frame, trajectory.body)
