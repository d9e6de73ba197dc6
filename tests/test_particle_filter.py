"""AMCL on a small orchard-like world: scans ray-cast from known poses, odometry with scale error."""

from __future__ import annotations

import numpy as np
import pytest

from datasets.records import OccupancyGrid
from slam.config import AmclConfig
from datasets.records import LaserScan2D
from slam.errors import (LocalisationError, NoFreeSpaceError, NotInitialisedError, PoseInObstacleError,
                         PoseOutsideMapError)
from slam.motion_model import compose, relative, sample_motion, wrap_angle
from slam.particle_filter import BeamScan, ParticleFilter, beam_scan_from_laser
from slam.pose_clusters import best_cluster
from slam.resampling import effective_sample_size, kld_limit, kld_sample_count, tempering_exponent
from slam.sensor_model import free_mask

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
    """(N,) ranges from base pose (3,) by marching every beam at half a cell; inf without a hit."""
    steps = np.arange(0.0, max_range_m, grid.resolution_m / 2)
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


def wheel_odometry(truth: np.ndarray, rng: np.random.Generator, cut: int | None = None) -> np.ndarray:
    """(N, 3) odometry poses along `truth`: its steps with a wheel scale error and noise; at `cut`
    the robot is carried and the odometry sees an ordinary step."""
    steps = np.array([relative(a, b) for a, b in zip(truth[:-1], truth[1:])])
    if cut is not None:
        steps[cut - 1] = steps[cut - 2]
    steps[:, :2] *= 1.03                     # wheel scale error
    steps[:, 2] *= 0.98
    steps += rng.normal(0.0, [0.005, 0.002, 0.002], steps.shape)
    odom = [np.zeros(3)]
    for step in steps:
        odom.append(compose(odom[-1], step))
    return np.array(odom)


class Drive:
    """Truth, odometry and scans of a drive at speed_mps, 10 Hz, odometry with scale errors."""

    def __init__(self, grid, s_m: np.ndarray, seed: int = 0, cut: int | None = None, n_beams: int = 180,
                 noise_m: float = 0.02):
        rng = np.random.default_rng(seed)
        self.truth = serpentine_pose(s_m)
        self.odom = wheel_odometry(self.truth, rng, cut)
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


def test_tracking_from_an_initial_pose_off_by_30_cm_and_5_deg_stays_within_3_cm_and_0_3_deg(grid):
    # measured after the first 3 m: RMSE 0.019 m and 0.14 deg, at most 0.040 m; without the scan
    # refinement of the estimate (the cloud's mean alone) 0.032 m, at most 0.069 m
    drive = Drive(grid, np.arange(0.0, 45.0, 0.1), seed=1)   # 45 m at 1 m/s, 10 Hz
    pf = ParticleFilter(grid)
    pf.set_initial_pose(drive.truth[0] + [0.3, 0.0, np.deg2rad(5.0)])
    estimates = run(pf, drive)
    position_m, yaw_rad = errors_of(estimates[30:], drive.truth[30:])   # after the first 3 m
    assert np.sqrt(np.mean(position_m**2)) <= 0.03
    assert np.rad2deg(np.sqrt(np.mean(yaw_rad**2))) <= 0.3
    assert position_m.max() <= 0.06
    assert all(e.converged for e in estimates[30:])


def test_the_beam_model_tracks_within_3_cm_too(grid):
    # measured RMSE 0.018 m and 0.13 deg
    drive = Drive(grid, np.arange(0.0, 15.0, 0.1), seed=4)
    pf = ParticleFilter(grid, AmclConfig(laser_model_type="beam", laser_max_range=12.0))
    pf.set_initial_pose(drive.truth[0] + [0.3, 0.0, np.deg2rad(5.0)])
    position_m, yaw_rad = errors_of(run(pf, drive)[30:], drive.truth[30:])
    assert np.sqrt(np.mean(position_m**2)) <= 0.03
    assert np.rad2deg(np.sqrt(np.mean(yaw_rad**2))) <= 0.3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_global_localisation_converges_within_3_m_of_driving_and_stays(grid, seed):
    drive = Drive(grid, np.arange(5.0, 25.0, 0.1), seed=seed)   # 20 m from (9, 2), no initial pose
    cfg = AmclConfig(seed=seed)
    pf = ParticleFilter(grid, cfg)
    pf.set_global()
    assert pf.update(drive.odom[0], None, 0).lost           # before any scan
    assert len(pf.particles) == cfg.global_particles
    rc = grid.world_to_grid(pf.particles[:, :2])
    assert free_mask(grid)[rc[:, 0], rc[:, 1]].all()
    estimates = run(pf, drive)
    position_m, _ = errors_of(estimates, drive.truth)
    settled = np.flatnonzero(position_m > 0.25)[-1] + 1
    assert settled <= 30                                          # 3 m at 0.1 m per scan
    assert np.sqrt(np.mean(position_m[settled:] ** 2)) <= 0.05  # measured 0.026-0.033 m (settled after 9-18 scans)
    # Trusted once the cluster has held over search_confirm_m of driving (0.1 m per scan).
    confirmed = settled + int(round(cfg.search_confirm_m / 0.1))
    assert all(e.converged and not e.lost for e in estimates[confirmed + 10:])
    assert not any(e.converged for e in estimates[:confirmed - 10])
    assert not estimates[0].converged and estimates[0].lost      # searching: not to be trusted yet


def test_a_robot_carried_21_m_is_flagged_lost_and_back_within_25_cm_in_2_s(grid):
    # measured: 0.041 m at most before the carry, back after 10 scans, RMSE 0.039 m afterwards
    # 20 m along the first lane, then carried to the third lane while odometry sees an ordinary step
    s = np.concatenate([np.arange(0.0, 20.0, 0.1), np.arange(57.0, 75.0, 0.1)])
    drive = Drive(grid, s, seed=5, cut=200)
    assert np.hypot(*(drive.truth[200, :2] - drive.truth[199, :2])) > 20.0
    pf = ParticleFilter(grid)
    pf.set_initial_pose(drive.truth[0])
    estimates = run(pf, drive)
    position_m, _ = errors_of(estimates, drive.truth)
    assert position_m[:200].max() <= 0.08 and not any(e.lost for e in estimates[:200])
    first_update = next(i for i in range(200, len(s)) if estimates[i].updated)
    assert estimates[first_update].lost
    back = np.flatnonzero(position_m > 0.25)[-1] + 1
    assert back - 200 <= 20                                        # 2 s at 10 Hz
    wrong = np.flatnonzero(position_m[first_update:] > 0.5) + first_update
    assert all(estimates[i].lost and not estimates[i].converged for i in wrong)
    assert np.sqrt(np.mean(position_m[back:] ** 2)) <= 0.05


def test_a_loss_from_returns_off_the_map_while_turning_on_the_spot_ends_once_the_scans_fit_again(grid):
    """10 m along the first lane, then a whole turn on the spot, 0.05 rad a step; from 0.5 m before
    the stop, the beams within 63 deg of ahead end on the ground 2 m in front (where a tilted scan
    plane meets it: returns the map cannot explain). The likelihood dips below the lost level and
    the filter searches, but the tracked place keeps the weight; a turn has no driving, so a search
    that waited for search_confirm_m of it stayed lost for the whole turn (111 of 130 steps, the last
    20 too). Measured: lost on 25 steps, none of the last 20; at most 0.24 m off, 0.06 m over the last 20."""
    rng = np.random.default_rng(0)
    drive = serpentine_pose(np.arange(0.0, 10.0, 0.1))
    stop = drive[-1]
    turn = np.column_stack([np.full((125, 2), stop[:2]), wrap_angle(stop[2] + np.arange(1, 126) * 0.05)])
    truth = np.vstack([drive, turn])
    odom = wheel_odometry(truth, rng)
    angles = np.linspace(-np.pi, np.pi, 180, endpoint=False)
    ground_m = np.where(np.abs(angles) < 0.35 * np.pi, 2.0 / np.maximum(np.cos(angles), 1e-3), np.inf)
    pf = ParticleFilter(grid)
    pf.set_initial_pose(truth[0])
    corrupted = len(drive) - 5
    estimates = []
    for i in range(len(truth)):
        ranges = ray_cast(grid, truth[i], angles, 12.0) + rng.normal(0.0, 0.02, angles.shape)
        if i >= corrupted:
            ranges = np.minimum(ranges, ground_m)
        estimates.append(pf.update(odom[i], BeamScan(i * 100_000_000, ranges, angles, np.zeros(3), 0.2, 12.0),
                                   i * 100_000_000))
    position_m, _ = errors_of(estimates, truth)
    lost = np.array([e.lost for e in estimates])
    assert not lost[:corrupted].any() and lost[corrupted:].any()   # it did get lost
    assert lost[corrupted:].sum() <= 40 and not lost[-20:].any()
    assert position_m[corrupted:].max() <= 0.3 and position_m[-20:].max() <= 0.1


def test_kld_bound_matches_nav2s_formula():
    # one cell: the minimum (Nav2: the maximum); k = 100 cells:
    # (k - 1) / (2 pf_err) * (1 - 2/(9(k-1)) + sqrt(2/(9(k-1))) z)^3 = 990 * 1.04466^3 = 1128.6
    assert kld_limit(np.array([1, 2, 100, 1000]), 0.05, 0.99, 1, 5000).tolist() == [1, 20, 1129, 5000]
    assert kld_limit(np.array([100]), 0.05, 0.99, 500, 1000).tolist() == [1000]


def test_kld_keeps_max_to_global_particles_while_searching_and_drops_to_min_once_converged(grid):
    drive = Drive(grid, np.arange(5.0, 17.0, 0.1), seed=0)
    pf = ParticleFilter(grid, AmclConfig(min_particles=300, max_particles=3000, global_particles=12000))
    pf.set_global()
    assert len(pf.particles) == 12000
    estimates = run(pf, drive)
    first_converged = next(i for i, e in enumerate(estimates) if e.converged)
    assert all(3000 <= e.n_particles <= 12000 for e in estimates[:first_converged])
    assert estimates[first_converged - 1].n_particles < 12000    # the KLD count follows the cloud down
    assert max(e.n_particles for e in estimates[first_converged + 5:]) <= 301   # Nav2 stops one past the bound
    assert pf.weights.shape == (estimates[-1].n_particles,)


def test_a_deferred_resampling_leaves_the_filter_as_an_immediate_one(grid):
    # From a global start (recovery poses, a KLD count that falls) and on into tracking: the
    # estimates, the particle counts and the particles themselves are the immediate filter's to the
    # bit, whether the resampling is finished at once or by whatever next reads the particles.
    drive = Drive(grid, np.arange(5.0, 15.0, 0.1), seed=0)
    cfg = AmclConfig(min_particles=300, max_particles=3000, global_particles=6000)
    immediate, deferred = ParticleFilter(grid, cfg), ParticleFilter(grid, cfg)
    immediate.set_global()
    deferred.set_global()
    pending = 0
    for i in range(len(drive.truth)):
        scan = drive.scan(i)
        a = immediate.update(drive.odom[i], scan, i)
        b = deferred.update(drive.odom[i], scan, i, defer_resampling=True)
        np.testing.assert_array_equal(a.pose, b.pose)
        np.testing.assert_array_equal(a.covariance, b.covariance)
        assert (a.lost, a.converged, a.updated) == (b.lost, b.converged, b.updated)
        pending += deferred._resample_hits is not None
        if i % 3 == 0:
            deferred.finish_update()
        if i % 3 != 1:   # otherwise the next update finishes it
            assert a.n_particles == deferred.particle_count
            np.testing.assert_array_equal(immediate.particles, deferred.particles)
    assert pending >= 10 and a.converged and a.n_particles < 3000   # resampled often, and tracking by the end
    np.testing.assert_array_equal(immediate.weights, deferred.weights)


def test_tempering_keeps_the_effective_sample_size_above_its_floor_and_leaves_a_mild_scan_alone():
    rng = np.random.default_rng(0)
    log_prior = np.full(5000, -np.log(5000))
    sharp = -200.0 * rng.random(5000)            # one scan that all but one particle fail
    b = tempering_exponent(sharp, log_prior, 0.1)
    assert 0.0 < b < 0.1
    assert effective_sample_size(b * sharp) >= 500
    assert effective_sample_size(2.0 * b * sharp) < 500     # not flattened more than it takes
    assert tempering_exponent(-0.1 * rng.random(5000), log_prior, 0.1) == 1.0


def test_the_kld_count_of_a_spread_set_is_large_and_of_a_tight_one_min():
    rng = np.random.default_rng(2)
    spread = np.column_stack([rng.uniform(0, 20, 5000), rng.uniform(0, 20, 5000), rng.uniform(-np.pi, np.pi, 5000)])
    tight = np.column_stack([rng.normal(5.25, 0.05, 5000), rng.normal(5.25, 0.05, 5000), rng.normal(0.1, 0.02, 5000)])
    w = np.full(5000, 1 / 5000)
    assert kld_sample_count(spread, w, rng, 100, 5000, 0.05, 0.99, 0.5, np.deg2rad(10)) == 5000
    # one cell: the bound is min_n = 100, and Nav2's rule stops one sample past it
    assert kld_sample_count(tight, w, rng, 100, 5000, 0.05, 0.99, 0.5, np.deg2rad(10)) == 101


def test_clusters_join_across_plus_minus_pi_and_the_heaviest_gives_the_pose():
    rng = np.random.default_rng(5)
    # One place seen at yaw ~ +-pi (a cloud that straddles the wrap), another 5 m away, lighter.
    yaw = np.where(rng.random(600) < 0.5, np.pi - 0.02, -np.pi + 0.02) + rng.normal(0, 0.005, 600)
    straddling = np.column_stack([rng.normal(1.0, 0.05, 600), rng.normal(2.0, 0.05, 600), yaw])
    other = np.column_stack([rng.normal(6.0, 0.05, 400), rng.normal(2.0, 0.05, 400), rng.normal(0.3, 0.01, 400)])
    particles = np.concatenate([straddling, other])
    stats = best_cluster(particles, np.full(1000, 1e-3), 0.5, np.deg2rad(10))
    assert stats.n_clusters == 2
    assert stats.members[:600].all() and not stats.members[600:].any()
    assert stats.weight == pytest.approx(0.6)
    assert np.hypot(stats.mean[0] - 1.0, stats.mean[1] - 2.0) < 0.01
    assert abs(wrap_angle(stats.mean[2] - np.pi)) < 0.01          # the circular mean, not 0
    assert np.sqrt(stats.covariance[2, 2]) < 0.03                  # yaw spread across the wrap stays small
    # Weighted towards the other place, that one wins; particles the weights ruled out do not count.
    weights = np.concatenate([np.full(600, 1e-4), np.full(400, 1.0)])
    weights /= weights.sum()
    stats = best_cluster(particles, weights, 0.5, np.deg2rad(10))
    assert stats.members[600:].all() and not stats.members[:600].any()
    assert stats.mean[2] == pytest.approx(0.3, abs=0.005)


def test_without_noise_both_motion_models_move_particles_by_the_odometry_step():
    rng = np.random.default_rng(0)
    particles = np.column_stack([rng.uniform(-5, 5, 50), rng.uniform(-5, 5, 50), rng.uniform(-np.pi, np.pi, 50)])
    odom_prev, odom_now = np.array([1.0, 2.0, 0.3]), np.array([1.8, 2.5, 0.9])
    step = relative(odom_prev, odom_now)
    for model in ("differential", "omni"):
        moved = sample_motion(particles, odom_prev, odom_now, (0.0,) * 5, model, rng)
        np.testing.assert_allclose(moved, compose(particles, np.broadcast_to(step, particles.shape)), atol=1e-12)


def test_motion_noise_grows_with_the_step_as_nav2_alphas_say():
    rng = np.random.default_rng(1)
    particles = np.zeros((20000, 3))
    moved = sample_motion(particles, np.zeros(3), np.array([1.0, 0.0, 0.0]), (0.0, 0.0, 0.04, 0.0, 0.0),
                          "differential", rng)
    assert abs(moved[:, 0].mean() - 1.0) < 0.005
    assert abs(moved[:, 0].std() - 0.2) < 0.005          # sqrt(alpha3) * 1 m
    assert np.abs(moved[:, 1:]).max() < 1e-12           # no rotation noise without alpha1/alpha2
    strafe = sample_motion(particles, np.zeros(3), np.array([1.0, 0.0, 0.0]), (0.0, 0.0, 0.0, 0.0, 0.09),
                           "omni", rng)
    assert abs(strafe[:, 1].std() - 0.3) < 0.01           # sqrt(alpha5) * 1 m sideways


def test_a_scan_from_an_upside_down_laser_mounted_sideways_lands_where_the_beams_point():
    scan = LaserScan2D(0, -0.5, 0.25, np.array([2.0, 3.0, np.inf, 1.5, 4.0]), 0.1, 10.0)
    T_base_laser = np.eye(4)
    T_base_laser[:3, :3] = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])   # rolled over, facing +y
    T_base_laser[:3, 3] = (0.2, -0.1, 0.5)
    beams = beam_scan_from_laser(scan, T_base_laser)
    finite = np.isfinite(scan.ranges_m)
    r, a = scan.ranges_m[finite], scan.angles_rad[finite]
    expected = (T_base_laser[:3, :3] @ np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)]))[:2].T \
        + T_base_laser[:2, 3]
    r, a = beams.ranges_m[finite], beams.angles_rad[finite]
    sensor = np.broadcast_to(beams.sensor_pose, (len(r), 3))
    got = compose(sensor, np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)]))[:, :2]
    np.testing.assert_allclose(got, expected, atol=1e-12)
    assert np.isinf(beams.ranges_m[2])


def test_nav2s_sum_of_cubes_scoring_tracks_too_if_less_tightly(grid):
    drive = Drive(grid, np.arange(0.0, 15.0, 0.1), seed=4)
    pf = ParticleFilter(grid, AmclConfig(laser_score="sum_cubes"))
    pf.set_initial_pose(drive.truth[0] + [0.3, 0.0, np.deg2rad(5.0)])
    position_m, yaw_rad = errors_of(run(pf, drive)[30:], drive.truth[30:])
    assert np.sqrt(np.mean(position_m**2)) <= 0.08 and position_m.max() <= 0.25
    assert np.rad2deg(np.sqrt(np.mean(yaw_rad**2))) <= 1.5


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


def test_sensor_due_says_when_a_scan_would_be_used_and_skipping_it_then_changes_nothing(grid):
    drive = Drive(grid, np.arange(0.0, 2.0, 0.1), seed=2)
    with_all, skipping = ParticleFilter(grid), ParticleFilter(grid)
    for pf in (with_all, skipping):
        pf.set_initial_pose(drive.truth[0])
    due = []
    for i in range(len(drive.truth)):
        due.append(skipping.sensor_due(drive.odom[i]))
        scan = drive.scan(i)  # once: the drive's range noise draws from its own generator
        a = with_all.update(drive.odom[i], scan, i * 100_000_000)
        b = skipping.update(drive.odom[i], scan if due[-1] else None, i * 100_000_000)
        assert a.updated == due[-1] == b.updated   # due exactly when the full filter runs its sensor update
        np.testing.assert_array_equal(a.pose, b.pose)
        np.testing.assert_array_equal(with_all.particles, skipping.particles)
    # odometry runs 3 % long: 0.25 m is passed every third step of 0.1 m
    assert due[:7] == [True, False, False, True, False, False, True]


def test_odometry_without_scans_predicts_and_the_next_scan_is_used_at_once(grid):
    drive = Drive(grid, np.arange(0.0, 12.0, 0.1), seed=3)
    pf = ParticleFilter(grid)
    pf.set_initial_pose(drive.truth[0])
    estimates = []
    for i in range(len(drive.truth)):
        with_scan = i % 5 == 0                       # odometry at 10 Hz, scans at 2 Hz
        estimates.append(pf.update(drive.odom[i], drive.scan(i) if with_scan else None, i))
        assert estimates[-1].updated == (with_scan and i > 0 or i == 0)   # 0.5 m since the last scan: due
        cloud_xy = np.average(pf.particles[:, :2], axis=0, weights=pf.weights)
        assert np.hypot(*(cloud_xy - estimates[-1].pose[:2])) < 0.1     # the cloud moves with odometry
    position_m, yaw_rad = errors_of(estimates[10:], drive.truth[10:])
    assert np.sqrt(np.mean(position_m**2)) <= 0.05 and position_m.max() <= 0.15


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


def test_bad_odometry_and_scans_are_refused_by_what_is_wrong(grid):
    pf = ParticleFilter(grid)
    pf.set_initial_pose(np.array([9.0, 2.0, 0.0]))
    with pytest.raises(LocalisationError, match=r"^odometry pose must be three finite numbers x, y, yaw, got \[ 0\. nan  0\.\]$"):
        pf.update(np.array([0.0, np.nan, 0.0]), None, 0)
    bad = BeamScan(0, np.ones(4), np.zeros(3), np.zeros(3), 0.1, 10.0)
    with pytest.raises(LocalisationError, match=r"^scan ranges \(4,\) and angles \(3,\) must be two arrays of one length$"):
        pf.update(np.zeros(3), bad, 0)


def test_a_map_without_free_cells_cannot_spread_particles():
    occupied = OccupancyGrid(np.full((10, 10), 100, dtype=np.int8), 0.1)
    with pytest.raises(NoFreeSpaceError, match="^the map has no free cell to spread particles over$"):
        ParticleFilter(occupied).set_global()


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
    ({"refine_sigma_m": 0.0}, "refine_sigma_m must be positive, got 0.0"),
    ({"refine_max_beams": 2}, "refine_max_beams must be >= 3, got 2"),
    ({"resample_neff_ratio": 1.5}, r"resample_neff_ratio must lie in \(0, 1\], got 1.5"),
    ({"global_particles": 0}, "global_particles must be >= 1, got 0"),
    ({"search_min_ess_ratio": 1.5}, r"search_min_ess_ratio must lie in \[0, 1\], got 1.5"),
    ({"search_confirm_m": -1.0}, "search_confirm_m must be >= 0, got -1.0"),
])
def test_bad_config_values_are_refused_by_name(values, message):
    with pytest.raises(ValueError, match=message):
        AmclConfig(**values)
