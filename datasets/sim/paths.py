"""Reference paths the robot drives: polylines (N, 2) with a speed limit (N,) per point.

Lawnmower coverage of the alleys between rows with semicircular headland turns, a waypoint tour
with stops, and a lemniscate (figure-eight) for calibration excitation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datasets.sim.config import TrajectoryConfig

STEP_M = 0.05
LATERAL_ACCEL_MPS2 = 0.6
HEADLAND_REACH_M = 3.0  # how far past the row ends the straight passes go before turning


@dataclass
class Path:
    """xy (N, 2) metres, speed_mps (N,) limit, stops: indices where the robot halts for stop_s."""

    xy: np.ndarray
    speed_mps: np.ndarray
    stops: list[int] = field(default_factory=list)

    @property
    def s_m(self) -> np.ndarray:
        """(N,) arc length from the first point."""
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1))])

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])


def _segment(a, b) -> np.ndarray:
    n = max(2, int(np.ceil(np.linalg.norm(np.subtract(b, a)) / STEP_M)) + 1)
    return np.linspace(a, b, n)


def _arc(centre, radius_m: float, start_rad: float, sweep_rad: float) -> np.ndarray:
    n = max(2, int(np.ceil(abs(sweep_rad) * radius_m / STEP_M)) + 1)
    a = start_rad + np.linspace(0, sweep_rad, n)
    return np.column_stack([centre[0] + radius_m * np.cos(a), centre[1] + radius_m * np.sin(a)])


def _join(pieces: list[tuple[np.ndarray, float]]) -> tuple[np.ndarray, np.ndarray]:
    xy, speed = [], []
    for i, (points, limit) in enumerate(pieces):
        points = points if i == 0 else points[1:]
        xy.append(points)
        speed.append(np.full(points.shape[0], limit))
    return np.vstack(xy), np.concatenate(speed)


def lawnmower(rows_y: np.ndarray, row_x_range, cfg: TrajectoryConfig, alleys: int | None = None) -> Path:
    """Drive every alley between adjacent rows, alternating direction, turning in the headland."""
    alley_y = (rows_y[:-1] + rows_y[1:]) / 2 if len(rows_y) > 1 else rows_y[:1] + 2.0
    alley_y = alley_y[:alleys] if alleys else alley_y
    x0, x1 = row_x_range[0] - HEADLAND_REACH_M, row_x_range[1] + HEADLAND_REACH_M
    pieces = []
    for i, y in enumerate(alley_y):
        a, b = ((x0, y), (x1, y)) if i % 2 == 0 else ((x1, y), (x0, y))
        pieces.append((_segment(a, b), cfg.cruise_speed_mps))
        if i + 1 < len(alley_y):
            radius = (alley_y[i + 1] - y) / 2
            centre = (b[0], y + radius)
            start, sweep = (-np.pi / 2, np.pi) if i % 2 == 0 else (-np.pi / 2, -np.pi)
            pieces.append((_arc(centre, radius, start, sweep), cfg.turn_speed_mps))
    xy, speed = _join(pieces)
    return Path(xy, speed)


def through_points(points_xy, cfg: TrajectoryConfig, stop_at_each: bool = True) -> Path:
    """Straight legs through `points_xy` (K, 2), halting at each point after the first."""
    points = np.asarray(points_xy, np.float64)
    pieces = [(_segment(a, b), cfg.cruise_speed_mps) for a, b in zip(points[:-1], points[1:])]
    xy, speed = _join(pieces)
    stops = []
    if stop_at_each:
        ends = np.cumsum([p.shape[0] - 1 for p, _ in pieces])
        stops = [int(e) for e in ends[:-1]]
    return Path(xy, speed, stops)


def with_stops_near(path: Path, points_xy) -> Path:
    """The same path, halting at the path points nearest to each of `points_xy` (K, 2), in path order."""
    stops = []
    start = 0
    for p in np.asarray(points_xy, np.float64):
        d = np.linalg.norm(path.xy[start:] - p, axis=1)
        idx = start + int(np.argmin(d))
        stops.append(idx)
        start = idx + 1
    return Path(path.xy, path.speed_mps, stops)


def lemniscate(centre_xy, half_width_m: float, loops: int, cfg: TrajectoryConfig) -> Path:
    """Figure-eights (lemniscate of Bernoulli) about `centre_xy`, `loops` times, starting at its centre."""
    n = int(np.ceil(6 * half_width_m / STEP_M))
    t = np.linspace(0, 2 * np.pi * loops, n * loops + 1) + np.pi / 2
    d = 1 + np.sin(t) ** 2
    xy = np.column_stack([half_width_m * np.cos(t) / d, half_width_m * np.sin(t) * np.cos(t) / d]) + centre_xy
    return Path(xy, np.full(xy.shape[0], cfg.cruise_speed_mps))


def speed_profile(path: Path, max_yaw_rate_radps: float, accel_mps2: float, decel_mps2: float) -> np.ndarray:
    """(N,) the fastest speed that respects the limits, curvature, and stopping at stops and the end."""
    xy = path.xy
    heading = np.unwrap(np.arctan2(*np.diff(xy, axis=0).T[::-1]))
    ds = np.maximum(np.linalg.norm(np.diff(xy, axis=0), axis=1), 1e-9)
    curvature = np.abs(np.concatenate([[0.0], np.diff(heading) / ds[1:], [0.0]]))
    # Smooth the curvature over about 0.5 m so that corners slow the robot before it reaches them.
    window = np.ones(11) / 11
    curvature = np.convolve(np.pad(curvature, 5, mode="edge"), window, mode="valid")
    v = np.minimum(path.speed_mps, np.sqrt(LATERAL_ACCEL_MPS2 / np.maximum(curvature, 1e-9)))
    v = np.minimum(v, 0.8 * max_yaw_rate_radps / np.maximum(curvature, 1e-9))
    v[list(path.stops) + [len(v) - 1]] = 0.0
    s = path.s_m
    # v_i^2 <= min_{j >= i} (v_j^2 + 2 a (s_j - s_i)): braking; and the mirror for accelerating.
    brake = np.minimum.accumulate((v ** 2 + 2 * decel_mps2 * s)[::-1])[::-1] - 2 * decel_mps2 * s
    v = np.sqrt(np.clip(np.minimum(v ** 2, brake), 0, None))
    return v
