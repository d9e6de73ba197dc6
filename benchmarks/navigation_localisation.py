"""The paper's navigation experiments localised by AMCL (from the scans and the drifting wheel
odometry) next to the same experiments on ground truth plus noise, in one script, with the ratios.

- waypoint stops: 4 waypoints, 5 s dwell, 3 runs (seeds) through an orchard block;
- obstacle avoidance: an unmapped 1 m box in a 4 m corridor at inflation radius 1.0/0.8/0.6/0.4/0.3 m
  (3 trials each, as navigation_sim.py), and a temporary obstacle dropped on the path.

Target (issue 18): with AMCL, stop errors within 2x of those with ground-truth localisation and no
collisions. AMCL runs with surface_upsample=2 (navigation.experiments.map_world_localisation: the
experiments' worlds are map cells seen by a planar laser).
Run: .venv/bin/python benchmarks/navigation_localisation.py [--seeds N]

Measured (3 seeds, 2 cores loaded to 2-3, 719 s): no collisions, every run completed; AMCL
localisation RMSE 0.007-0.011 m (max 0.032 m) against 0.028 m for ground truth + noise; AMCL /
ground-truth stop errors within 2x in all 21 cells (waypoints: lateral 0.46x, longitudinal 0.96x,
heading 0.73x; nearest the limit: the corridor's end at 0.3 m longitudinal 1.95x, at 0.6 m lateral
1.83x). Before DWA braked for the goal itself and arrived at rest, 18 of 21: AMCL's smooth estimate
entered the 3 cm tolerance 1-2 cm short of the goal and the robot stopped there.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from navigation.config import NavigationConfig
from navigation.experiments import corridor_box_trial, map_world_localisation, temporary_obstacle_trial, waypoint_trial

METHODS = ("ground-truth", "amcl")
STOP_KEYS = ("lateral_m", "longitudinal_m", "heading_deg")
RADII_M = (1.0, 0.8, 0.6, 0.4, 0.3)


def config(method: str) -> NavigationConfig:
    return dataclasses.replace(NavigationConfig(), localisation=map_world_localisation(method))


def stop_errors(runs: list[dict]) -> dict:
    """Mean |error| over every stop of every run, per key."""
    return {k: float(np.mean([abs(w[k]) for r in runs for w in r["waypoints"]])) if any(r["waypoints"] for r in runs)
            else float("nan") for k in STOP_KEYS}


def localisation(runs: list[dict]) -> str:
    rmse = np.sqrt(np.mean([r["localisation_rmse_m"] ** 2 for r in runs]))
    worst = max(r["localisation_max_m"] for r in runs)
    yaw = np.sqrt(np.mean([r["localisation_yaw_rmse_deg"] ** 2 for r in runs]))
    return f"localisation RMSE {rmse:.3f} m, max {worst:.3f} m, yaw RMSE {yaw:.2f} deg"


def report(title: str, runs: dict[str, list[dict]]) -> None:
    print(f"\n{title}")
    errors = {m: stop_errors(runs[m]) for m in METHODS}
    for m in METHODS:
        cells = "  ".join(f"{k} {errors[m][k]:.3f}" for k in STOP_KEYS)
        statuses = sorted({r["status"] for r in runs[m]})
        print(f"  {m:12s} stops: {cells}  | collisions {sum(r['collided'] for r in runs[m])}/{len(runs[m])}, "
              f"closest {min(r['closest_obstacle_m'] or np.inf for r in runs[m]):.3f} m, status {statuses}, "
              f"{localisation(runs[m])}")
    ratios = "  ".join(f"{k} {errors['amcl'][k] / errors['ground-truth'][k]:.2f}x" for k in STOP_KEYS)
    print(f"  amcl / ground-truth stop errors: {ratios}   (target <= 2x, no collisions)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="runs (seeds) per experiment")
    args = parser.parse_args()
    seeds = range(args.seeds)
    t0 = time.perf_counter()
    report(f"Waypoint stops (4 waypoints, 5 s dwell, {args.seeds} runs): mean |error| over the stops",
           {m: [waypoint_trial(seed, config(m)) for seed in seeds] for m in METHODS})
    for radius in RADII_M:
        report(f"Obstacle avoidance, inflation {radius:.1f} m ({args.seeds} trials): the stop at the corridor's end",
               {m: [corridor_box_trial(radius, seed=seed, config=config(m)) for seed in seeds] for m in METHODS})
    report(f"Temporary obstacle on the path ({args.seeds} trials)",
           {m: [temporary_obstacle_trial(seed, config(m)) for seed in seeds] for m in METHODS})
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
