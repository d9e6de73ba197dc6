"""Spinning multi-beam LiDAR (RS-16 by default), ray cast through Open3D's RaycastingScene.

A sweep is `columns` firings at equal time steps over 1/rate; each firing casts all beams at
once from the sensor pose at that firing's time, so every point is measured from the pose at
its own time (the skew a moving robot sees). Points are returned in the sensor frame at their
measurement time. The head spins clockwise seen from above (as RoboSense and Velodyne heads do),
starting behind the sensor, so the seam of the sweep is behind the robot.
"""

from __future__ import annotations

import numpy as np

from datasets.records import LidarScan
from datasets.sim.config import LidarConfig


class LidarModel:
    """Ray directions of one sweep and the measurement model (noise, dropouts, intensity)."""

    def __init__(self, cfg: LidarConfig, seed: int = 0, frame: str = "lidar_link"):
        self.cfg = cfg
        self.frame = frame
        self._rng = np.random.default_rng([seed, 4])
        self.columns = int(round(360.0 / cfg.azimuth_step_deg))
        elevation = np.radians(np.asarray(cfg.elevations_deg, np.float64))
        self.ring_order = np.argsort(elevation, kind="stable")  # ring 0 = lowest beam
        elevation = elevation[self.ring_order]
        self.azimuth_rad = np.pi - 2 * np.pi * np.arange(self.columns) / self.columns
        ce, se = np.cos(elevation), np.sin(elevation)
        ca, sa = np.cos(self.azimuth_rad), np.sin(self.azimuth_rad)
        # (columns, beams, 3) unit directions in the sensor frame.
        self.directions = np.stack([ca[:, None] * ce[None, :], sa[:, None] * ce[None, :],
                                    np.broadcast_to(se, (self.columns, elevation.size))], axis=-1)
        self._directions32 = self.directions.astype(np.float32)
        self._directions_flat = self.directions.reshape(-1, 3)
        self.beams = elevation.size
        # Column and ring of each flat ray index, looked up instead of divided out per sweep.
        self._column_of = np.repeat(np.arange(self.columns), self.beams)
        self._ring_of = np.tile(np.arange(self.beams, dtype=np.uint16), self.columns)
        self.period_s = 1.0 / cfg.rate_hz

    def firing_offsets_s(self) -> np.ndarray:
        """(columns,) firing times from the sweep start."""
        return np.arange(self.columns) * (self.period_s / self.columns)

    def cast(self, scene_and_reflectivity, T_map_sensor: np.ndarray, nthreads: int = 0):
        """The rays that hit something: flat index into (C, B) (M,) int64 in time order, true range
        (M,) float64, surface properties (M, 2) (reflectivity, mean penetration m) and |cos
        incidence| (M,) float32.

        T_map_sensor : (C, 4, 4) one pose per firing, or (4, 4) for a sweep from a standing sensor.
        nthreads : Embree's threads for this sweep (0: all cores); each ray's result is the same for any.
        """
        from datasets.sim.open3d_core import open3d
        o3d = open3d()

        scene, reflectivity = scene_and_reflectivity
        T = np.broadcast_to(np.asarray(T_map_sensor, np.float32), (self.columns, 4, 4))
        directions = np.matmul(self._directions32, T[:, :3, :3].transpose(0, 2, 1))
        rays = np.empty((self.columns, self.beams, 6), np.float32)
        rays[:, :, 3:] = directions
        rays[:, :, :3] = T[:, None, :3, 3]  # each firing's origin, broadcast over its beams
        directions = directions.reshape(-1, 3)
        hit = scene.cast_rays(o3d.core.Tensor.from_numpy(rays.reshape(-1, 6)), nthreads=nthreads)
        t_hit = hit["t_hit"].numpy()
        index = np.flatnonzero(np.isfinite(t_hit))
        # np.take on contiguous arrays, not fancy indexing: several times faster on (N, 3) rows.
        n = np.take(hit["primitive_normals"].numpy(), index, axis=0)
        d = np.take(directions, index, axis=0)
        cos_incidence = np.abs(n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1] + n[:, 2] * d[:, 2])
        surface = np.take(reflectivity, np.take(hit["geometry_ids"].numpy(), index), axis=0)
        return index, np.take(t_hit, index).astype(np.float64), surface, cos_incidence

    def measure(self, cast, stamp_ns: int, firing_stamps_ns: np.ndarray, noise: bool = True) -> LidarScan:
        """Apply the sensor model (noise, range limits, dropouts, intensity) to the output of `cast`."""
        c = self.cfg
        index, t_hit, surface, cos_incidence = cast
        reflectivity, penetration_m = surface[:, 0], surface[:, 1]
        if noise and c.range_noise_m:
            ranges = t_hit + c.range_noise_m * self._rng.standard_normal(t_hit.shape, dtype=np.float32)
        else:
            ranges = t_hit
        if noise and penetration_m.any():
            ranges += penetration_m * self._rng.standard_exponential(t_hit.shape, dtype=np.float32)
        keep = (ranges >= c.min_range_m) & (ranges <= c.max_range_m)
        if noise:
            u = self._rng.random(t_hit.shape, dtype=np.float32)
            # Weak returns (far ones) drop out more often: u >= p + far * (1 - p), far in [0, 1].
            far = ranges - c.far_dropout_start_m
            far *= 1.0 / max(c.max_range_m - c.far_dropout_start_m, 1e-9)
            np.clip(far, 0, 1, out=far)
            keep &= u >= c.dropout_probability + far * (1 - c.dropout_probability)
        index, ranges = index[keep], ranges[keep]
        points = np.take(self._directions_flat, index, axis=0)
        points *= ranges[:, None]
        intensity = 255.0 * reflectivity[keep] * (0.3 + 0.7 * cos_incidence[keep])
        if noise:
            intensity += self._rng.standard_normal(intensity.shape, dtype=np.float32) * 2.0
        np.clip(intensity, 0, 255, out=intensity)
        return LidarScan(int(stamp_ns), points, np.take(firing_stamps_ns, np.take(self._column_of, index)), self.frame,
                         True, intensity.astype(np.float32), np.take(self._ring_of, index))

    def cast_moving(self, scene_and_reflectivity, motion, T_base_sensor: np.ndarray, start_s: float, nthreads: int = 0):
        """(firing times (C,) s, `cast` output) of the sweep starting at `start_s` from the moving robot."""
        times = start_s + self.firing_offsets_s()
        return times, self.cast(scene_and_reflectivity, motion.frame_pose(times, T_base_sensor), nthreads)

    def measure_moving(self, times_s: np.ndarray, cast, noise: bool = True, epoch_ns: int = 0) -> LidarScan:
        """The scan of `cast_moving`'s output, stamped at the sweep start (or end, by config), plus `epoch_ns`."""
        firing_ns = np.round(times_s * 1e9).astype(np.int64) + epoch_ns
        stamp = firing_ns[0] if self.cfg.stamp_at == "start" else firing_ns[-1]
        return self.measure(cast, stamp, firing_ns, noise)

    def sweep(self, scene_and_reflectivity, motion, T_base_sensor: np.ndarray, start_s: float, noise: bool = True) -> LidarScan:
        """One sweep starting at `start_s` from the moving robot."""
        return self.measure_moving(*self.cast_moving(scene_and_reflectivity, motion, T_base_sensor, start_s), noise)

    def sweep_at(self, scene_and_reflectivity, T_map_sensor: np.ndarray, stamp_ns: int = 0, noise: bool = True) -> LidarScan:
        """One sweep from a standing sensor at T_map_sensor (4, 4); all points stamped `stamp_ns`."""
        cast = self.cast(scene_and_reflectivity, np.asarray(T_map_sensor, np.float64))
        return self.measure(cast, stamp_ns, np.full(self.columns, stamp_ns, np.int64), noise)


def queue_sweeps(casters: list, lidar_cfg: LidarConfig, motion, T_base_sensor: np.ndarray, starts_s) -> None:
    """Hands the sweeps starting at `starts_s` to the casting processes (`cast_process.Caster`),
    every `len(casters)`-th one each, as `SweepStream` reads them back."""
    starts = [float(s) for s in starts_s]
    for k, caster in enumerate(casters):
        caster.sweeps(lidar_cfg, motion, T_base_sensor, starts[k::len(casters)])


class SweepStream:
    """The sweeps starting at `starts_s`, in order, stamps offset by `epoch_ns`, prepared ahead of the
    caller: the casting processes given them by `queue_sweeps` cast them (one core each), and one
    thread measures them in sweep order (the noise is one random sequence), while the caller writes
    the ones before. `derive(scan)`, when given, also runs there (e.g. the 2D scan of the sweep). The
    casters' answers to earlier jobs must have been read already."""

    def __init__(self, lidar: LidarModel, casters: list, starts_s, epoch_ns: int = 0, lookahead: int = 2,
                 derive=None):
        from concurrent.futures import ThreadPoolExecutor

        starts = [float(s) for s in starts_s]

        def measure(k: int):
            hits = casters[k % len(casters)].next_hits()
            scan = lidar.measure_moving(starts[k] + lidar.firing_offsets_s(), hits, epoch_ns=epoch_ns)
            return scan, (derive(scan) if derive is not None else None)

        self._measure, self._count = measure, len(starts)
        self._measuring = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lidar-measure")  # FIFO: in order
        self._queue = [self._measuring.submit(measure, k) for k in range(min(lookahead, self._count))]
        self._submitted = len(self._queue)

    def next(self):
        """(LidarScan, derive's result or None) of the next sweep."""
        result = self._queue.pop(0).result()
        if self._submitted < self._count:
            self._queue.append(self._measuring.submit(self._measure, self._submitted))
            self._submitted += 1
        return result

    def close(self) -> None:
        """Stops measuring; a measurement still waiting for its caster returns once the casters are closed."""
        self._measuring.shutdown(wait=False, cancel_futures=True)
