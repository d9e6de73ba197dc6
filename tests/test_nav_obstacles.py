"""Closed-loop clearance: how far the footprint stays from obstacles the map did not show.

Short runs with the ground-truth localiser (true pose plus 2 cm / 0.5 deg noise), so that the figures
are the local planner's; benchmarks/navigation_sim.py runs the same experiments with AMCL and 3 seeds.
"""

import re
from functools import lru_cache

import numpy as np
import pytest

from navigation.experiments import (corridor_box_trial, map_world_localisation, orchard_lane_trial,
                                    temporary_obstacle_trial)
from navigation.config import LocalisationConfig, NavigationConfig
from navigation.drive_clearance import clearance_figures
from navigation.footprint import distance_to_cells_m

GROUND_TRUTH = NavigationConfig(localisation=LocalisationConfig(method="ground-truth"))


@lru_cache(maxsize=None)
def corridor(inflation_radius_m: float) -> dict:
    return corridor_box_trial(inflation_radius_m, config=GROUND_TRUTH)


def test_at_inflation_0_6_m_the_robot_passes_the_unmapped_box_at_least_0_20_m_away():
    summary = corridor(0.6)
    assert summary["status"] == "completed" and not summary["collided"]
    assert summary["clearance_min_m"] >= 0.20
    assert summary["clearance_p5_m"] >= summary["clearance_min_m"]
    wp = summary["waypoints"][0]
    assert abs(wp["lateral_m"]) < 0.05 and abs(wp["longitudinal_m"]) < 0.10 and abs(wp["heading_deg"]) < 2.0


def test_at_inflation_1_0_m_the_robot_keeps_at_least_the_clearance_of_inflation_0_6_m_and_never_below_0_10_m():
    summary = corridor(1.0)
    assert summary["status"] == "completed" and not summary["collided"]
    assert summary["clearance_min_m"] >= 0.10
    assert summary["clearance_min_m"] >= corridor(0.6)["clearance_min_m"] - 0.01  # one grid quantum (cells 0.05 m)


def test_at_inflation_1_0_m_the_robot_passes_the_unmapped_box_at_least_0_30_m_away():
    # Measured 0.310 m; 0.279 m with a fixed 2 m lookahead (the robot entered the gap at yaw -0.5 rad).
    assert corridor(1.0)["clearance_min_m"] >= 0.30


def test_at_inflation_1_0_m_the_other_seeds_of_the_benchmark_pass_the_box_at_least_0_30_m_away():
    # Measured 0.310 m for both (seed 1 0.279 m, seed 2 0.267 m with a fixed 2 m lookahead).
    assert min(corridor_box_trial(1.0, seed=seed, config=GROUND_TRUTH)["clearance_min_m"] for seed in (1, 2)) >= 0.30


def test_at_inflation_1_0_m_the_robot_localised_by_amcl_passes_the_unmapped_box_at_least_0_30_m_away():
    # Measured 0.310 m at worst over seeds 0-2. AMCL on the map as built leaned 2.8 cm towards the
    # nearer corridor wall beside the box (flat likelihood inside the 0.5 m walls): 0.275 m.
    amcl = NavigationConfig(localisation=map_world_localisation())
    summary = corridor_box_trial(1.0, config=amcl)
    assert summary["status"] == "completed" and not summary["collided"]
    assert summary["clearance_min_m"] >= 0.30


def test_the_clearance_kept_from_the_box_grows_with_the_inflation_radius():
    # Exact footprint clearance (the polygon to the cells' squares): the rounded figure moves in 5 cm steps.
    # Measured 0.159 / 0.209 / 0.250 / 0.297 / 0.321 m (before the kept clearance grew below 0.6 m: 0.264 /
    # 0.249 / 0.250 / 0.297 / 0.321 m, a fixed 0.25 m floor overriding the radius). The gap leaves 1.5 m,
    # so the floor of 0.10 m holds at every radius.
    radii = (0.3, 0.4, 0.6, 0.8, 1.0)
    runs = [corridor(radius) for radius in radii]
    assert all(r["status"] == "completed" and not r["collided"] for r in runs)
    exact = [r["exact_clearance_min_m"] for r in runs]
    assert min(exact) >= 0.10
    assert all(far > near for near, far in zip(exact, exact[1:])), dict(zip(radii, exact))


def test_the_rounded_clearance_is_the_exact_one_to_within_a_cell():
    summary = corridor(0.6)
    assert abs(summary["clearance_min_m"] - summary["exact_clearance_min_m"]) <= 0.05  # the world's cells: 0.05 m
    assert summary["exact_clearance_p5_m"] >= summary["exact_clearance_min_m"]


def test_in_an_orchard_lane_the_robot_passes_an_unmapped_crate_at_least_0_30_m_away_at_inflation_1_0_m():
    summary = orchard_lane_trial(1.0, config=GROUND_TRUTH)
    assert summary["status"] == "completed" and not summary["collided"]
    assert summary["clearance_min_m"] >= 0.30
    # The closest approach is beside the crate at (10, 6), not at a trunk.
    assert abs(summary["clearance_min_xy"][0] - 10.0) < 1.0


def test_a_temporary_obstacle_on_the_path_is_passed_at_least_0_25_m_away():
    summary = temporary_obstacle_trial(config=GROUND_TRUTH)
    assert summary["status"] == "completed" and not summary["collided"] and summary["replans"] >= 2
    assert summary["clearance_min_m"] >= 0.25  # measured 0.291 m (AMCL seeds 0-2: 0.291, 0.310, 0.291 m)


def test_when_the_gaps_are_too_narrow_the_robot_stops_and_reports_no_path():
    summary = corridor_box_trial(0.6, gap_m=0.7, config=GROUND_TRUTH)  # 0.7 m each side: narrower than the robot
    assert summary["status"] == "no_path"
    # replanned from where it stood, before the box's face at x = 6.5 m, towards the mission's goal
    found = re.fullmatch(r"no path from start \((-?\d+\.\d\d), (-?\d+\.\d\d)\) to goal \(12\.00, 2\.50\): they are "
                         r"not connected through traversable cells \(\d+ cells reachable\)", summary["reason"])
    assert found, summary["reason"]
    x, y = float(found[1]), float(found[2])
    assert 2.0 <= x < 6.5 and abs(y - 2.5) < 0.2, summary["reason"]
    assert not summary["collided"]
    assert summary["driven_length_m"] < 4.0  # it stopped before the box instead of wandering


def test_clearance_figures_give_the_minimum_its_place_and_the_5th_percentile():
    clearance = np.concatenate([np.full(95, 1.0), [0.5, 0.4, 0.3, 0.2, 0.1]])
    where = np.column_stack([np.arange(100.0), np.zeros(100)])
    figures = clearance_figures(clearance, where)
    assert figures["clearance_min_m"] == pytest.approx(0.1)
    assert figures["clearance_min_xy"] == [99.0, 0.0] and figures["clearance_min_step"] == 99
    assert figures["clearance_p5_m"] == pytest.approx(np.percentile(clearance, 5))
    assert clearance_figures(np.array([]), np.zeros((0, 2)))["clearance_min_m"] is None


def test_the_exact_clearance_of_a_polygon_to_cells_matches_a_dense_sampling():
    rng = np.random.default_rng(4)
    corners = np.array([[0.5, 0.375], [-0.5, 0.375], [-0.5, -0.375], [0.5, -0.375]])
    edge_t = np.linspace(0.0, 1.0, 801)[:, None]
    square = np.stack(np.meshgrid(*[np.linspace(-0.025, 0.025, 21)] * 2), axis=-1).reshape(-1, 2)
    for _ in range(20):
        yaw = rng.uniform(-np.pi, np.pi)
        rotation = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        polygon = corners @ rotation.T + rng.uniform(-0.5, 0.5, 2)
        cells = rng.uniform(-1.5, 1.5, (6, 2))
        exact = distance_to_cells_m(polygon, cells, 0.025)
        outline = np.vstack([a + (b - a) * edge_t for a, b in zip(polygon, np.roll(polygon, -1, axis=0))])
        for cell, d in zip(cells, exact):
            inside = np.all(np.abs((square + cell - polygon.mean(axis=0)) @ rotation) <= [0.5, 0.375], axis=1)
            sampled = 0.0 if inside.any() else np.hypot(*(outline[:, None] - (square + cell)[None]).T).min()
            assert d == pytest.approx(sampled, abs=3e-3)
