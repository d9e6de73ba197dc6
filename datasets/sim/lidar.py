"""Spinning multi-beam LiDAR (RS-16 by default), ray cast through Open3D's RaycastingScene.

A sweep is `columns` firings at equal time steps over 1/rate; each firing casts all beams at
once from the sensor pose at that firing's time, so every point is measured from the pose at
its own time (the skew a moving robot sees). Points are returned in the sensor frame at their
measurement time. The head spins clockwise seen from above (as RoboSense and Velodyne heads do),
starting behind the sensor, so the seam of the sweep is behind the robot.
"""

from __future__ import annotations

import threading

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

        T_map_sensor : (C, 4, 4) one pose per firing (or its top (C, 3, 4) rows), or (4, 4) for a
            sweep from a standing sensor.
        nthreads : Embree's threads for this sweep (0: all cores); each ray's result is the same for any.
        """
        from datasets.sim.open3d_core import open3d
        o3d = open3d()

        scene, reflectivity = scene_and_reflectivity
        T = np.asarray(T_map_sensor, np.float32)
        T = np.broadcast_to(T, (self.columns,) + T.shape[-2:])
        rays = np.empty((self.columns, self.beams, 6), np.float32)
        # The directions rotated straight into the rays (the same product as into an array of their own).
        np.matmul(self._directions32, T[:, :3, :3].transpose(0, 2, 1), out=rays[:, :, 3:])
        rays[:, :, :3] = T[:, None, :3, 3]  # each firing's origin, broadcast over its beams
        rays = rays.reshape(-1, 6)
        hit = scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=nthreads)
        t_hit = hit["t_hit"].numpy()
        index = np.flatnonzero(np.isfinite(t_hit))
        # np.take on contiguous arrays, not fancy indexing: several times faster on (N, 3) rows.
        n = np.take(hit["primitive_normals"].numpy(), index, axis=0)
        d = np.take(rays, index, axis=0)[:, 3:]
        cos_incidence = np.abs(n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1] + n[:, 2] * d[:, 2])
        surface = np.take(reflectivity, np.take(hit["geometry_ids"].numpy(), index), axis=0)
        return index, np.take(t_hit, index).astype(np.float64), surface, cos_incidence

    def measure(self, cast, stamp_ns: int, firing_stamps_ns: np.ndarray, noise: bool = True) -> LidarScan:
        """Apply the sensor model (noise, range limits, dropouts, intensity) to the output of `cast`."""
        return self.scan(self.returns(cast, noise), stamp_ns, firing_stamps_ns)

    def returns(self, cast, noise: bool = True) -> tuple:
        """The sensor model (noise, range limits, dropouts, intensity) on the output of `cast`: the
        returns kept, as their flat ray index (M,) int64, range (M,) float64 and intensity (M,) float32."""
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
        intensity = 255.0 * reflectivity[keep] * (0.3 + 0.7 * cos_incidence[keep])
        if noise:
            intensity += self._rng.standard_normal(intensity.shape, dtype=np.float32) * 2.0
        np.clip(intensity, 0, 255, out=intensity)
        return index, ranges, intensity.astype(np.float32)

    def points(self, returns: tuple) -> np.ndarray:
        """(M, 3) float64 points of `returns` in the sensor frame."""
        index, ranges, _ = returns
        points = np.take(self._directions_flat, index, axis=0)
        points *= ranges[:, None]
        return points

    def scan(self, returns: tuple, stamp_ns: int, firing_stamps_ns: np.ndarray) -> LidarScan:
        """The LidarScan of `returns` (their points in the sensor frame, stamped at their firing)."""
        index, _, intensity = returns
        points = self.points(returns)
        return LidarScan(int(stamp_ns), points, np.take(firing_stamps_ns, np.take(self._column_of, index)), self.frame,
                         True, intensity, np.take(self._ring_of, index))

    def firing_poses(self, motion, T_base_sensor: np.ndarray, start_s: float) -> np.ndarray:
        """(C, 4, 4) T_map_sensor at each firing of the sweep starting at `start_s`."""
        return motion.frame_pose(start_s + self.firing_offsets_s(), T_base_sensor)

    def cast_moving(self, scene_and_reflectivity, motion, T_base_sensor: np.ndarray, start_s: float, nthreads: int = 0):
        """(firing times (C,) s, `cast` output) of the sweep starting at `start_s` from the moving robot."""
        poses = self.firing_poses(motion, T_base_sensor, start_s)
        return start_s + self.firing_offsets_s(), self.cast(scene_and_reflectivity, poses, nthreads)

    def measure_moving(self, times_s: np.ndarray, cast, noise: bool = True, epoch_ns: int = 0) -> LidarScan:
        """The scan of `cast_moving`'s output, stamped at the sweep start (or end, by config), plus `epoch_ns`."""
        return self.scan_moving(times_s, self.returns(cast, noise), epoch_ns)

    def scan_moving(self, times_s: np.ndarray, returns: tuple, epoch_ns: int = 0) -> LidarScan:
        """The scan of the `returns` of a sweep fired at `times_s`, stamped as by `measure_moving`."""
        firing_ns = self._firing_ns(times_s, epoch_ns)
        return self.scan(returns, self._sweep_stamp_ns(firing_ns), firing_ns)

    def sweep_stamp_ns(self, times_s: np.ndarray, epoch_ns: int = 0) -> int:
        """The header stamp `scan_moving` gives the sweep fired at `times_s` (C,)."""
        return int(self._sweep_stamp_ns(self._firing_ns(times_s[[0, -1]], epoch_ns)))

    def _firing_ns(self, times_s: np.ndarray, epoch_ns: int) -> np.ndarray:
        return np.round(times_s * 1e9).astype(np.int64) + epoch_ns

    def _sweep_stamp_ns(self, firing_ns: np.ndarray):
        return firing_ns[0] if self.cfg.stamp_at == "start" else firing_ns[-1]

    def sweep(self, scene_and_reflectivity, motion, T_base_sensor: np.ndarray, start_s: float, noise: bool = True) -> LidarScan:
        """One sweep starting at `start_s` from the moving robot."""
        return self.measure_moving(*self.cast_moving(scene_and_reflectivity, motion, T_base_sensor, start_s), noise)

    def sweep_at(self, scene_and_reflectivity, T_map_sensor: np.ndarray, stamp_ns: int = 0, noise: bool = True) -> LidarScan:
        """One sweep from a standing sensor at T_map_sensor (4, 4); all points stamped `stamp_ns`."""
        cast = self.cast(scene_and_reflectivity, np.asarray(T_map_sensor, np.float64))
        return self.measure(cast, stamp_ns, np.full(self.columns, stamp_ns, np.int64), noise)


def queue_sweeps(casters: list, lidar_cfg: LidarConfig, motion, T_base_sensor: np.ndarray,
                 starts_s) -> threading.Thread:
    """Hands the sweeps starting at `starts_s` to the casting processes (`cast_process.Caster`),
    every `len(casters)`-th one each, as the measuring process reads them back (`Caster.measure`);
    their jobs end after them.

    Their firing poses are sent by the thread returned, in sweep order, ahead of the casts: a full
    pipe blocks that thread only (never the one reading the answers, which the casts wait for)."""
    from datasets.sim.errors import SimError

    starts, lidar = [float(s) for s in starts_s], LidarModel(lidar_cfg)
    for k, caster in enumerate(casters):
        caster.sweeps(lidar_cfg, len(starts[k::len(casters)]))

    def send_poses():
        try:
            for k, start in enumerate(starts):
                casters[k % len(casters)].firing_poses(lidar.firing_poses(motion, T_base_sensor, start))
        except SimError:
            pass  # a casting process ended: reading its answers says so
        finally:
            for caster in casters:
                caster.no_more_jobs()

    sender = threading.Thread(target=send_poses, name="lidar-poses", daemon=True)
    sender.start()
    return sender
