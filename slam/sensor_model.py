"""Laser sensor models on an occupancy grid: Nav2's likelihood field (from a distance transform of
the map) and, as an option, its beam model (ranges ray-marched through the same distance transform).

Both score all particles x beams at once. A beam's likelihood is Nav2's mixture
`z_hit * N(d; 0, sigma_hit) + z_rand / range_max`; the scores combine beams either as Nav2 does,
`1 + sum(p^3)`, or as a tempered product `exp(beam_exponent * sum(log p))` (`laser_score`).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.ndimage import distance_transform_edt

from datasets.records import OccupancyGrid

OCCUPIED_MIN = 65   # map_server's occupied_thresh 0.65
FREE_MAX = 25       # and its free_thresh 0.25 (values 0..100)


def occupied_mask(grid: OccupancyGrid) -> np.ndarray:
    """(H, W) bool cells that count as obstacles."""
    return grid.data >= OCCUPIED_MIN


def free_mask(grid: OccupancyGrid) -> np.ndarray:
    """(H, W) bool cells known to be free."""
    return (grid.data >= 0) & (grid.data <= FREE_MAX)


# The kernels release the GIL: a live node's transport threads decode messages meanwhile.
@njit(cache=True, fastmath=True, nogil=True)
def _beam_sums(particles, ends_x, ends_y, log_p, p_cubed, cubes, inv_res, origin_x, origin_y, width, height):
    """Per particle: sum of log p and, when `cubes`, of p^3 over the end points (one pass over
    particles x beams; the look-ups dominate, so the second table is read only when asked for)."""
    m, n = particles.shape[0], ends_x.shape[0]
    sum_log, sum_cubes = np.empty(m), np.zeros(m)
    for i in range(m):
        c, s = np.cos(particles[i, 2]), np.sin(particles[i, 2])
        px = (particles[i, 0] - origin_x) * inv_res + 1.0
        py = (particles[i, 1] - origin_y) * inv_res + 1.0
        acc_log, acc_cubes = 0.0, 0.0
        for j in range(n):
            gx = min(max(px + c * ends_x[j] - s * ends_y[j], 0.0), width - 1.0)
            gy = min(max(py + s * ends_x[j] + c * ends_y[j], 0.0), height - 1.0)
            k = int(gy) * width + int(gx)
            acc_log += log_p[k]
            if cubes:
                acc_cubes += p_cubed[k]
        sum_log[i], sum_cubes[i] = acc_log, acc_cubes
    return sum_log, sum_cubes


@njit(cache=True, nogil=True)
def _within(ends, inv_res, px, py, c, s, dist, dist_m, width, height):
    """How many end points (N, 2), seen from the pose at grid coordinates (px, py) with heading
    cos c, sin s, fall on cells of `dist` (flat, padded) within dist_m: `cells`' arithmetic, and
    numpy's float32 comparison (dist_m comes as float32)."""
    count = 0
    for j in range(ends.shape[0]):
        ex, ey = ends[j, 0] * inv_res, ends[j, 1] * inv_res
        col = int(min(max(px + c * ex - s * ey, 0.0), width - 1.0))
        row = int(min(max(py + s * ex + c * ey, 0.0), height - 1.0))
        count += dist[row * width + col] <= dist_m
    return count


class LikelihoodField:
    """Per-cell beam likelihoods of a map, looked up at beam end points.

    The tables are padded by one cell on every side holding the value of "far from everything",
    so end points off the map clip onto the border instead of being tested.
    """

    def __init__(self, grid: OccupancyGrid, z_hit: float, z_rand: float, sigma_hit: float,
                 max_dist_m: float, range_max_m: float):
        occupied = occupied_mask(grid)
        if occupied.any():
            dist_m = distance_transform_edt(~occupied) * grid.resolution_m
        else:
            dist_m = np.full(grid.shape, np.inf)
        self.grid = grid
        self.dist_m = np.pad(np.minimum(dist_m, max_dist_m), 1, constant_values=max_dist_m).astype(np.float32)
        self.dist_flat_m = self.dist_m.ravel()
        self.sigma_hit = sigma_hit
        self.z_hit, self.z_rand = z_hit, z_rand
        self.set_range_max(range_max_m)

    def set_range_max(self, range_max_m: float) -> None:
        """Rebuild the tables for another maximum range (z_rand's density is 1 / range_max).
        float32 tables: half the memory and cache traffic of float64, ample precision."""
        self.range_max_m = range_max_m
        p = self.z_hit * np.exp(-self.dist_m**2 / (2.0 * self.sigma_hit**2)) + self.z_rand / range_max_m
        self.log_p_beam = np.log(np.maximum(p, 1e-300)).astype(np.float32).ravel()
        self.p_cubed = (p**3).astype(np.float32).ravel()

    def cells(self, particles: np.ndarray, endpoints_base: np.ndarray) -> np.ndarray:
        """(M, N) flat indices into the padded tables of the end points (N, 2), base frame, seen
        from each particle (M, 3)."""
        inv = 1.0 / self.grid.resolution_m
        h, w = self.dist_m.shape
        ex, ey = endpoints_base[:, 0] * inv, endpoints_base[:, 1] * inv
        c, s = np.cos(particles[:, 2:3]) , np.sin(particles[:, 2:3])
        px = (particles[:, 0:1] - self.grid.origin_xy[0]) * inv + 1.0
        py = (particles[:, 1:2] - self.grid.origin_xy[1]) * inv + 1.0
        col = np.clip(px + c * ex - s * ey, 0.0, w - 1).astype(np.intp)
        row = np.clip(py + s * ex + c * ey, 0.0, h - 1).astype(np.intp)
        return row * w + col

    def beam_sums(self, particles: np.ndarray, endpoints_base: np.ndarray,
                  cubes: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(M,) sum of log p and (M,) sum of p^3 (zeros unless `cubes`) over the end points (N, 2),
        base frame, seen from each particle (M, 3)."""
        inv = 1.0 / self.grid.resolution_m
        h, w = self.dist_m.shape
        ends = np.ascontiguousarray(endpoints_base, dtype=np.float64) * inv
        return _beam_sums(np.ascontiguousarray(particles, dtype=np.float64), ends[:, 0].copy(), ends[:, 1].copy(),
                          self.log_p_beam, self.p_cubed, bool(cubes), inv, self.grid.origin_xy[0], self.grid.origin_xy[1],
                          w, h)

    def explained_fraction(self, pose: np.ndarray, endpoints_base: np.ndarray, dist_m: float) -> float:
        """Share of the end points that land within dist_m of an obstacle seen from `pose` (3,):
        the cells of `cells` in one compiled pass (numpy's cos and sin of the one heading)."""
        if len(endpoints_base) == 0:
            return 0.0
        x, y, yaw = np.asarray(pose, dtype=np.float64)
        inv = 1.0 / self.grid.resolution_m
        h, w = self.dist_m.shape
        ends = np.ascontiguousarray(endpoints_base, dtype=np.float64)
        px = (x - self.grid.origin_xy[0]) * inv + 1.0
        py = (y - self.grid.origin_xy[1]) * inv + 1.0
        near = _within(ends, inv, px, py, np.cos(yaw), np.sin(yaw), self.dist_flat_m, np.float32(dist_m), w, h)
        return near / len(ends)


@njit(cache=True, fastmath=True, nogil=True)
def _beam_model_sums(particles, sensor_pose, ranges, angles, dist, inv_res, res, origin_x, origin_y, width, height,
                     range_max, z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short):
    """Per particle: sum of log p and of p^3 of Nav2's beam model, expected ranges sphere-traced
    through the distance transform `dist` (flat, padded, 0 on obstacles and off the map)."""
    m, n = particles.shape[0], ranges.shape[0]
    sum_log, sum_cubes = np.empty(m), np.empty(m)
    safe_m = 1.5 * res   # a cell centre's distance overstates a point's by at most this
    for i in range(m):
        c, s = np.cos(particles[i, 2]), np.sin(particles[i, 2])
        ox = particles[i, 0] + c * sensor_pose[0] - s * sensor_pose[1]
        oy = particles[i, 1] + s * sensor_pose[0] + c * sensor_pose[1]
        gx0, gy0 = (ox - origin_x) * inv_res + 1.0, (oy - origin_y) * inv_res + 1.0
        acc_log, acc_cubes = 0.0, 0.0
        for j in range(n):
            bearing = particles[i, 2] + sensor_pose[2] + angles[j]
            dx, dy = np.cos(bearing) * inv_res, np.sin(bearing) * inv_res
            # Beyond r + 4 sigma the expected range no longer changes p (z_hit is gone, z_short
            # depends on the measured range only): stop tracing there.
            t_stop = min(range_max, ranges[j] + 4.0 * sigma_hit)
            t = 0.0
            while t < t_stop:
                gx = min(max(gx0 + dx * t, 0.0), width - 1.0)
                gy = min(max(gy0 + dy * t, 0.0), height - 1.0)
                d = dist[int(gy) * width + int(gx)]
                if d <= 0.0:
                    break
                t += max(d - safe_m, 0.5 * res)
            expected = min(t, t_stop)
            z = ranges[j] - expected
            p = z_hit * np.exp(-z * z / (2.0 * sigma_hit * sigma_hit))
            if z < 0.0:
                p += z_short * lambda_short * np.exp(-lambda_short * ranges[j])
            if ranges[j] >= range_max:
                p += z_max
            else:
                p += z_rand / range_max
            acc_log += np.log(p)
            acc_cubes += p * p * p
        sum_log[i], sum_cubes[i] = acc_log, acc_cubes
    return sum_log, sum_cubes


class BeamModel:
    """Nav2's beam model: expected ranges from the map, compared with the measured ones.

    Expected ranges come from sphere tracing through the distance transform (each step advances by
    the distance to the nearest obstacle), compiled over particles x beams.
    """

    def __init__(self, grid: OccupancyGrid, z_hit: float, z_short: float, z_max: float, z_rand: float,
                 sigma_hit: float, lambda_short: float):
        occupied = occupied_mask(grid)
        dist_m = distance_transform_edt(~occupied) * grid.resolution_m if occupied.any() \
            else np.full(grid.shape, 1e9)
        self.grid = grid
        self.dist_m = np.pad(dist_m, 1, constant_values=0.0)  # off the map: the ray stops
        self.params = (z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short)

    def beam_sums(self, particles: np.ndarray, ranges_m: np.ndarray, angles_rad: np.ndarray,
                  sensor_pose: np.ndarray, range_max_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(M,) sum of log p and (M,) sum of p^3 for measured ranges (N,) at beam angles (N,)
        (range_max_m where there was no return), sensor at sensor_pose (3,) in base."""
        res = self.grid.resolution_m
        h, w = self.dist_m.shape
        return _beam_model_sums(np.ascontiguousarray(particles, dtype=np.float64),
                                np.asarray(sensor_pose, dtype=np.float64), np.ascontiguousarray(ranges_m, float),
                                np.ascontiguousarray(angles_rad, float), self.dist_m.ravel(), 1.0 / res, res,
                                self.grid.origin_xy[0], self.grid.origin_xy[1], w, h, float(range_max_m),
                                *self.params)
