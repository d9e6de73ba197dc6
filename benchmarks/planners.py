"""The paper's planner comparison: Dijkstra, A* and both readings of the improved A* on a maze grid and
orchard grids (time, length, nodes), the full default plan across 1000 x 1000-cell orchard and open maps
(target 0.5 s), and PyPI python-motion-planning's A* as a peer on the small maze and the 1000 x 1000
orchard (in its own venv ~/.cache/orchard-slam/venvs/pmp, created when missing).

Run: .venv/bin/python benchmarks/planners.py
"""

from __future__ import annotations

import json
import os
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

NAMES = ["dijkstra", "astar", "improved-astar-printed", "improved-astar-text"]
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


def main() -> None:
    c0 = time.perf_counter()
    plan_path(costmap_from_grid(maze_grid(4, seed=0), CostmapConfig(resolution_m=0.25)), (1.5, 1.5), (7.0, 7.0),
              PlannerConfig(clearance_margin_m=0.0))
    print(f"first plan of the process (loads the compiled search kernel, compiles it when not cached): "
          f"{time.perf_counter() - c0:.2f} s")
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
    main()
