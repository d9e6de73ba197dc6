"""AMCL on a small orchard-like world: scans ray-cast from known poses, odometry with scale error."""

from __future__ import annotations

import numpy as np
import pytest

from datasets.records import OccupancyGrid
from slam.config import AmclConfig
from slam.errors import NotInitialisedError, PoseInObstacleError, PoseOutsideMapError
from slam.motion_model import compose, relative, wrap_angle
from slam.particle_filter import BeamScan, ParticleFilter

RES_M = 0.05
LANES_Y_M = (2.0, 6.0, 10.0, 14.0)
X_START_M, X_END_M = 4.0, 26.0
TURN_R_M = 2.0


def orchard_grid(seed: int = 3) -> OccupancyGrid:
    """30 x 18 m: walls, four rows of jittered trunks (some missing), a shed and a tank."""
    h, w = int(18 / RES_M), int(30 / RES_M)
    data = np.zeros((h, w), dtype=np.int8)
    data[:4, :] = data[-4:, :] = 100
    data[:, :4] = data[:, -4:] = 100
    yy, xx = (np.mgrid[0:h, 0:w] + 0.5) * RES_M
    rng = np.random.default_rng(seed)
    for row_y in (4.0, 8.0, 12.0):
        for x in np.arange(6.0, 25.0, 2.0):
            if rng.random() < 0.15:
                continue
            cx, cy = x + rng.normal(0, 0.25), row_y + rng.normal(0, 0.1)
            data[(xx - cx) ** 2 + (yy - cy) ** 2 <= rng.uniform(0.1, 0.25) ** 2] = 100
    data[(xx > 27.5) & (xx < 29.0) & (yy > 15.5) & (yy < 17.0)] = 100       # shed
    data[(xx - 1.5) ** 2 + (yy - 16.0) ** 2 <= 0.5 ** 2] = 100               # tank
    data[(xx > 14.0) & (xx < 16.0) & (yy > 16.6)] = 100                      # gate post
    return OccupancyGrid(data, RES_M, (0.0, 0.0))


def serpentine_pose(s_m: np.ndarray) -> np.ndarray:
    """(K, 3) poses at arc lengths s_m (K,) of a path along the lanes, turning at their ends."""
    straight, turn = X_END_M - X_START_M, np.pi * TURN_R_M
    period = straight + turn
    s = np.asarray(s_m, dtype=np.float64) % (period * (len(LANES_Y_M) - 1))
    lane = (s // period).astype(int)
    u = s - lane * period
    forward = lane % 2 == 0
    y0 = np.asarray(LANES_Y_M)[lane]
    on_straight = u < straight
    x = np.where(forward, X_START_M + u, X_END_M - u)
    yaw = np.where(forward, 0.0, np.pi)
    phi = (u - straight) / TURN_R_M              # angle turned so far on the half circle
    cx = np.where(forward, X_END_M, X_START_M)
    sign = np.where(forward, 1.0, -1.0)
    tx = cx + sign * TURN_R_M * np.sin(phi)
    ty = y0 + TURN_R_M * (1.0 - np.cos(phi))
    tyaw = np.where(forward, phi, np.pi + phi)
    return np.column_stack([np.where(on_straight, x, tx), np.where(on_straight, y0, ty),
                            wrap_angle(np.where(on_straight, yaw, tyaw))])


def ray_cast(grid: OccupancyGrid, pose: np.ndarray, angles_rad: np.ndarray, max_range_m: float) -> np.ndarray:
    """(N,) ranges from base pose (3,) by marching every beam at a quarter cell; inf without a hit."""
    steps = np.arange(0.0, max_range_m, grid.resolution_m / 4)
    bearing = pose[2] + angles_rad
    x = pose[0] + np.cos(bearing)[:, None] * steps[None, :]
    y = pose[1] + np.sin(bearing)[:, None] * steps[None, :]
    rc = grid.world_to_grid(np.stack([x, y], axis=-1))
    inside = grid.inside(rc)
    hit = np.zeros(x.shape, dtype=bool)
    hit[inside] = grid.data[rc[..., 0][inside], rc[..., 1][inside]] >= 65
    hit |= ~inside
    first = np.argmax(hit, axis=1)
    return np.where(hit.any(axis=1), steps[first], np.inf)


class Drive:
    """Truth, odometry and scans of a drive at speed_mps, 10 Hz, odometry with scale errors."""

    def __init__(self, grid, s_m: np.ndarray, seed: int = 0, cut: int | None = None, n_beams: int = 180,
                 noise_m: float = 0.02):
        rng = np.random.default_rng(seed)
        self.truth = serpentine_pose(s_m)
        steps = np.array([relative(a, b) for a, b in zip(self.truth[:-1], self.truth[1:])])
        if cut is not None:
            steps[cut - 1] = steps[cut - 2]      # carried: odometry sees an ordinary step
        steps[:, :2] *= 1.03                     # wheel scale error
        steps[:, 2] *= 0.98
        steps += rng.normal(0.0, [0.005, 0.002, 0.002], steps.shape)
        odom = [np.zeros(3)]
        for step in steps:
            odom.append(compose(odom[-1], step))
        self.odom = np.array(odom)
        self.angles = np.linspace(-np.pi, np.pi, n_beams, endpoint=False)
        self.grid, self.rng, self.noise_m = grid, rng, noise_m

    def scan(self, i: int) -> BeamScan:
        r = ray_cast(self.grid, self.truth[i], self.angles, 12.0)
        r = r + self.rng.normal(0.0, self.noise_m, r.shape)
        return BeamScan(i * 100_000_000, r, self.angles, np.zeros(3), 0.2, 12.0)


def run(pf: ParticleFilter, drive: Drive):
    out = []
    for i in range(len(drive.truth)):
        out.append(pf.update(drive.odom[i], drive.scan(i), i * 100_000_000))
    return out


def errors_of(estimates, truth):
    pose = np.array([e.pose for e in estimates])
    return np.hypot(*(pose[:, :2] - truth[:, :2]).T), np.abs(wrap_angle(pose[:, 2] - truth[:, 2]))


@pytest.fixture(scope="module")
def grid():
    return orchard_grid()


def test_tracking_from_an_initial_pose_off_by_30_cm_and_5_deg_stays_within_5_cm_and_1_deg(grid):
    drive = Drive(grid, np.arange(0.0, 45.0, 0.1), seed=1)   # 45 m at 1 m/s, 10 Hz
    pf = ParticleFilter(grid)
    pf.set_initial_pose(drive.truth[0] + [0.3, 0.0, np.deg2rad(5.0)])
    estimates = run(pf, drive)
    position_m, yaw_rad = errors_of(estimates[30:], drive.truth[30:])   # after the first 3 m
    assert np.sqrt(np.mean(position_m**2)) <= 0.05
    assert np.rad2deg(np.sqrt(np.mean(yaw_rad**2))) <= 1.0
    assert position_m.max() <= 0.25
    assert all(e.converged for e in estimates[30:])


def test_map_to_odom_maps_the_odometry_pose_onto_the_estimate(grid):
    drive = Drive(grid, np.arange(0.0, 3.0, 0.1), seed=2)
    pf = ParticleFilter(grid)
    pf.set_initial_pose(drive.truth[0])
    for i, e in enumerate(run(pf, drive)):
        np.testing.assert_allclose(compose(e.map_to_odom, drive.odom[i]), e.pose, atol=1e-9)


def test_sensor_update_runs_on_the_first_scan_and_then_after_update_min_d(grid):
    drive = Drive(grid, np.arange(0.0, 1.0, 0.1), seed=2)
    pf = ParticleFilter(grid)
    pf.set_initial_pose(drive.truth[0])
    updated = [e.updated for e in run(pf, drive)]
    # odometry runs 3 % long: about 0.103 m per step, the 0.25 m threshold is passed every third step
    assert updated == [True, False, False, True, False, False, True, False, False, True]


def test_an_initial_pose_outside_the_map_is_refused_with_its_coordinates(grid):
    pf = ParticleFilter(grid)
    with pytest.raises(PoseOutsideMapError,
                       match=r"^initial pose \(31\.000, 2\.000, 0\.000\) lies outside the map "
                             r"\(x 0\.00\.\.30\.00 m, y 0\.00\.\.18\.00 m\)$"):
        pf.set_initial_pose(np.array([31.0, 2.0, 0.0]))


def test_an_initial_pose_inside_an_obstacle_is_refused_with_its_cell(grid):
    pf = ParticleFilter(grid)
    with pytest.raises(PoseInObstacleError,
                       match=r"^initial pose \(28\.000, 16\.000, 1\.000\) lies inside an obstacle "
                             r"\(map cell row 320, col 560\)$"):
        pf.set_initial_pose(np.array([28.0, 16.0, 1.0]))


def test_update_before_any_initial_pose_is_refused(grid):
    with pytest.raises(NotInitialisedError, match="call set_initial_pose or set_global first"):
        ParticleFilter(grid).update(np.zeros(3), None, 0)


@pytest.mark.parametrize("values, message", [
    ({"min_particles": 0}, "min_particles must be >= 1, got 0"),
    ({"min_particles": 600, "max_particles": 500}, r"max_particles \(500\) must be >= min_particles \(600\)"),
    ({"pf_err": 0.0}, r"pf_err must lie in \(0, 1\), got 0.0"),
    ({"alpha3": -0.1}, "alpha3 must be >= 0, got -0.1"),
    ({"sigma_hit": 0.0}, "sigma_hit must be positive, got 0.0"),
    ({"resample_interval": 0}, "resample_interval must be >= 1, got 0"),
    ({"recovery_alpha_slow": 0.5, "recovery_alpha_fast": 0.1}, "recovery_alpha_slow <= recovery_alpha_fast"),
    ({"laser_model_type": "ray"}, "laser_model_type must be likelihood_field or beam, got 'ray'"),
    ({"robot_model_type": "tricycle"}, "robot_model_type must be differential or omni, got 'tricycle'"),
    ({"max_beams": 1}, "max_beams must be >= 2, got 1"),
])
def test_bad_config_values_are_refused_by_name(values, message):
    with pytest.raises(ValueError, match=message):
        AmclConfig(**values)
