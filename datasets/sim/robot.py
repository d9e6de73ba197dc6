"""Skid-steer plant: wheel-speed lag and acceleration limits, slip, the pose on the terrain.

Kinematics (the paper's): wheel speeds V_L = v - omega c / 2, V_R = v + omega c / 2. The wheels
reach their targets through a first-order lag bounded by the acceleration limits; the chassis
then moves slower than the wheels say (longitudinal slip), turns less (skid-steer turn slip)
and creeps sideways on cross slopes. Wheel odometry sees the wheels, not the chassis.
base_link is the footprint centre on the ground; z, roll and pitch follow the terrain under the
four footprint corners.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from datasets.sim.config import RobotConfig
from datasets.sim.kinematics import rotation_zyx
from datasets.sim.terrain import Ground


@dataclass(frozen=True)
class PlantState:
    """Planar state at time `t_s`: pose (x_m, y_m, yaw_rad) of the chassis, the wheels' body
    velocities (what odometry measures) and the chassis' true velocities."""

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    wheel_v_mps: float
    wheel_omega_radps: float
    v_mps: float
    omega_radps: float


def terrain_attitude(ground: Ground, robot: RobotConfig, x, y, yaw):
    """z (m), roll and pitch (rad) of base_link resting on the ground; inputs (N,) -> three (N,)."""
    x, y, yaw = (np.asarray(a, np.float64) for a in (x, y, yaw))
    half_l, half_w = robot.footprint_length_m / 2, robot.footprint_width_m / 2
    c, s = np.cos(yaw), np.sin(yaw)
    corners = {}
    for name, (fx, fy) in {"fl": (half_l, half_w), "fr": (half_l, -half_w), "rl": (-half_l, half_w), "rr": (-half_l, -half_w)}.items():
        corners[name] = ground.height(x + c * fx - s * fy, y + s * fx + c * fy)
    z = (corners["fl"] + corners["fr"] + corners["rl"] + corners["rr"]) / 4
    rise_forward = (corners["fl"] + corners["fr"] - corners["rl"] - corners["rr"]) / 2
    rise_left = (corners["fl"] + corners["rl"] - corners["fr"] - corners["rr"]) / 2
    pitch = -np.arctan2(rise_forward, robot.footprint_length_m)  # nose up is negative pitch (REP-103)
    roll = np.arctan2(rise_left * np.cos(pitch), robot.footprint_width_m)
    return z, roll, pitch


def pose_on_terrain(ground: Ground, robot: RobotConfig, x, y, yaw) -> np.ndarray:
    """(N,) planar poses -> (N, 4, 4) T_map_base on the ground (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    x, y, yaw = (np.atleast_1d(np.asarray(a, np.float64)) for a in (x, y, yaw))
    z, roll, pitch = terrain_attitude(ground, robot, x, y, yaw)
    T = np.zeros((x.size, 4, 4))
    T[:, :3, :3] = rotation_zyx(yaw, pitch, roll)
    T[:, :3, 3] = np.column_stack([x, y, z])
    T[:, 3, 3] = 1.0
    return T


class SkidSteerPlant:
    """The chassis, integrated at `robot.plant_rate_hz`. `step(v_cmd, omega_cmd, dt)` -> PlantState."""

    def __init__(self, robot: RobotConfig, ground: Ground, start_xy=(0.0, 0.0), start_yaw_rad: float = 0.0,
                 seed: int = 0, t0_s: float = 0.0):
        self.robot = robot
        self.ground = ground
        self._rng = np.random.default_rng([seed, 2])
        self.t_s = float(t0_s)
        self.x_m, self.y_m = float(start_xy[0]), float(start_xy[1])
        self.yaw_rad = float(start_yaw_rad)
        self.wheel_v = 0.0
        self.wheel_omega = 0.0
        self.v = 0.0
        self.omega = 0.0
        self._slip_noise = np.zeros(2)
        self._substep_s = 1.0 / robot.plant_rate_hz
        self._slope_at_s = -np.inf
        self._slope = 0.0

    @property
    def state(self) -> PlantState:
        return PlantState(self.t_s, self.x_m, self.y_m, self.yaw_rad, self.wheel_v, self.wheel_omega, self.v, self.omega)

    @property
    def pose(self) -> np.ndarray:
        """(4, 4) T_map_base on the terrain now."""
        return pose_on_terrain(self.ground, self.robot, self.x_m, self.y_m, self.yaw_rad)[0]

    def _cross_slope(self) -> float:
        """Ground rise per metre to the robot's left (drives the sideways creep), refreshed every 0.1 s
        (the slope changes over metres, the robot moves 8 cm in that time)."""
        if self.t_s - self._slope_at_s >= 0.1 - 1e-9:
            d = 0.3
            s, c = math.sin(self.yaw_rad), math.cos(self.yaw_rad)
            left, right = self.ground.height([self.x_m - d * s, self.x_m + d * s], [self.y_m + d * c, self.y_m - d * c])
            self._slope = float(left - right) / (2 * d)
            self._slope_at_s = self.t_s
        return self._slope

    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> PlantState:
        """Hold the command for `dt` seconds (integrated in substeps); returns the state after it."""
        r = self.robot
        # Scalar min/max: np.clip costs microseconds per call, and this runs at the control rate.
        v_cmd = min(max(float(v_cmd), -r.max_speed_mps), r.max_speed_mps)
        omega_cmd = min(max(float(omega_cmd), -r.max_yaw_rate_radps), r.max_yaw_rate_radps)
        # Slow slip variation: an Ornstein-Uhlenbeck step per call (time constant 2 s).
        decay = math.exp(-dt / 2.0)
        self._slip_noise = self._slip_noise * decay + r.slip_noise * math.sqrt(1 - decay ** 2) * self._rng.normal(size=2)
        long_slip = r.longitudinal_slip * (1 + self._slip_noise[0] / max(r.longitudinal_slip, 1e-9) * 0.5)
        turn_slip = min(max(r.turn_slip + self._slip_noise[1], 0.0), 0.9)
        creep_gain = float(r.lateral_slip_per_slope * self._cross_slope())
        n = max(1, int(round(dt / self._substep_s)))
        h = dt / n
        # The substeps on local Python floats (numpy scalars and attribute look-ups cost more than
        # the arithmetic); the same operations in the same order, so the same numbers.
        tau, accel, decel, yaw_accel = r.wheel_time_constant_s, r.max_accel_mps2, r.max_decel_mps2, r.max_yaw_accel_radps2
        keep_v, keep_omega = 1 - float(long_slip), 1 - float(turn_slip)
        wheel_v, wheel_omega, v, omega = self.wheel_v, self.wheel_omega, self.v, self.omega
        x, y, yaw = self.x_m, self.y_m, self.yaw_rad
        cos, sin = math.cos, math.sin
        for _ in range(n):
            dv = (v_cmd - wheel_v) / tau
            limit_v = accel if dv * wheel_v >= 0 else decel
            # min(max(dv, -limit), limit), as the builtins pick
            dv = -limit_v if -limit_v > dv else dv
            wheel_v += (limit_v if limit_v < dv else dv) * h
            dw = (omega_cmd - wheel_omega) / tau
            dw = -yaw_accel if -yaw_accel > dw else dw
            wheel_omega += (yaw_accel if yaw_accel < dw else dw) * h
            v = wheel_v * keep_v
            omega = wheel_omega * keep_omega
            lateral = -creep_gain * abs(v)  # downhill: the rise is to the left, creep to the right
            yaw_mid = yaw + 0.5 * omega * h
            c, s = cos(yaw_mid), sin(yaw_mid)
            x += (c * v - s * lateral) * h
            y += (s * v + c * lateral) * h
            yaw += omega * h
        self.wheel_v, self.wheel_omega, self.v, self.omega = wheel_v, wheel_omega, v, omega
        self.x_m, self.y_m, self.yaw_rad = x, y, yaw
        self.t_s += n * h
        return self.state
