"""The LiDAR-only odometry's sweep poses turned back into the sensor's poses at the sweep ends.

The odometry deskews sweep k (from the previous pose's stamp to its own) by interpolating its
pose linearly in time from the previous pose: first to its constant-velocity guess, then, after
registering, once more to the registered pose (slam/lidar_step.py; `lidar_only_odometry` deskews
every sweep again). A registration of a linearly deskewed sweep fixes the mean of that
interpolation over the sweep to the sweep's true mean pose m_k, so, per deskew, the pose found is
x = x_hyp / 2 + m_k - x_{k-1} / 2 (x_hyp the pose the deskew assumed). From the guess
2 x_{k-1} - x_{k-2} and two deskews:

    x_k = 3/2 m_k - x_{k-1} / 4 - x_{k-2} / 4.

Exact for a steady turn, the poses trail every change of the turn rate (spin starts on the
calibration drive: 6-8 mrad for 0.3 s, where the rate changes carry the time offset). The sweep
means m_k are read back from the poses, and the sweep-end pose of a motion that is quadratic over
three sweeps is x_k = m_{k+1} / 3 + 5 m_k / 6 - m_{k-1} / 6: five poses, weights END_WEIGHTS, in
the tangent space at pose k.

Rotations only: a sweep determines its rotation all round, its translation along an orchard row
only by the trunks, so the premise holds for the rotations; the positions turned back as well made
the planar rows' calibration worse (175 s, IMU turned 90 deg / upside down: rotation error 0.499 /
0.456 deg from the odometry's poses, 0.508 / 0.450 with the rotations turned back, 0.562 / 0.477
with the positions too). The positions stay the odometry's.
"""

from __future__ import annotations

import numpy as np

from calibration.streams import PoseStream, log_so3
from datasets.transforms import exp_so3

# x_{k+j} for j = +1 .. -3: 1/3 m_{k+1} + 5/6 m_k - 1/6 m_{k-1}, m_j = 2/3 x_j + 1/6 x_{j-1} + 1/6 x_{j-2}
END_WEIGHTS = {1: 2 / 9, 0: 11 / 18, -1: 1 / 12, -2: 1 / 9, -3: -1 / 36}
STEADY_RATE = 1.5  # sweep intervals within this factor of the median: the odometry's regular step


def deskews_twice(odometry_config) -> bool:
    """Whether the odometry runs the scheme above: LiDAR only (constant-velocity guess) and every
    sweep deskewed again with its registered motion."""
    return (not odometry_config.use_imu and not odometry_config.use_wheel_odometry
            and odometry_config.scan.redeskew_m == 0.0)


def sweep_end_poses(poses: PoseStream) -> PoseStream:
    """The poses (K,) with their rotations at the sweep ends, from the odometry's; poses whose five
    neighbours do not lie at the regular sweep interval (the first ones, dropped sweeps, the last)
    stay as they are. Positions are kept."""
    t, R = poses.t_s, poses.R_world_sensor
    lo, hi = -min(END_WEIGHTS), max(END_WEIGHTS)
    if len(t) < lo + hi + 1:
        return poses
    step = np.diff(t)
    regular = np.abs(step / np.median(step) - 1.0) < STEADY_RATE - 1.0   # (K-1,) interval k-1 -> k
    k = np.arange(lo, len(t) - hi)
    window = np.all([regular[k + j - 1] for j in range(-lo + 1, hi + 1)], axis=0)
    k = k[window]
    phi = np.zeros((len(k), 3))
    for j, w in END_WEIGHTS.items():
        if j:
            phi += w * log_so3(np.swapaxes(R[k], 1, 2) @ R[k + j])
    R_end = R.copy()
    R_end[k] = R[k] @ exp_so3(phi)
    return PoseStream(t, R_end, poses.p_world_sensor, poses.frame)
