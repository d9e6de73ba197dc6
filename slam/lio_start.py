"""The start of a LiDAR-inertial run: the first sweep, the initialisation from the IMU and the
registrations, and the levellings of the odometry frame (at the first sweep, at the
initialisation, and a moving start's second one once the registrations span MOVING_FIT_S)."""

from __future__ import annotations

import numpy as np

from datasets.transforms import invert, make_T
from slam.backend import Backend, NavEstimate
from slam.config import OdometryConfig
from slam.deskew import deskew, interpolate_poses
from slam.imu_buffer import ImuBuffer
from slam.initialization import (MOVING_FIT_S, density_in_use, gravity_alignment, initialise,
                                 moving_gravity_direction, noise_density)
from slam.map_changes import MapChanges
from slam.scan_poses import ScanPoses

MIN_INIT_SAMPLES = 10  # IMU samples within init_window_s the initialisation takes at least


def replay_guesses(spread, scans: ScanPoses, window_s: float) -> None:
    """Feed `spread` (slam/lio_step.py, GuessSpread) the constant-velocity guesses of the scans
    registered in the last `window_s` (LiDAR-only, before the IMU joined) against their registrations.
    Unmeasured, a first LIO step trusted a noisy gyro's knots alone: a consumer gyro's 0.1 s turns
    them 0.9 deg (1 sigma) off where the registrations at rest agree to hundredths of that, and the
    sweep registered from them went into the map 1.2-1.4 deg off (orchard-rows, 0.05 rad/s/sqrt(Hz)),
    to draw the registrations 10 cm astray once searchable (the drive-off, 2 s later). With wheels the
    LiDAR steps' guess was the wheels', which errs no more than this one: the knots keep at least their weight."""
    replay = ScanPoses()
    for t_ns, T in zip(scans.stamps, scans.poses):
        if (scans.stamps[-1] - t_ns) * 1e-9 > window_s:
            continue
        if len(replay) >= 2:  # the guess from a registered motion, not the first one's from rest
            dR_guess = replay.constant_velocity_delta(t_ns)[:3, :3]
            spread.add(dR_guess, replay.poses[-1][:3, :3].T @ T[:3, :3], (t_ns - replay.stamps[-1]) * 1e-9)
        replay.append(t_ns, T)


class StartLeveller:
    """Shares the odometry's `scans`, `imu`, `backend` (None: LiDAR-only), `map` and `events`;
    `imu_rate` is its list of (stamp_ns, T_world_body), turned in place by a levelling."""

    def __init__(self, config: OdometryConfig, use_imu: bool, T_body_lidar: np.ndarray, scans: ScanPoses,
                 imu: ImuBuffer, backend: Backend | None, map_changes: MapChanges, events: list[str],
                 imu_rate: list[tuple[int, np.ndarray]]):
        self.config, self.use_imu, self.T_body_lidar = config, use_imu, T_body_lidar
        self.scans, self.imu, self.backend, self.map, self.events = scans, imu, backend, map_changes, events
        self.imu_rate = imu_rate
        self.init_path: str | None = None
        self.pending = False      # a moving start is levelled again once its fit spans MOVING_FIT_S
        self.first_scan = None    # (points, stamps, t_ns) of a first sweep to deskew once the motion is known

    def first(self, points: np.ndarray, stamps: np.ndarray, t_ns: int) -> np.ndarray:
        """The first sweep's points (N, 3) into the map; returns its T_world_body (4, 4)."""
        R0 = np.eye(3)
        if self.use_imu and len(self.imu):
            R0 = gravity_alignment(self.imu.accel[-self.config.imu.level_samples:].mean(axis=0))  # level the odometry frame at once
        T0 = make_T(R0, np.zeros(3))
        body = points @ self.T_body_lidar[:3, :3].T + self.T_body_lidar[:3, 3]
        self.map.update(body, T0)
        self.first_scan = (points, stamps, t_ns) if len(np.unique(stamps)) > 1 else None
        return T0

    def redeskew_first_scan(self, delta: np.ndarray, interval_ns: int) -> None:
        """The first sweep went into the map as it came; once the motion is known, put it in straight.
        delta : (4, 4) the motion over `interval_ns` up to the second sweep, which may span several
        sweeps (a throttled topic): the first sweep moved by its share of it."""
        points, stamps, t_ns = self.first_scan
        T0 = self.scans.poses[0]
        knots = np.array([t_ns - max(int(interval_ns), int(stamps.max() - stamps.min())), t_ns], np.int64)
        body = deskew(points, stamps, knots, np.stack([T0 @ invert(delta), T0]), T0, self.T_body_lidar)
        self.map.reset(body @ T0[:3, :3].T + T0[:3, 3])
        self.first_scan = None

    def initialise(self, t_ns: int) -> NavEstimate | None:
        """The IMU's first state, the smoother started from it, once the registrations and the IMU
        span the window; None until then."""
        c = self.config.imu
        span_s = (self.scans.stamps[-1] - self.scans.stamps[0]) * 1e-9
        if len(self.scans) < 3 or span_s < 0.8 * c.init_window_s:  # rest or constant velocity: the registrations must tell
            return None
        # The IMU's window ends where the registrations do once more than half of it would lie past
        # them (a LiDAR slower than 4 Hz, a throttled topic): they alone tell rest from a steady
        # acceleration. At 1.25 Hz a set-off 0.5 s before the sweep read as a static start on the
        # three sweeps at rest before it, its 2.5 m/s^2 taken for gravity 14 deg off.
        end_ns = t_ns if t_ns - self.scans.stamps[-1] <= c.init_window_s * 0.5e9 else int(self.scans.stamps[-1])
        sel = self.imu.between(end_ns - int(c.init_window_s * 1e9), end_ns)
        if sel.sum() < MIN_INIT_SAMPLES or (self.imu.t[sel].max() - self.imu.t[sel].min()) * 1e-9 < 0.8 * c.init_window_s:
            return None
        covered_s = min(span_s, (end_ns - int(self.imu.t[0])) * 1e-9)
        init = initialise(self.imu.gyro[sel], self.imu.accel[sel], c, self.scans.speed_mps(c.init_window_s), covered_s)
        if init is None:  # at rest or setting off: the next scans tell
            return None
        # Re-level the odometry frame: gravity measured now, as seen through the registered pose.
        R_world_imu = self.scans.poses[-1][:3, :3]
        R_fix = gravity_alignment(R_world_imu @ self.imu.accel[sel].mean(axis=0))
        if not np.allclose(R_fix, np.eye(3), atol=1e-9):
            self._relevel(make_T(R_fix, np.zeros(3)))
        T = self.scans.poses[-1]
        if init.static:
            v, sigma = np.zeros(3), self.config.backend.static_velocity_sigma_mps
        else:  # velocity from the first registrations
            v, sigma = self.scans.velocity_mps(), self.config.backend.moving_start_velocity_sigma_mps
        self.init_path = init.path
        self.pending = not init.static
        if init.static:
            self.map.stop()
        self.events.append(f"{t_ns * 1e-9:.3f}: initialised from a {init.path} start, |v0| = {np.linalg.norm(v):.2f} m/s")
        nav = NavEstimate(T, v, init.gyro_bias_radps, init.accel_bias_mps2)
        gyro_density = self._measured_noise(t_ns, sel)
        self.imu.hold_until(self.scans.stamps[-1])
        bias_sigma = self._gyro_bias_sigma(init, gyro_density, sel)
        wider = {} if bias_sigma is None else {"gyro_bias_sigma": bias_sigma}
        self.backend.start(self.scans.stamps[-1] * 1e-9, nav, sigma, **wider)
        if not init.static:  # for `level_again`
            self.backend.keep_inputs()
        return nav

    def _gyro_bias_sigma(self, init, gyro_density: float, sel: np.ndarray) -> float | None:
        """The start's gyro-bias prior sigma: a static start's bias is the mean rate of the window
        (mask `sel`), known to the white noise's density over the root of its span; a consumer
        gyro's 0.5 s (0.05 rad/s/sqrt(Hz): 0.07 rad/s) under the configured 0.01 held a bias that far
        off. None: the configured one."""
        configured = self.config.backend.prior_gyro_bias_sigma_radps
        if not init.static:
            return None
        t = self.imu.t[sel]
        sigma = gyro_density / np.sqrt(max((t.max() - t.min()) * 1e-9, 1e-3))
        return float(sigma) if sigma > configured else None

    def _measured_noise(self, t_ns: int, sel: np.ndarray) -> float:
        """The preintegration's white-noise densities: those the window's samples (mask `sel`) show
        where clearly above the configured ones (`density_in_use`). A consumer IMU with ten times the
        configured noise, taken at its configuration, had its predictions trusted ten times too much."""
        c, t, n = self.config.imu, self.imu.t[sel], int(sel.sum())
        gyro = density_in_use(noise_density(t, self.imu.gyro[sel]), c.gyro_noise, n)
        accel = density_in_use(noise_density(t, self.imu.accel[sel]), c.accel_noise, n)
        if gyro == c.gyro_noise and accel == c.accel_noise:
            return gyro
        self.backend.params.setGyroscopeCovariance(np.eye(3) * gyro**2)  # shared with the step's preintegrations
        self.backend.params.setAccelerometerCovariance(np.eye(3) * accel**2)
        self.events.append(f"{t_ns * 1e-9:.3f}: IMU white noise measured at {gyro:.3g} rad/s/sqrt(Hz), {accel:.3g} "
                           f"m/s^2/sqrt(Hz) (configured {c.gyro_noise:.3g}, {c.accel_noise:.3g}): preintegrated with it")
        return gyro

    def level_again(self) -> NavEstimate | None:
        """Level a moving start again once the registrations span MOVING_FIT_S: the first window's
        specific force holds the robot's own acceleration too (a drive-off: 5-7 deg of tilt). The
        smoother and the map take again what went into them since the start, turned by the fix, so
        that nothing is lost but the old level: a smoother restarted from its last state under the
        start's priors cost 2.4 mm of ATE on the drive-off bag of tests/test_odometry_pipeline.py,
        under its marginal covariances 0.8 mm without any turn. Returns the turned state, None
        where nothing turned."""
        stamps, poses = self._fit_span()
        if stamps is None:  # the registrations do not span the fit yet
            return None
        self.pending = False
        R_fix = np.eye(3)
        # after a restart or across an IMU gap within the span the first window's level stands
        if self.backend.replayable and self.imu.covers(int(stamps[0]), int(stamps[-1])):
            R_fix = gravity_alignment(self._moving_up(stamps, poses))
        if np.allclose(R_fix, np.eye(3), atol=1e-9):
            self.backend.forget_inputs()
            self.map.stop()
            return None
        self._relevel(make_T(R_fix, np.zeros(3)), again=True)
        t_ns = self.scans.stamps[-1]
        tilt_deg = np.degrees(np.arccos(np.clip(R_fix[2, 2], -1.0, 1.0)))
        self.events.append(f"{t_ns * 1e-9:.3f}: moving start levelled again by {tilt_deg:.2f} deg (registered acceleration)")
        return self.backend.relevel(R_fix)

    def _fit_span(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(N,) stamps_ns and (N, 4, 4) T_world_body of the scans registered in the last MOVING_FIT_S
        (within the IMU buffer's reach, from its first sample on); (None, None) until they span it."""
        fit_ns = int(min(MOVING_FIT_S, 0.75 * self.imu.keep_ns * 1e-9) * 1e9)
        stamps = np.asarray(self.scans.stamps, np.int64)
        poses = np.asarray(self.scans.poses).reshape(-1, 4, 4)
        keep = stamps >= max(int(self.imu.t[0]), int(stamps[-1]) - fit_ns)
        if keep.sum() < 4 or stamps[-1] - stamps[keep][0] < 0.9 * fit_ns:
            return None, None
        return stamps[keep], poses[keep]

    def _moving_up(self, stamps: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """World up (3,) over the scans (N,) stamps_ns, (N, 4, 4) T_world_body: `moving_gravity_direction`
        of the IMU samples between them, each turned into the world by the pose at its time."""
        sel = self.imu.between(int(stamps[0]), int(stamps[-1]))
        R = interpolate_poses((stamps - stamps[0]) * 1e-9, poses, (self.imu.t[sel] - stamps[0]) * 1e-9)[:, :3, :3]
        force_world = np.einsum("nij,nj->ni", R, self.imu.accel[sel])
        return moving_gravity_direction(force_world, stamps, poses[:, :3, 3])

    def _relevel(self, T_fix: np.ndarray, again: bool = False) -> None:
        """Turn the poses and the map by T_fix (4, 4); `again`: see MapChanges.turn."""
        self.scans.relevel(T_fix)
        self.imu_rate[:] = [(t, T_fix @ T) for t, T in self.imu_rate]
        self.map.turn(T_fix, again)
