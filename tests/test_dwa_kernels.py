"""The DWA's compiled passes give the numbers of the numpy code they replaced, to the bit, on random
costmaps (obstacles, unknown cells, every inflation radius of the experiments): the rollouts and
their footprint look-up, the curves of the obstacle cost, the guide nodes' slide across the path
and the centre cost, and so whole control steps.

The reference functions below are that earlier code, kept here as the specification.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig, DwaConfig, FootprintConfig
from navigation.costmap import INSCRIBED
from navigation.costmaps import LayeredCostmap
from navigation.dwa import CURVE_BINS, CURVE_POINTS, Dwa
from navigation.guide_nodes import cells_at, centre_cost, pose_cost, slide_across


def reference_rollouts(dwa, pose, velocity, v_cap_mps, steps_s):
    cfg = dwa.config
    v0, w0 = float(velocity[0]), float(velocity[1])
    dt = cfg.control_period_s
    v_lo = max(cfg.min_speed_mps, v0 - cfg.accel_mps2 * dt)
    v_hi = max(v_lo, min(cfg.max_speed_mps, v_cap_mps, v0 + cfg.accel_mps2 * dt))
    w_lo = max(-cfg.max_omega_radps, w0 - cfg.alpha_accel_radps2 * dt)
    w_hi = min(cfg.max_omega_radps, w0 + cfg.alpha_accel_radps2 * dt)
    vs = np.linspace(v_lo, v_hi, cfg.v_samples)
    ws = np.linspace(w_lo, w_hi, cfg.omega_samples)
    v, w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
    t = steps_s[None, :]
    yaw0 = float(pose[2])
    yaw = yaw0 + w[:, None] * t
    straight = np.abs(w) < 1e-6
    w_safe = np.where(straight, 1.0, w)[:, None]
    x = np.where(straight[:, None], v[:, None] * t * np.cos(yaw0), v[:, None] / w_safe * (np.sin(yaw) - np.sin(yaw0)))
    y = np.where(straight[:, None], v[:, None] * t * np.sin(yaw0), -v[:, None] / w_safe * (np.cos(yaw) - np.cos(yaw0)))
    return np.column_stack([v, w]), np.stack([x + pose[0], y + pose[1], yaw], axis=-1)


def reference_curve_cost(dwa, pose, samples, costmap):
    cfg = dwa.config
    length = cfg.max_speed_mps * cfg.sim_time_s
    turn = np.linspace(-np.pi, np.pi, CURVE_BINS)
    s = np.linspace(0.0, length, CURVE_POINTS + 1)[1:]
    kappa = turn / length
    yaw = pose[2] + kappa[:, None] * s[None, :]
    k_safe = np.where(np.abs(kappa) < 1e-9, 1.0, kappa)[:, None]
    straight = (np.abs(kappa) < 1e-9)[:, None]
    x = np.where(straight, s * np.cos(pose[2]), (np.sin(yaw) - np.sin(pose[2])) / k_safe)
    y = np.where(straight, s * np.sin(pose[2]), -(np.cos(yaw) - np.cos(pose[2])) / k_safe)
    clearance = dwa.step_clearance_m(np.stack([x + pose[0], y + pose[1], yaw], axis=-1), costmap)
    cost = dwa.obstacle_cost(clearance, costmap)
    moving = samples[:, 0] > 0.01
    bin_of = np.clip(samples[:, 1] / np.maximum(samples[:, 0], 1e-6) * length, -np.pi, np.pi)
    index = np.round((bin_of + np.pi) / (2 * np.pi) * (turn.size - 1)).astype(int)
    return np.where(moving, cost[index], 1.0)


def reference_centre_cost(costmap, xy, keep_clear_m):
    return pose_cost(costmap.cost_at(xy), costmap.distance_at(xy) - costmap.inscribed_radius_m, keep_clear_m)


def reference_slide_across(nodes, directions, costmap, reach_m, keep_clear_m):
    offsets = np.arange(-reach_m, reach_m + 1e-9, costmap.resolution_m)
    centre = int(np.argmin(np.abs(offsets)))
    normal = np.column_stack([-directions[:, 1], directions[:, 0]])
    normal /= np.maximum(np.hypot(normal[:, 0], normal[:, 1]), 1e-9)[:, None]
    pts = nodes[:, None, :] + offsets[None, :, None] * normal[:, None, :]
    free = costmap.cost_at(pts) < INSCRIBED
    run = np.zeros_like(free)
    run[:, centre:] = np.logical_and.accumulate(free[:, centre:], axis=1)
    run[:, :centre + 1] = np.logical_and.accumulate(free[:, centre::-1], axis=1)[:, ::-1]
    value = np.round(reference_centre_cost(costmap, pts, keep_clear_m).astype(np.float64), 3)
    key = np.where(run, value, np.inf) * (offsets.size + 1) + np.abs(offsets) / reach_m
    best = np.argmin(key, axis=1)
    moved = pts[np.arange(nodes.shape[0]), best]
    return np.where(run[:, centre][:, None], moved, nodes)


def random_layered(rng, size=240):
    data = np.zeros((size, size), np.int8)
    for _ in range(rng.integers(1, 9)):
        r, c = rng.integers(0, size - 10, 2)
        h, w = rng.integers(1, 30, 2)
        data[r:r + h, c:c + w] = 100
    data[rng.integers(0, size, 40), rng.integers(0, size, 40)] = -1
    radius = float(rng.choice([0.3, 0.4, 0.6, 0.8, 1.0]))
    origin = (float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)))
    return LayeredCostmap(OccupancyGrid(data, 0.05, origin), CostmapConfig(inflation_radius_m=radius), FootprintConfig())


@pytest.mark.parametrize("seed", range(3))
def test_the_rollouts_and_their_footprint_clearance_are_those_of_the_numpy_rollouts_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    layered, dwa = random_layered(rng), Dwa()
    for k in range(30):
        pose = np.array([rng.uniform(3, 9), rng.uniform(3, 9), rng.uniform(-np.pi, np.pi)])
        velocity = (rng.uniform(0.0, 0.8), rng.uniform(-1.0, 1.0) if k % 3 else 0.0)
        v_cap = DwaConfig().max_speed_mps if k % 2 else rng.uniform(0.05, 0.8)
        local = layered.local_costmap(pose[:2])
        horizon_s = rng.uniform(0.05, 2.5) if k % 4 == 1 else None  # near the goal: shorter rollouts
        steps_s = dwa.steps_s if horizon_s is None else dwa.steps_s[dwa.steps_s <= max(horizon_s, 0.2) + 1e-9]
        samples, traj, clearance = dwa.rollouts(pose, velocity, v_cap, local, horizon_s)
        ref_samples, ref_traj = reference_rollouts(dwa, pose, velocity, v_cap, steps_s)
        np.testing.assert_array_equal(samples, ref_samples)
        np.testing.assert_array_equal(traj, ref_traj)
        np.testing.assert_array_equal(clearance, dwa.step_clearance_m(ref_traj, local))


@pytest.mark.parametrize("seed", range(3))
def test_the_curve_cost_is_that_of_all_curve_bins_in_numpy_to_the_bit(seed):
    rng = np.random.default_rng(10 + seed)
    layered, dwa = random_layered(rng), Dwa()
    for _ in range(20):
        pose = np.array([rng.uniform(3, 9), rng.uniform(3, 9), rng.uniform(-np.pi, np.pi)])
        local = layered.local_costmap(pose[:2])
        v = rng.uniform(0.0, 0.8, 80)
        v[:6], v[6:12] = 0.0, rng.uniform(0.0, 0.02, 6)  # at rest, creeping: every bin, or none
        samples = np.column_stack([v, rng.uniform(-1.0, 1.0, 80)])
        np.testing.assert_array_equal(dwa.curve_cost(pose, samples, local), reference_curve_cost(dwa, pose, samples, local))


@pytest.mark.parametrize("seed", range(3))
def test_the_guide_nodes_slide_and_centre_cost_are_those_of_the_numpy_code_to_the_bit(seed):
    rng = np.random.default_rng(20 + seed)
    costmap = random_layered(rng).global_costmap()
    for keep in (0.25, 0.13):
        nodes, directions = rng.uniform(-2, 14, (40, 2)), rng.normal(0, 1, (40, 2))
        directions[0] = 0.0
        for reach in (1.0, 0.45):
            np.testing.assert_array_equal(slide_across(nodes, directions, costmap, reach, keep),
                                          reference_slide_across(nodes, directions, costmap, reach, keep))
        pts = rng.uniform(-2, 14, (6, 7, 2))
        got, ref = centre_cost(costmap, pts, keep), reference_centre_cost(costmap, pts, keep)
        assert got.dtype == ref.dtype and got.shape == ref.shape
        np.testing.assert_array_equal(got, ref)
        assert centre_cost(costmap, pts[0, 0], keep).shape == ()
        cost, distance = cells_at(costmap, pts)
        np.testing.assert_array_equal(cost, costmap.cost_at(pts))
        np.testing.assert_array_equal(distance, costmap.distance_at(pts))


def test_the_install_time_step_compiles_every_controller_kernel_and_a_fresh_process_then_loads_them(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}

    def precompile() -> dict:
        done = subprocess.run([sys.executable, "-m", "navigation.precompile"], env=env, capture_output=True,
                              text=True, check=True)
        return json.loads(done.stdout.strip().splitlines()[-1])

    kernels = {"_lookup", "_arcs", "_curves", "_cell_values", "_centre_costs", "_slide", "_march", "_clear_rays"}
    assert precompile() == dict.fromkeys(kernels, "compiled")
    assert precompile() == dict.fromkeys(kernels, "loaded")
