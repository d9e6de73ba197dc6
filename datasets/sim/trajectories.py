"""Driving the plant: a pure-pursuit path follower with stops, in-place spins, waits, the
controller-callback loop, and the lift of the driven states into a continuous `Motion`.

A controller is any callable `controller(t_s, state: PlantState) -> (v_cmd, omega_cmd) | None`;
None means "done". The offline scenarios and the navigation closed loop use the same loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from datasets.sim.motion import Motion
from datasets.sim.paths import Path, speed_profile
from datasets.sim.robot import PlantState, SkidSteerPlant, terrain_attitude

Controller = Callable[[float, PlantState], Optional[tuple[float, float]]]
MIN_SPEED_MPS = 0.06
ARRIVED_M = 0.03


class PathFollower:
    """Pure pursuit along a `Path`, slowing by its speed profile, halting `stop_s` at its stops."""

    def __init__(self, path: Path, lookahead_m: float, stop_s: float, max_yaw_rate_radps: float,
                 accel_mps2: float = 0.8, decel_mps2: float = 0.8):
        self.path = path
        self.lookahead_m = lookahead_m
        self.stop_s = stop_s
        self.speed = speed_profile(path, max_yaw_rate_radps, accel_mps2, decel_mps2)
        self.s = path.s_m
        self.decel = decel_mps2
        self.index = 0
        self.halts = sorted(path.stops) + [len(path.xy) - 1]
        self.halted_since: float | None = None

    def __call__(self, t_s: float, state: PlantState):
        if not self.halts:
            return None
        xy = np.array([state.x_m, state.y_m])
        window = self.path.xy[self.index:self.index + 80]
        self.index += int(np.argmin(np.linalg.norm(window - xy, axis=1)))
        target = self.halts[0]
        remaining = self.s[target] - self.s[self.index]
        if remaining <= ARRIVED_M or (self.index >= target):
            # The stop's clock starts once the robot stands still.
            if self.halted_since is None and abs(state.v_mps) < 1e-3:
                self.halted_since = t_s
            if self.halted_since is None or t_s - self.halted_since < (self.stop_s if target != len(self.path.xy) - 1 else 0.0):
                return 0.0, 0.0
            self.halts.pop(0)
            self.halted_since = None
            self.index = min(target + 1, len(self.path.xy) - 1)
            return (0.0, 0.0) if self.halts else None
        ahead = self.index + int(np.searchsorted(self.s[self.index:target + 1], self.s[self.index] + self.lookahead_m))
        ahead = min(ahead, target)
        if ahead == target and remaining < self.lookahead_m:
            # Extend the last leg so the carrot stays ahead of the robot near a halt.
            direction = self.path.xy[target] - self.path.xy[max(target - 1, 0)]
            carrot = self.path.xy[target] + direction / max(np.linalg.norm(direction), 1e-9) * (self.lookahead_m - remaining)
        else:
            carrot = self.path.xy[ahead]
        dx, dy = carrot - xy
        c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
        forward, left = c * dx + s * dy, -s * dx + c * dy
        dist = max(math.hypot(forward, left), 1e-6)
        curvature = 2.0 * left / dist ** 2
        v = min(float(self.speed[self.index]), math.sqrt(2 * self.decel * max(remaining, 0.0)))
        v = max(v, MIN_SPEED_MPS)
        if forward < 0:  # facing away: turn towards the path first
            return 0.05, math.copysign(0.6, left)
        return v, v * curvature


class Spin:
    """Turn on the spot by `angle_rad` at `rate_radps`."""

    def __init__(self, angle_rad: float, rate_radps: float):
        self.angle_rad, self.rate = angle_rad, abs(rate_radps)
        self.start_yaw: float | None = None

    def __call__(self, t_s: float, state: PlantState):
        if self.start_yaw is None:
            self.start_yaw = state.yaw_rad
        left = self.angle_rad - (state.yaw_rad - self.start_yaw)
        if abs(left) < 0.02:
            return None if abs(state.omega_radps) < 0.02 else (0.0, 0.0)
        rate = min(self.rate, math.sqrt(2 * 1.5 * abs(left)))
        return 0.0, math.copysign(rate, left)


class Wait:
    def __init__(self, duration_s: float):
        self.duration_s = duration_s
        self.start: float | None = None

    def __call__(self, t_s: float, state: PlantState):
        if self.start is None:
            self.start = t_s
        return (0.0, 0.0) if t_s - self.start < self.duration_s else None


class Sequence:
    """Run controllers one after the other."""

    def __init__(self, steps: list[Controller]):
        self.steps = list(steps)

    def __call__(self, t_s: float, state: PlantState):
        while self.steps:
            command = self.steps[0](t_s, state)
            if command is not None:
                return command
            self.steps.pop(0)
        return None


@dataclass
class DriveLog:
    """The plant's states sampled at the record rate: all (N,) arrays."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    wheel_v_mps: np.ndarray
    wheel_omega_radps: np.ndarray
    commands: np.ndarray  # (N, 2) v, omega commanded


def drive(plant: SkidSteerPlant, controller: Controller, duration_s: float | None, control_rate_hz: float = 50.0,
          record_rate_hz: float = 100.0, settle_s: float = 1.0, max_duration_s: float = 3600.0) -> DriveLog:
    """Close the loop: call `controller` at `control_rate_hz`, step the plant, record its states.

    duration_s None: until the controller is done (plus `settle_s` standing still)."""
    substeps = max(1, int(round(record_rate_hz / control_rate_hz)))
    dt = 1.0 / (control_rate_hz * substeps)
    rows = [(plant.t_s, plant.x_m, plant.y_m, plant.yaw_rad, plant.wheel_v, plant.wheel_omega, 0.0, 0.0)]
    limit = duration_s if duration_s is not None else max_duration_s
    done_at = None
    k = 0
    while True:
        t = plant.t_s
        if t >= limit - 1e-9 or (done_at is not None and duration_s is None and t >= done_at + settle_s - 1e-9):
            break
        command = controller(t, plant.state) if done_at is None else None
        if command is None:
            done_at = t if done_at is None else done_at
            command = (0.0, 0.0)
        for _ in range(substeps):
            k += 1
            plant.step(command[0], command[1], dt)
            plant.t_s = k * dt + rows[0][0]  # no drift of the clock over long runs
            rows.append((plant.t_s, plant.x_m, plant.y_m, plant.yaw_rad, plant.wheel_v, plant.wheel_omega, *command))
    a = np.array(rows)
    return DriveLog(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6:8])


def motion_from_log(log: DriveLog, plant: SkidSteerPlant) -> Motion:
    """Lift the planar states onto the terrain and interpolate them in continuous time."""
    z, roll, pitch = terrain_attitude(plant.ground, plant.robot, log.x_m, log.y_m, log.yaw_rad)
    xyz = np.column_stack([log.x_m, log.y_m, z])
    ypr = np.column_stack([np.unwrap(log.yaw_rad), pitch, roll])
    return Motion(log.t_s, xyz, ypr)
