"""The estimate refined against the map (slam.scan_refinement): Gauss-Newton on the distance field
pulls a pose a few centimetres off onto the map, keeps what the scan cannot see where the prior
put it, and the filter tracks tighter with it than with the cloud's mean alone."""

import dataclasses

import numpy as np
import pytest

from slam.config import AmclConfig
from slam.motion_model import compose
from slam.particle_filter import ParticleFilter
from slam.scan_refinement import refine_pose, refine_poses
from slam.sensor_model import LikelihoodField
from test_particle_filter import Drive, errors_of, orchard_grid, ray_cast, run


@pytest.fixture(scope="module")
def grid():
    return orchard_grid()


def end_points(grid, pose, n_beams=360, noise_m=0.0, seed=0):
    """(N, 2) base-frame end points of the beams that hit, seen from pose (3,)."""
    angles = np.linspace(-np.pi, np.pi, n_beams, endpoint=False)
    r = ray_cast(grid, pose, angles, 12.0)
    r = r + np.random.default_rng(seed).normal(0.0, noise_m, r.shape)
    hit = np.isfinite(r)
    return np.column_stack([r[hit] * np.cos(angles[hit]), r[hit] * np.sin(angles[hit])])


def field_of(grid, cfg=AmclConfig()):
    return LikelihoodField(grid, cfg.z_hit, cfg.z_rand, cfg.sigma_hit, cfg.laser_likelihood_max_dist, 12.0)


def test_a_pose_6_cm_and_2_deg_off_is_pulled_onto_the_map_within_a_centimetre(grid):
    truth = np.array([12.3, 6.1, 0.4])
    ends = end_points(grid, truth, noise_m=0.01)
    start = compose(truth, np.array([0.04, -0.045, np.radians(2.0)]))
    prior = np.diag([0.1**2, 0.1**2, np.radians(5.0) ** 2])
    refined = refine_pose(field_of(grid), start, ends, prior, 0.05, 0.3)
    assert np.hypot(*(refined[:2] - truth[:2])) <= 0.01
    assert abs(np.degrees(refined[2] - truth[2])) <= 0.3


def test_what_the_scan_cannot_see_stays_where_the_prior_put_it():
    from datasets.records import OccupancyGrid

    # A corridor 2 m wide and 40 m long, seen from its middle with a 10 m laser: nothing along it.
    res = 0.05
    data = np.zeros((int(4 / res), int(40 / res)), dtype=np.int8)
    data[:int(1 / res), :] = data[-int(1 / res):, :] = 100
    corridor = OccupancyGrid(data, res, (0.0, 0.0))
    truth = np.array([20.0, 2.0, 0.0])
    ends = end_points(corridor, truth)
    ends = ends[np.hypot(*ends.T) < 10.0]
    start = truth + np.array([0.3, 0.05, 0.0])       # 30 cm along, 5 cm across
    prior = np.diag([0.2**2, 0.2**2, np.radians(3.0) ** 2])
    refined = refine_pose(field_of(corridor), start, ends, prior, 0.05, 0.3)
    assert abs(refined[0] - start[0]) <= 0.01        # along: the prior's
    assert abs(refined[1] - truth[1]) <= 0.01        # across: the walls'


def test_a_scan_that_explains_nothing_gives_no_refinement(grid):
    far = np.column_stack([np.full(50, 100.0), np.zeros(50)])   # end points off the map
    assert refine_pose(field_of(grid), np.array([12.0, 6.0, 0.0]), far, np.eye(3) * 0.01, 0.05, 0.3) is None


def test_poses_refined_at_once_are_those_refined_one_by_one_to_the_bit(grid):
    """refine_poses (the wrong-alley check's pool) against refine_pose on each: near the truth, a
    metre off, turned, and one whose end points land on nothing (given back as it was)."""
    truth = np.array([12.3, 6.1, 0.4])
    ends = end_points(grid, truth, n_beams=120, noise_m=0.01)
    poses = np.array([compose(truth, np.array([0.04, -0.045, np.radians(2.0)])), truth + [1.0, 0.0, 0.0],
                      truth + [0.0, 0.3, 0.2], [100.0, 100.0, 0.0]])
    prior = np.diag([0.25, 0.25, 0.0685])
    one_by_one = [refine_pose(field_of(grid), p, ends, prior, 0.05, 0.3) for p in poses]
    assert one_by_one[-1] is None
    expected = np.array([p if r is None else r for p, r in zip(poses, one_by_one)])
    assert np.array_equal(refine_poses(field_of(grid), poses, ends, prior, 0.05, 0.3), expected)
    assert np.hypot(*(expected[0, :2] - truth[:2])) <= 0.02   # measured 0.012 m


def test_refinement_tightens_tracking_over_the_cloud_mean(grid):
    drive = Drive(grid, np.arange(0.0, 45.0, 0.1), seed=1, n_beams=360, noise_m=0.01)
    rmse = {}
    for refine in (False, True):
        pf = ParticleFilter(grid, dataclasses.replace(AmclConfig(), refine_estimate=refine))
        pf.set_initial_pose(drive.truth[0] + [0.3, 0.0, np.deg2rad(5.0)])
        position_m, _ = errors_of(run(pf, drive)[30:], drive.truth[30:])
        rmse[refine] = float(np.sqrt(np.mean(position_m**2)))
    assert rmse[True] <= 0.02 and rmse[True] <= 0.7 * rmse[False], rmse
