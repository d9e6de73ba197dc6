"""Registering a scan's points again (ScanMatcher.register_again: deskewed anew, or from a search's
answer) keeps the first registration's subsample, matches and clearance; the steps far from a
registration's end are taken on every other point; a kept match obeys the search radius."""

import numpy as np

from datasets.transforms import exp_so3
from slam.config import OdometryConfig
from slam.map_index import Clearance, MapIndex
from slam.registration import ScanMatcher


def _scene(rng):
    """Ground, three walls at different headings and posts (N, 3): every direction observed."""
    ground = np.column_stack([rng.uniform(-15, 15, (30000, 2)), 0.01 * rng.standard_normal(30000)])
    walls = []
    for heading, offset in ((0.0, 8.0), (1.2, -7.0), (2.3, 9.0)):
        along, up = rng.uniform(-12, 12, 6000), rng.uniform(0, 3, 6000)
        c, s = np.cos(heading), np.sin(heading)
        walls.append(np.column_stack([c * along - s * offset, s * along + c * offset, up]))
    posts = np.repeat(rng.uniform(-10, 10, (30, 3)) * [1, 1, 0], 300, axis=0)
    th = rng.uniform(0, 2 * np.pi, len(posts))
    posts += np.column_stack([0.15 * np.cos(th), 0.15 * np.sin(th), rng.uniform(0, 2.0, len(posts))])
    return np.vstack([ground, *walls, posts])


def _pose(rotvec, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = exp_so3(np.asarray(rotvec, float)), t
    return T


def _matcher_and_scan(rng):
    config = OdometryConfig()
    matcher = ScanMatcher(config.scan, config.icp)
    world = _scene(rng)
    matcher.update_map(world[matcher.insert_subset(world)], np.eye(4))
    T_true = _pose([0.0, 0.0, 0.02], [0.3, -0.2, 0.0])
    seen = (world - T_true[:3, 3]) @ T_true[:3, :3] + 0.01 * rng.standard_normal(world.shape)
    return matcher, matcher.source_of(seen[matcher.insert_subset(seen)]), T_true


def _errors(T, T_true):
    D = np.linalg.inv(T_true) @ T
    return float(np.linalg.norm(D[:3, 3])), float(np.degrees(np.arccos(np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1))))


def test_a_kept_match_beyond_the_search_radius_is_dropped_as_a_search_would_drop_it():
    rng = np.random.default_rng(2)
    index = MapIndex(0.3)
    stored = _scene(rng)
    index.insert(stored)
    body = stored[rng.choice(len(stored), 2000, replace=False)] + 0.04 * rng.standard_normal((2000, 3))
    clearance = Clearance(len(body))
    index.plane_system(body, np.eye(4), 0.6, 0.2, 10, None, clearance)  # filled at the wider radius
    H, g, count, match = index.plane_system(body, np.eye(4), 0.05, 0.2, 10, None, clearance)
    H0, g0, count0, match0 = index.plane_system(body, np.eye(4), 0.05, 0.2, 10)
    # Measured: 565 of 2000 within 5 cm; before, the clearance of the 0.6 m search kept all 2000.
    assert 500 < count0 < 650
    assert count == count0
    np.testing.assert_array_equal(match, match0)
    np.testing.assert_allclose(H, H0, rtol=1e-12, atol=1e-12 * np.abs(H0).max())


def test_registering_the_same_points_again_keeps_the_subsample_and_lands_where_a_fresh_registration_does():
    rng = np.random.default_rng(5)
    matcher, source, T_true = _matcher_and_scan(rng)
    first = matcher.register(source, np.eye(4))
    assert _errors(first.T_world_body, T_true)[0] < 0.004
    chosen = matcher._last_fit.chosen
    # deskewed anew: every point moved by up to 3 cm
    moved = source + 0.03 * rng.uniform(-1, 1, source.shape) / np.sqrt(3)
    again = matcher.register_again(moved, first.T_world_body)
    assert matcher._last_fit.chosen is chosen
    fresh_matcher, _, _ = _matcher_and_scan(np.random.default_rng(5))
    fresh_matcher.register(source, np.eye(4))  # the same threshold's history
    fresh = fresh_matcher.register(moved, first.T_world_body)
    # Measured: 1.2 mm and 0.017 deg from the truth, a fresh registration of the same points 1.7 mm
    # and 0.004 deg (one iteration each from the first's pose)
    for reg in (again, fresh):
        dt, dr = _errors(reg.T_world_body, T_true)
        assert dt < 0.004 and dr < 0.03
    assert abs(again.correspondences - fresh.correspondences) < 0.02 * fresh.correspondences
    # after a map change the clearance no longer holds: a fresh subsample is drawn
    matcher.update_map(np.zeros((10, 3)) + [0.0, 0.0, 5.0], np.eye(4))
    matcher.register_again(moved, first.T_world_body)
    assert matcher._last_fit.chosen is not chosen


def test_a_registration_far_from_its_end_converges_and_returns_the_information_of_all_its_points():
    rng = np.random.default_rng(9)
    matcher, source, T_true = _matcher_and_scan(rng)
    matcher.register(source, T_true)  # the threshold's first sample
    T_guess = _pose([0.0, 0.0, 0.02 + np.radians(3.0)], [0.55, -0.05, 0.0])  # 0.3 m and 3 deg off
    reg = matcher.register(source, T_guess, halve_far_steps=True)
    dt, dr = _errors(reg.T_world_body, T_true)
    # Measured: 1.7 mm and 0.004 deg after 5 iterations, the first two (0.17 and 0.10) on every other point
    assert dt < 0.004 and dr < 0.02
    sub = source[matcher._last_fit.chosen]
    H, _, count, _ = matcher._linearise(sub, reg.T_world_body, reg.threshold_m)
    assert reg.correspondences == count
    scale = reg.information[5, 5] / H[5, 5]
    np.testing.assert_allclose(reg.information, H * scale, rtol=1e-9, atol=1e-9 * np.abs(reg.information).max())



def test_a_registration_whose_steps_stay_long_gives_up_and_goes_on_from_there_when_registered_again():
    rng = np.random.default_rng(9)
    matcher, source, T_true = _matcher_and_scan(rng)
    matcher.register(source, T_true)  # the threshold's first sample
    T_guess = _pose([0.0, 0.0, 0.02 + np.radians(15.0)], [0.8, -0.2, 0.0])  # 0.5 m and 15 deg off
    whole = matcher.register(source, T_guess, halve_far_steps=True)
    # Measured: converged after 9 iterations (steps 0.067 / 0.067 / 0.108 / 0.152 / 0.122 / 0.078 /
    # 0.027 ...), 1.7 mm and 0.001 deg off
    dt, dr = _errors(whole.T_world_body, T_true)
    assert not whole.stalled and whole.iterations < matcher.icp.refine_iterations and matcher.converging(whole)
    assert dt < 0.004 and dr < 0.02
    stalled = matcher.register(source, T_guess, halve_far_steps=True, give_up_stalled=True)
    # Measured: steps 0.085 / 0.125 / 0.199 / 0.226 / 0.187 / 0.051: it gives up after 6, 1.1 cm and
    # 0.04 deg off, and is not converging (in the LiDAR-only step the search follows, and keeps it)
    assert stalled.stalled and stalled.iterations == matcher.icp.stall_iterations and not matcher.converging(stalled)
    assert _errors(stalled.T_world_body, T_true)[0] > 0.005
    again = matcher.register_again(source, stalled.T_world_body, halve_far_steps=True)
    # Measured: 2 iterations, 0.7 mm and 0.006 deg off
    dt, dr = _errors(again.T_world_body, T_true)
    assert not again.stalled and again.iterations <= 3 and matcher.converging(again)
    assert dt < 0.004 and dr < 0.02
