"""The paper's planner comparison: Dijkstra, A*, the improved A* (default: the printed weight floored at 1)
and both literal readings of its weight on a maze grid and orchard grids (time, length, nodes); the
orchard suite (1540 x 480-cell maps from the simulator's ground truth and synthetic tree rows, several
worlds, seeds and start/goal pairs, the default plan settings: target improved/A* nodes <= 0.85x with
the path within 5 % of the optimum); the first plan of a fresh process with and without the
install-time compiled kernels; the full default plan across 1000 x 1000-cell orchard and open maps
(target 0.5 s), and PyPI python-motion-planning's A* as a peer on the small maze and the 1000 x 1000
orchard (in its own venv ~/.cache/orchard-slam/venvs/pmp, created when missing).

Run: .venv/bin/python benchmarks/planners.py            (all of the above)
     .venv/bin/python benchmarks/planners.py --study    (why the printed weight gains little on lane maps)
"""

from __future__ import annotations

import importlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig, PlannerConfig
from navigation.costmaps import costmap_from_grid
from navigation.planners import plan_path, traversable
from navigation.synthetic_maps import maze_grid, orchard_grid

NAMES = ["dijkstra", "astar", "improved-astar", "improved-astar-printed", "improved-astar-text"]
REPEATS = 5  # the 1000 x 1000 plans report the median (and the slowest) of this many runs
VENV = Path(os.environ.get("ORCHARD_CACHE", Path.home() / ".cache" / "orchard-slam")) / "venvs" / "pmp"

PEER = r"""
import json, sys, time, numpy as np
from python_motion_planning.common import Grid, TYPES
from python_motion_planning.path_planner import AStar
blocked = np.load(sys.argv[1]); s = tuple(json.loads(sys.argv[2])); g = tuple(json.loads(sys.argv[3]))
grid = Grid(bounds=[[0, blocked.shape[0]], [0, blocked.shape[1]]], resolution=1.0)
grid.type_map[blocked] = TYPES.OBSTACLE
planner = AStar(map_=grid, start=s, goal=g)
t = time.perf_counter(); path, info = planner.plan(); t = time.perf_counter() - t
print(json.dumps({"time_s": t, "length": float(info["length"]), "nodes": len(info["expand"]), "success": info["success"]}))
"""


def peer_venv() -> Path | None:
    python = VENV / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "python-motion-planning"], check=True)
    return python


def compare(label, costmap, start, goal, raw=True):
    """raw: geometric cost, no clearance margin, no post-processing (the paper's setting); else the defaults."""
    cfg = PlannerConfig(cost_penalty=0.0, clearance_margin_m=0.0, shortcut=False, smooth=False) if raw else PlannerConfig()
    rows = {}
    for name in NAMES:
        p = plan_path(costmap, start, goal, cfg, name)
        rows[name] = p
        print(f"{label:26s} {name:24s} nodes {p.nodes_expanded:8d}  length {p.raw_length_m:8.2f} m  time {p.time_s:6.3f} s")
    a, d = rows["astar"], rows["dijkstra"]
    for name in NAMES[2:]:
        r = rows[name]
        print(f"{label:26s} {name:24s} nodes/A* {r.nodes_expanded / a.nodes_expanded:5.2f}  length/Dijkstra {r.raw_length_m / d.raw_length_m:5.3f}")
    return rows


FIRST = r"""
import json, time
c0 = time.process_time()
import numpy as np
from datasets.numba_cache import cache_counts
from datasets.records import OccupancyGrid
from navigation.costmaps import costmap_from_grid
from navigation.planners import plan_path
from navigation.planners.grid_search import _search
cm = costmap_from_grid(OccupancyGrid(np.zeros((200, 200), np.int8), 0.05))
c1 = time.process_time()
plan_path(cm, (1.0, 1.0), (9.0, 9.0))
c2 = time.process_time()
plan_path(cm, (1.0, 9.0), (9.0, 1.0))
c3 = time.process_time()
loaded, compiled = cache_counts(_search)
print(json.dumps({"import_s": c1 - c0, "first_s": c2 - c1, "second_s": c3 - c2, "loaded": loaded, "compiled": compiled}))
"""


def first_call() -> None:
    """The first plan of fresh processes on an empty numba cache: without the install-time step (what
    a user's first `orchard-plan` paid), then after `python -m navigation.planners.precompile`, and the
    process after that. CPU time of each child (the machine is shared)."""
    with tempfile.TemporaryDirectory() as tmp:
        def child(cache, *args):
            env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / cache)}
            out = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True, check=True)
            return out.stdout.strip().splitlines()[-1]

        runs = [("no install-time step", json.loads(child("cold", "-c", FIRST)))]
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
        report = child("installed", "-m", "navigation.planners.precompile")
        print(f"install-time step (make setup: python -m navigation.planners.precompile): {report}, "
              f"{resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - c0:.2f} s CPU")
        runs += [(label, json.loads(child("installed", "-c", FIRST))) for label in ("first after install", "next process")]
    for label, r in runs:
        print(f"fresh process, {label:20s}: first plan {r['first_s']:.3f} s CPU, second plan {r['second_s']:.3f} s CPU "
              f"(kernel signatures loaded {r['loaded']}, compiled {r['compiled']}; imports {r['import_s']:.2f} s)")
    base, first, nxt = (r["first_s"] for _, r in runs)
    print(f"first plan after install / next process's first plan: {first / nxt:.2f} (was {base / nxt:.2f} "
          f"without the install-time step)")


SUITE_NAMES = ["dijkstra", "astar", "improved-astar", "improved-astar-printed", "improved-astar-text"]
SIM_WORLDS = [(3, 61.0, 6.0), (4, 65.0, 4.0), (2, 57.0, 8.0)]  # rows, row length, headland: 1540 x 480 cells
SYNTH_TREES = [(2.0, 0.25), (2.5, 0.3), (1.5, 0.2)]  # tree spacing, trunk radius (m) of orchard_grid 77 x 24 m


def suite_maps():
    """(label, grid, lane centre ys, x range of the rows, fixed start, fixed goal) of each orchard map."""
    from datasets.sim.config import GtMapConfig, WorldConfig
    from datasets.sim.gt_map import ground_truth_map
    from datasets.sim.world import World

    for rows, length_m, headland_m in SIM_WORLDS:
        for seed in range(3):
            world = World(WorldConfig(rows=rows, row_length_m=length_m, headland_m=headland_m), seed=seed)
            lanes = [-2.0 + 4.0 * i for i in range(rows + 1)]
            yield (f"sim {rows} rows seed {seed}", ground_truth_map(world, GtMapConfig()), lanes, (0.0, length_m),
                   (2.0, 2.0), (40.0, 10.0))
    for seed, (spacing_m, trunk_m) in enumerate(SYNTH_TREES):
        grid = orchard_grid(77.0, 24.0, tree_spacing_m=spacing_m, trunk_radius_m=trunk_m, seed=seed)
        yield (f"synthetic trees {spacing_m} m", grid, [2.0 + 4.0 * i for i in range(6)], (5.0, 72.0),
               (7.0, 2.0), (45.0, 10.0))


def suite_pairs(costmap, passable, lanes, x_range, fixed, rng, n_random=4):
    """The fixed pair and `n_random` start/goal pairs in different lanes, at least 15 m apart along x."""
    pairs = [fixed]
    while len(pairs) < n_random + 1:
        a, b = rng.choice(len(lanes), 2, replace=False)
        s = (rng.uniform(*x_range), lanes[a] + rng.uniform(-0.3, 0.3))
        g = (rng.uniform(*x_range), lanes[b] + rng.uniform(-0.3, 0.3))
        rs, rg = costmap.world_to_grid(np.array(s)), costmap.world_to_grid(np.array(g))
        if abs(s[0] - g[0]) >= 15.0 and passable[rs[0], rs[1]] and passable[rg[0], rg[1]]:
            pairs.append((s, g))
    return pairs


def orchard_suite() -> None:
    """Every planner with the default settings (what orchard-plan runs) on each map and pair; nodes
    against A*'s, the searched cost against Dijkstra's (the optimum), final length against Dijkstra's."""
    cfg = PlannerConfig()
    rng = np.random.default_rng(7)
    nodes, cost, length = ({n: [] for n in SUITE_NAMES[2:]} for _ in range(3))
    for label, grid, lanes, x_range, *fixed in suite_maps():
        costmap = costmap_from_grid(grid)
        passable = traversable(costmap, cfg.allow_unknown, cfg.clearance_margin_m)
        for start, goal in suite_pairs(costmap, passable, lanes, x_range, tuple(fixed), rng):
            plans = {n: plan_path(costmap, start, goal, cfg, n) for n in SUITE_NAMES}
            a, d = plans["astar"], plans["dijkstra"]
            line = f"{label:24s} ({start[0]:5.1f}, {start[1]:5.1f}) -> ({goal[0]:5.1f}, {goal[1]:5.1f}) A* {a.nodes_expanded:7d}"
            for n in SUITE_NAMES[2:]:
                p = plans[n]
                nodes[n].append(p.nodes_expanded / a.nodes_expanded)
                cost[n].append(p.cost_m / d.cost_m)
                length[n].append(p.length_m / d.length_m)
                line += f" | {n.replace('improved-astar', 'imp')} {nodes[n][-1]:.2f}x cost {cost[n][-1]:.3f} len {length[n][-1]:.3f}"
            print(line, flush=True)
    print(f"orchard suite, {len(nodes['improved-astar'])} plans on 1540 x 480-cell maps (target: improved-astar nodes/A* "
          f"<= 0.85x, path within 5 % of the optimum):")
    for n in SUITE_NAMES[2:]:
        r, c, L = np.array(nodes[n]), np.array(cost[n]), np.array(length[n])
        print(f"  {n:24s} nodes/A* geometric mean {np.exp(np.log(r).mean()):.3f}, median {np.median(r):.3f}, max {r.max():.3f}; "
              f"cost/optimum mean {c.mean():.4f}, max {c.max():.4f}, within 5 % {(c <= 1.05).sum()}/{c.size}; "
              f"final length/Dijkstra's mean {L.mean():.4f}, max {L.max():.4f}, within 5 % {(L <= 1.05).sum()}/{L.size}")



def study() -> None:
    """Why the printed reading gains little on lane maps: nodes/A* on the orchard suite's plans with each
    candidate cause switched, the raw grid search alone (no post-processing). Causes: the weight's shape
    near the goal (printed vs floored at 1), the cost-aware traversal term (default cost penalty vs none),
    the tie-break towards deeper nodes (on vs off)."""
    from navigation.costmap import MAX_INFLATED
    gs = importlib.import_module("navigation.planners.grid_search")  # the module: the package re-exports its function
    from navigation.planners.heuristics import weighted_heuristic

    rng = np.random.default_rng(7)
    settings = {"cost penalty 2 (default)": PlannerConfig(), "no cost penalty": PlannerConfig(cost_penalty=0.0)}
    ratios, costs = {}, {}
    for label, grid, lanes, x_range, *fixed in suite_maps():
        costmap = costmap_from_grid(grid)
        for setting, cfg in settings.items():
            passable = traversable(costmap, cfg.allow_unknown, cfg.clearance_margin_m)
            levels = np.arange(256, dtype=np.float64)
            factor = (1.0 + cfg.cost_penalty * np.where(levels <= MAX_INFLATED, levels, 0.0) / MAX_INFLATED)[costmap.cost]
            state = rng.bit_generator.state
            for start, goal in suite_pairs(costmap, passable, lanes, x_range, tuple(fixed), rng):
                s, g = costmap.world_to_grid(np.array(start)), costmap.world_to_grid(np.array(goal))
                best = gs.grid_search(passable, s, g, None, factor).cost_cells
                for tie_label, tie in (("tie-break on", 1.0 - 1e-9), ("tie-break off", 1.0)):
                    gs.TIE = tie
                    found = {k: gs.grid_search(passable, s, g, weighted_heuristic(passable.shape, s, g, k), factor)
                             for k in ("astar", "improved-astar-printed", "improved-astar-floored")}
                    for k in ("improved-astar-printed", "improved-astar-floored"):
                        key = (setting, tie_label, k)
                        ratios.setdefault(key, []).append(found[k].nodes_expanded / found["astar"].nodes_expanded)
                        costs.setdefault(key, []).append(found[k].cost_cells / best)
                gs.TIE = 1.0 - 1e-9
            if setting != list(settings)[-1]:
                rng.bit_generator.state = state  # the same pairs under every setting
    print("why: nodes/A* (geometric mean, max) and cost/optimum (max) on the orchard suite, raw grid search")
    for key, r in ratios.items():
        r, c = np.array(r), np.array(costs[key])
        print(f"  {key[0]:26s} {key[1]:14s} {key[2]:24s} nodes/A* {np.exp(np.log(r).mean()):.3f} (max {r.max():.3f}), "
              f"cost/optimum max {c.max():.4f}")



def main() -> None:
    first_call()
    print("paper (MATLAB grid): A* 10.5 s 44.32 m 427 nodes; improved 4.3 s 38.79 m 374 nodes; Dijkstra 18.7 s 38.79 m 684 nodes")
    maze = costmap_from_grid(maze_grid(40, seed=1), CostmapConfig(resolution_m=0.25))
    rows = compare("maze 322x322", maze, (1.5, 1.5), (79.0, 79.0))
    small = costmap_from_grid(maze_grid(12, seed=3), CostmapConfig(resolution_m=0.25))
    compare("maze 98x98", small, (1.5, 1.5), (23.0, 23.0))
    open_map = costmap_from_grid(OccupancyGrid(np.zeros((1000, 1000), np.int8), 0.05))
    compare("open 1000x1000", open_map, (1.0, 1.0), (49.0, 30.0))
    orchard = costmap_from_grid(orchard_grid())
    compare("orchard 1000x1000", orchard, (2.0, 2.0), (48.0, 48.0))
    compare("orchard 1000x1000 cost", orchard, (2.0, 2.0), (48.0, 48.0), raw=False)
    from datasets.sim import ClosedLoopSim, scenario_config

    sim_map = ClosedLoopSim(scenario_config("orchard-rows")).ground_truth_map()
    sim_cm = costmap_from_grid(sim_map)
    x0, y0 = sim_map.origin_xy
    h, w = sim_map.shape
    start = (x0 + 3.5, y0 + 3.5)
    goal = (x0 + w * sim_map.resolution_m - 3.5, y0 + h * sim_map.resolution_m - 3.5)
    compare(f"sim orchard-rows {h}x{w}", sim_cm, start, goal)
    orchard_suite()
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: wall times below are also given as CPU time)")
    raw = PlannerConfig(cost_penalty=0.0, clearance_margin_m=0.0, shortcut=False, smooth=False)
    full = {}
    for map_label, costmap, start, goal in (("orchard", orchard, (2.0, 2.0), (48.0, 48.0)),
                                            ("open", open_map, (1.0, 1.0), (49.0, 30.0))):
        for label, cfg in (("raw grid search", raw), ("full default plan", PlannerConfig())):
            for name in ["astar", "improved-astar"]:
                walls, cpus = [], []
                for _ in range(REPEATS):
                    c0 = time.process_time()
                    p = plan_path(costmap, start, goal, cfg, name)
                    cpus.append(time.process_time() - c0)
                    walls.append(p.time_s)
                full[(map_label, label, name)] = float(np.median(walls))
                print(f"1000x1000 {map_label:7s} corner to corner, {label:17s}, {name:15s}: {np.median(walls):.3f} s wall "
                      f"(max {max(walls):.3f}), {np.median(cpus):.3f} s CPU, {p.nodes_expanded:7d} nodes, "
                      f"{p.length_m:.2f} m (target <= 0.5 s)")
    python = peer_venv()
    for label, costmap, start, goal in (("maze 98x98", small, (1.5, 1.5), (23.0, 23.0)),
                                        ("orchard 1000x1000", orchard, (2.0, 2.0), (48.0, 48.0))):
        peer = peer_astar(python, costmap, start, goal)
        c0 = time.process_time()
        ours = plan_path(costmap, start, goal, raw, "astar")
        ours_cpu = time.process_time() - c0
        print(f"peer python-motion-planning A* ({label}): {peer['time_s']:.3f} s, {peer['nodes']} nodes, "
              f"length {peer['length']:.1f} cells")
        print(f"ours A* ({label}): {ours.time_s:.4f} s ({ours_cpu:.4f} s CPU), {ours.nodes_expanded} nodes, length "
              f"{ours.raw_length_m / costmap.resolution_m:.1f} cells; speed-up {peer['time_s'] / ours.time_s:.0f}x")
    for name in ["astar", "improved-astar"]:
        wall = full[("orchard", "full default plan", name)]
        print(f"ours full default plan ({name}, orchard 1000x1000, median): {wall:.3f} s = "
              f"{wall / peer['time_s']:.2f}x the peer's raw A* time on the same map")


def peer_astar(python: Path, costmap, start_xy, goal_xy) -> dict:
    """python-motion-planning's A* on the costmap's traversable cells (no clearance margin)."""
    with tempfile.TemporaryDirectory() as tmp:
        np.save(Path(tmp) / "grid.npy", ~traversable(costmap, False))
        s = costmap.world_to_grid(np.array(start_xy)).tolist()
        g = costmap.world_to_grid(np.array(goal_xy)).tolist()
        out = subprocess.run([str(python), "-c", PEER, str(Path(tmp) / "grid.npy"), json.dumps(s), json.dumps(g)],
                             capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])

if __name__ == "__main__":
    study() if "--study" in sys.argv[1:] else main()
