"""The paper's navigation experiments in the simulator, its tables printed next to ours, and the DWA
control-step time.

- waypoint stops: 4 waypoints, 5 s dwell, 3 repetitions (seeds) through an orchard block;
- obstacle avoidance: inflation radius 1.0/0.8/0.6/0.4/0.3 m, 3 trials each, plus the case where
  the gaps are narrower than the robot (it must stop and report no path); the footprint clearance
  along the whole drive (minimum, 5th percentile, where the minimum happened; rounded to the 5 cm
  cells, and exact: the footprint polygon to the cells' squares);
- the same in an orchard lane: an unmapped 0.5 m crate in the middle of a lane (1.5 m either side);
- a temporary obstacle dropped on the global path;
- DWA: one control step with 420 (v, omega) samples x 20 rollout steps on a 10 m local costmap
  (`--dwa-step`: only that, and the CPU time of its parts).

Targets (issue 16): clearance >= 0.30 m at inflation 1.0 m, >= 0.20 m at 0.6 m, never below 0.10 m
where the gap allows 0.30 m, growing with the radius; the temporary obstacle passed at >= 0.25 m;
no collisions; DWA step median <= 10 ms.

Localised by AMCL on the obstacles' surfaces (navigation.experiments.map_world_localisation: the worlds
are map cells seen by a planar laser); `--localisation ground-truth` uses the true pose plus noise (the
local planner's own figures).

Run: .venv/bin/python benchmarks/navigation_sim.py [--seeds N] [--localisation amcl|ground-truth] [--dwa-step]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig, DwaConfig, FootprintConfig, NavigationConfig
from navigation.costmaps import LayeredCostmap
from navigation.dwa import Dwa
from navigation.experiments import (corridor_box_trial, map_world_localisation, orchard_lane_trial,
                                    temporary_obstacle_trial, waypoint_trial)

PAPER_STOPS = {"lateral_m": [0.097, 0.241, 0.273, 0.040], "longitudinal_m": [0.253, 0.310, 0.526, 0.040],
               "heading_deg": [2.1, 3.5, 4.2, 1.8]}
PAPER_OBSTACLES = {1.0: ("yes", "no", 1.284), 0.8: ("no", "no", 0.826), 0.6: ("no", "no", 0.643),
                   0.4: ("no", "no", 0.375), 0.3: ("no", "yes", 0.0)}


def waypoint_table(seeds: int, config: NavigationConfig) -> None:
    runs = [waypoint_trial(seed, config) for seed in range(seeds)]
    print(f"\nWaypoint stops (4 waypoints, 5 s dwell, {seeds} runs): |error| per waypoint, paper | ours")
    for key in ("lateral_m", "longitudinal_m", "heading_deg"):
        ours = np.array([[abs(w[key]) for w in r["waypoints"]] + [np.nan] * (4 - len(r["waypoints"])) for r in runs])
        per_wp = np.nanmean(ours, axis=0)
        paper = PAPER_STOPS[key]
        cells = "  ".join(f"WP{i + 1} {p:.3f}|{o:.3f}" for i, (p, o) in enumerate(zip(paper, per_wp)))
        print(f"  {key:15s} {cells}  mean {np.mean(paper):.3f}|{np.nanmean(ours):.3f}  std {np.std(paper, ddof=1):.3f}|{np.nanstd(ours):.3f}")
    for name, paper in (("mean_cruise_speed_mps", 0.74), ("braking_time_s", 0.46), ("startup_time_s", 0.64)):
        values = [r[name] for r in runs if r[name] is not None]
        print(f"  {name:22s} paper {paper:.2f} | ours {np.mean(values):.2f}")
    print("  status per run:", [r["status"] for r in runs], " collisions:", sum(r["collided"] for r in runs))


def clearance_cells(runs: list[dict]) -> str:
    worst = min(runs, key=lambda r: r["clearance_min_m"])
    where = worst["clearance_min_xy"]
    exact = min(r["exact_clearance_min_m"] for r in runs)
    return (f"min {worst['clearance_min_m']:.3f} m at ({where[0]:.2f}, {where[1]:.2f}), "
            f"p5 {min(r['clearance_p5_m'] for r in runs):.3f} m; exact (footprint polygon to the cells' squares) "
            f"min {exact:.3f} m, per trial {[round(r['exact_clearance_min_m'], 3) for r in runs]}")


def obstacle_table(seeds: int, config: NavigationConfig) -> None:
    print(f"\nObstacle avoidance (unmapped 1 m box, 1.5 m each side; {seeds} trials): paper | ours")
    print("  inflation  confusion      collision      closest (m)      footprint clearance along the drive (worst trial)")
    for radius, (p_conf, p_coll, p_close) in PAPER_OBSTACLES.items():
        runs = [corridor_box_trial(radius, seed=seed, config=config) for seed in range(seeds)]
        conf = "yes" if any(r["status"] != "completed" for r in runs) else "no"
        coll = "yes" if any(r["collided"] for r in runs) else "no"
        close = min(r["closest_obstacle_m"] for r in runs)
        times = np.mean([r["duration_s"] for r in runs])
        print(f"  {radius:4.1f} m     {p_conf:3s} | {conf:3s}      {p_coll:3s} | {coll:3s}      {p_close:.3f} | {close:.3f}"
              f"    {clearance_cells(runs)}  ({times:.1f} s to the goal, {[r['status'] for r in runs]})")
    closed = corridor_box_trial(0.6, gap_m=0.7, config=config)
    print(f"  gaps 0.7 m (narrower than the robot): status {closed['status']}, driven {closed['driven_length_m']:.2f} m, "
          f"collided {closed['collided']}: {closed['reason']}")


def orchard_lane_table(seeds: int, config: NavigationConfig) -> None:
    print(f"\nOrchard lane (unmapped 0.5 m crate mid-lane, 1.5 m to the trunks each side; {seeds} trials)")
    for radius in (1.0, 0.6, 0.3):
        runs = [orchard_lane_trial(radius, seed=seed, config=config) for seed in range(seeds)]
        print(f"  inflation {radius:.1f} m: {clearance_cells(runs)}, collisions {sum(r['collided'] for r in runs)}, "
              f"{[r['status'] for r in runs]}, lateral stop error {np.mean([r['lateral_m_mean'] for r in runs]):.3f} m")


def temporary_obstacle(seeds: int, config: NavigationConfig) -> None:
    runs = [temporary_obstacle_trial(seed, config) for seed in range(seeds)]
    print(f"\nTemporary obstacle on the path ({seeds} trials): {clearance_cells(runs)}, "
          f"statuses {[r['status'] for r in runs]}, replans {[r['replans'] for r in runs]}, "
          f"collisions {sum(r['collided'] for r in runs)}")


def dwa_step_setup():
    """The control step timed here: a 10 m local costmap with a box 1.5 m ahead, the robot at 0.5 m/s
    on a straight path to a goal 8 m on."""
    data = np.zeros((400, 400), np.int8)
    data[180:220, 230:250] = 100
    layered = LayeredCostmap(OccupancyGrid(data, 0.05), CostmapConfig(), FootprintConfig())
    local = layered.local_costmap((10.0, 10.0))
    path = np.column_stack([np.linspace(8, 18, 101), np.full(101, 10.0)])
    return Dwa(DwaConfig(), FootprintConfig()), np.array([10.0, 10.0, 0.05]), (0.5, 0.0), local, path, (18.0, 10.0, 0.0)


def median_cpu_ms(call, repeats: int = 5, calls: int = 50) -> float:
    """Median process time (ms) of `call` over repeats x calls calls."""
    cpu = []
    for _ in range(repeats * calls):
        c0 = time.process_time()
        call()
        cpu.append(time.process_time() - c0)
    return 1e3 * float(np.median(cpu))


def dwa_step_time() -> None:
    """Dwa.command after 10 warm-up calls, 5 x 50 steps from a reset planner: median CPU time."""
    dwa, pose, vel, local, path, goal = dwa_step_setup()
    for _ in range(10):
        dwa.command(pose, vel, local, path, goal)
    wall, cpu = [], []
    for _ in range(5 * 50):
        dwa.reset()
        t0, c0 = time.perf_counter(), time.process_time()
        cmd = dwa.command(pose, vel, local, path, goal)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    n = DwaConfig().v_samples * DwaConfig().omega_samples
    print(f"\nDWA control step: {n} samples x {len(dwa.steps_s)} steps x {dwa.outline_body.shape[0]} footprint points: "
          f"median {1e3 * np.median(cpu):.2f} ms CPU (p90 {1e3 * np.percentile(cpu, 90):.2f}), {1e3 * np.median(wall):.2f} ms wall "
          f"(target <= 10 ms, goal 2 ms; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores); "
          f"command v {cmd.v_mps:.2f} m/s omega {cmd.omega_radps:.2f} rad/s")


def dwa_step_profile() -> None:
    """Median CPU time of each part of the control step, called alone on the step's own inputs."""
    dwa, pose, vel, local, path, goal = dwa_step_setup()
    for _ in range(10):
        dwa.command(pose, vel, local, path, goal)
    dwa.reset()
    target = dwa.local_target(pose, path, local)
    samples, traj, step_clearance = dwa.rollouts(pose, vel, DwaConfig().max_speed_mps, local)
    ok = dwa.admissible(step_clearance, pose, local, samples[:, 0])
    clear = 1.0 - dwa.curve_cost(pose, samples, local)

    def guide_node():
        dwa.reset()
        dwa.local_target(pose, path, local)

    parts = {"whole step": lambda: (dwa.reset(), dwa.command(pose, vel, local, path, goal)),
             "guide node (lookahead, slide, line of sight)": guide_node,
             "  of it the passage lookahead": lambda: dwa.lookahead_m(pose[:2], path, local),
             "rollouts and their footprint look-up": lambda: dwa.rollouts(pose, vel, DwaConfig().max_speed_mps, local),
             "admissible set": lambda: dwa.admissible(step_clearance, pose, local, samples[:, 0]),
             "curve cost": lambda: dwa.curve_cost(pose, samples, local),
             "scoring": lambda: dwa._choose(samples, traj, clear, target, DwaConfig().max_speed_mps, ok, dwa.leave_rad),
             "footprint clearance at the pose": lambda: dwa.pose_clearance_m(pose, local)}
    print(f"\nDWA control step per part, median CPU ms (load average {os.getloadavg()[0]:.1f}):")
    for name, call in parts.items():
        print(f"  {name:46s} {median_cpu_ms(call):.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="trials per experiment (default 3)")
    parser.add_argument("--localisation", choices=("amcl", "ground-truth"), default="amcl",
                        help="how the robot localises (default amcl)")
    parser.add_argument("--dwa-step", action="store_true", help="only the DWA control step's time and its parts")
    args = parser.parse_args()
    if args.dwa_step:
        dwa_step_time()
        dwa_step_profile()
        return
    config = NavigationConfig(localisation=map_world_localisation(args.localisation))
    print(f"localisation: {args.localisation}")
    dwa_step_time()
    temporary_obstacle(args.seeds, config)
    obstacle_table(args.seeds, config)
    orchard_lane_table(args.seeds, config)
    waypoint_table(args.seeds, config)


if __name__ == "__main__":
    main()
