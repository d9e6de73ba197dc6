"""Commands of navigation: `orchard-plan` (one global plan on a map) and `orchard-navigate` (a waypoint
mission in closed loop with the simulator)."""

from __future__ import annotations

from datasets.cli_start import quiet_interrupt_while_starting

quiet_interrupt_while_starting()  # before the heavy imports

import math
from pathlib import Path
from typing import Optional

import typer

from datasets.cli_common import (
    ConfigOpt, DumpConfigOpt, JsonOpt, OutputOpt, VersionOpt, dump_config_and_exit, guarded,
    make_app, print_summary, to_json, write_results, write_text_whole,
)
from datasets.live_cli import ConnectOpt, DomainOpt, KeyStyleOpt, ListenOpt, NamespaceOpt, ZenohConfigOpt, live_config
from datasets.results_folder import results_dir

plan_app = make_app("Plan a global path on a map_server map: path.csv, plan.json, plan.png.")
navigate_app = make_app("Drive a waypoint mission on a map in closed loop with the simulator, localised by AMCL; "
                        "or, with --live, a robot over Zenoh (cmd_vel from amcl_pose, odom and scans).")


def parse_pose(text: str, role: str) -> tuple[float, float, float | None]:
    from navigation.errors import NavigationError
    from datasets.transforms import radians_check

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise NavigationError(f"{role} must be X,Y[,YAW] in metres and radians, got '{text}'") from None
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise NavigationError(f"{role} must be X,Y[,YAW] in metres and radians, got '{text}'")
    why = radians_check(values[2], f"{role} yaw") if len(values) == 3 else None
    if why:
        raise NavigationError(why)
    return values[0], values[1], values[2] if len(values) == 3 else None


def _exit_with(fn):
    """A command body that returns a non-zero status exits with it once `guarded` has settled its
    results folder (a failed mission keeps its results and the warnings of a finished run)."""
    import functools

    @functools.wraps(fn)
    def inner(*args, **kwargs):
        code = fn(*args, **kwargs)
        if code:
            raise typer.Exit(code)

    return inner


def mission_failure(summary: dict) -> str | None:
    """How a mission that was driven failed, in words; None when it completed without a collision."""
    if summary["status"] != "completed":
        reason = f" ({summary['reason']})" if summary.get("reason") else ""
        return f"the mission ended '{summary['status']}'{reason}"
    if summary.get("collided"):
        return f"the mission completed but the robot collided (closest obstacle {summary['closest_obstacle_m']:.3f} m)"
    missed = _waypoint_missed(summary.get("waypoints") or [])
    if missed is not None:
        lost_s = summary.get("localisation_lost_s") or 0.0
        lost = f"; the localisation was lost for {lost_s:.1f} s" if lost_s > 0 else ""
        return f"the mission completed by the robot's estimate, but {missed}{lost}"
    return None


# A stop this far from its waypoint (its true pose) was reached only by a wrong estimate: far beyond
# any goal tolerance or localisation error of a mission that went right.
MISSED_WAYPOINT_M, MISSED_WAYPOINT_DEG = 0.5, 45.0


def _waypoint_missed(results: list[dict]) -> str | None:
    """The first stop (its errors from the true pose) `MISSED_WAYPOINT_M` or `MISSED_WAYPOINT_DEG`
    off its waypoint, in words; None when every stop is within them."""
    for r in results:
        off_m = math.hypot(r["longitudinal_m"], r["lateral_m"])
        if off_m > MISSED_WAYPOINT_M or abs(r["heading_deg"]) > MISSED_WAYPOINT_DEG:
            return (f"the robot stopped {off_m:.2f} m and {abs(r['heading_deg']):.1f} deg from the waypoint at "
                    f"({r['x']:.2f}, {r['y']:.2f})")
    return None


MISSION_FAILED = 3  # 1 is bad input refused before driving, 2 the command line's usage


def _config(config_path, planner: Optional[str] = None, localisation: Optional[str] = None):
    import dataclasses

    from datasets.config import from_dict, load_config, to_dict
    from navigation.config import LocalisationConfig, NavigationConfig, PlannerConfig

    cfg = load_config(NavigationConfig, config_path)
    if planner is not None:
        cfg = dataclasses.replace(cfg, planner=from_dict(PlannerConfig, {**to_dict(cfg.planner), "name": planner}))
    if localisation is not None:
        from navigation.config import LOCALISATION_METHODS
        from navigation.errors import NavigationError

        if localisation not in LOCALISATION_METHODS:
            raise NavigationError(f"--localisation must be one of {', '.join(LOCALISATION_METHODS)}, got '{localisation}'")
        cfg = dataclasses.replace(cfg, localisation=from_dict(
            LocalisationConfig, {**to_dict(cfg.localisation), "method": localisation}))
    return cfg


@plan_app.command()
@guarded("orchard-plan")
def plan(
    map_yaml: Path = typer.Option(..., "--map", help="map_server YAML file."),
    start: str = typer.Option(..., "--start", help="X,Y[,YAW] in the map frame (m, rad)."),
    goal: Optional[str] = typer.Option(None, "--goal", help="X,Y[,YAW] in the map frame (m, rad)."),
    rows: bool = typer.Option(False, "--rows", help="Instead of a goal: a coverage route of every lane between "
                              "the map's tree rows (also writes waypoints.yaml for orchard-navigate)."),
    planner: Optional[str] = typer.Option(None, "--planner", help="dijkstra, astar, improved-astar (default), improved-astar-printed, improved-astar-text."),
    output: Optional[Path] = OutputOpt,
    config: Optional[Path] = ConfigOpt,
    dump_config: bool = DumpConfigOpt,
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> None:
    cfg = _config(config, planner)
    if dump_config:
        dump_config_and_exit(cfg)
    from datasets.map_io import load_map
    from navigation.errors import NavigationError
    from navigation.plan_job import run_plan, run_row_plan

    if rows and goal is not None:
        raise NavigationError("--rows plans a route through every lane: it takes no --goal")
    if not rows and goal is None:
        raise NavigationError("give --goal X,Y[,YAW] or --rows (a coverage route of every lane)")
    sx, sy, syaw = parse_pose(start, "start")
    gx, gy, gyaw = parse_pose(goal, "goal") if goal is not None else (None, None, None)
    grid = load_map(map_yaml)
    out = results_dir("orchard-plan", output)
    if rows:
        summary = run_row_plan(grid, (sx, sy), syaw, cfg, out, str(map_yaml))
    else:
        summary = run_plan(grid, (sx, sy), (gx, gy), gyaw, cfg, out, syaw)
    write_text_whole(out / "plan.json", to_json(summary) + "\n")
    write_results(out, summary, cfg, as_json=json_out)
    if not json_out:
        print_summary(f"orchard-plan -> {out}", summary)


@navigate_app.command()
@_exit_with
@guarded("orchard-navigate")
def navigate(
    map_yaml: Path = typer.Option(..., "--map", help="map_server YAML file."),
    waypoints: Path = typer.Option(..., "--waypoints", help="YAML: waypoints: [{x, y, yaw, dwell_s}]."),
    sim: bool = typer.Option(False, "--sim", help="Close the loop with the simulator."),
    scenario: Optional[str] = typer.Option(None, "--scenario", help="Simulator world (orchard-rows, waypoints, obstacles, ...); default: the map itself."),
    map_in_world: Optional[str] = typer.Option(None, "--map-in-world", help="X,Y,YAW: the map frame's pose in the "
                                               "--scenario world (m, rad), for a map in another frame; default: "
                                               "for an orchard-map map of a simulated bag, its run's start "
                                               "(T_map_odom_at_start in the run's world.yaml)."),
    localisation: Optional[str] = typer.Option(None, "--localisation", help="amcl (default: particle filter from the scans and wheel odometry) or ground-truth (the true pose plus noise)."),
    live: bool = typer.Option(False, "--live", help="Drive a robot over Zenoh: amcl_pose/tf, odom, points/scan in, "
                              "cmd_vel out, until the mission ends or Ctrl-C."),
    scan_source: str = typer.Option("auto", "--scan-source", help="--live: points, scan, or auto (the fresher)."),
    wait_for_pose: Optional[float] = typer.Option(None, "--wait-for-pose", help="--live: give up after this many "
                                                  "seconds without a pose (default: wait)."),
    listen: Optional[list[str]] = ListenOpt,
    connect: Optional[list[str]] = ConnectOpt,
    zenoh_config: Optional[Path] = ZenohConfigOpt,
    namespace: str = NamespaceOpt,
    key_style: str = KeyStyleOpt,
    domain_id: int = DomainOpt,
    output: Optional[Path] = OutputOpt,
    config: Optional[Path] = ConfigOpt,
    dump_config: bool = DumpConfigOpt,
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> int:
    cfg = _config(config, localisation=localisation)
    if dump_config:
        dump_config_and_exit(cfg)
    from navigation.errors import NavigationError

    if live:
        from navigation.live_navigate import live_command

        if sim or scenario is not None:
            raise NavigationError("--live drives a robot over Zenoh: it takes no --sim or --scenario")
        if map_in_world is not None:
            raise NavigationError("--live drives a robot over Zenoh: --map-in-world places the map in a --sim world")
        if wait_for_pose is not None and not (math.isfinite(wait_for_pose) and wait_for_pose > 0):
            raise NavigationError(f"--wait-for-pose must be a positive number of seconds, got {wait_for_pose:g}")
        endpoints = live_config(listen, connect, zenoh_config, namespace, key_style, domain_id)
        summary, out = live_command(map_yaml, waypoints, output, cfg, endpoints, scan_source, wait_for_pose)
        write_results(None, summary, as_json=json_out)
        if not json_out:
            print_summary(f"orchard-navigate --live -> {out}", summary)
        return _mission_status(summary, out)
    if not sim:
        raise NavigationError("give --sim (closed loop with the simulator) or --live (a robot over Zenoh)")
    live_only = {"--scan-source": scan_source != "auto", "--wait-for-pose": wait_for_pose is not None,
                 "--listen": bool(listen), "--connect": bool(connect), "--zenoh-config": zenoh_config is not None,
                 "--namespace": namespace != "", "--key-style": key_style != "bridge", "--domain-id": domain_id != 0}
    given = [option for option, is_given in live_only.items() if is_given]
    if given:  # the simulated loop would ignore them without a word
        raise NavigationError(f"{given[0]} is an option of --live (a robot over Zenoh); --sim takes none")
    from datasets.map_io import load_map
    from navigation.mission import load_mission
    from navigation.navigate_job import run_navigation

    grid = load_map(map_yaml)
    mission = load_mission(waypoints)
    placed = _map_in_world(map_yaml, grid.frame, scenario, map_in_world, cfg.localisation.seed)
    out = results_dir("orchard-navigate", output)
    summary = run_navigation(grid, mission, cfg, out, scenario=scenario,
                             map_in_world=None if placed is None else placed[0])
    if placed is not None:
        summary["map_in_world"] = {"pose": [float(v) for v in placed[0]], "from": placed[1]}
    write_results(out, summary, cfg, as_json=json_out)
    if not json_out:
        print_summary(f"orchard-navigate -> {out}", summary)
    if summary.get("stopped_lost_steps"):
        typer.echo(f"orchard-navigate: the robot stood still {summary['stopped_lost_s']:.1f} s "
                   f"({summary['stopped_lost_steps']} control steps) while the localiser was lost", err=True)
    return _mission_status(summary, out)


def _map_in_world(map_yaml: Path, frame: str, scenario: Optional[str], given: Optional[str], seed: int):
    """(the map frame's (x, y, yaw) in the --scenario world, where it comes from) or None: given,
    else for a map not in "map", its simulated run's start from the world.yaml beside the bag its
    orchard-map run read (a run of another scenario or seed is named: that world is not this one)."""
    import numpy as np

    from navigation.errors import NavigationError
    from navigation.world_frame import map_pose_in_world, other_world_settings, run_world_file

    if given is not None:
        if scenario is None:
            raise NavigationError("--map-in-world places the map in the --scenario world: give --scenario too")
        x, y, yaw = parse_pose(given, "--map-in-world")
        return np.array([x, y, yaw or 0.0]), "--map-in-world"
    world_yaml = run_world_file(map_yaml) if scenario is not None and frame != "map" else None
    if world_yaml is None:
        return None
    pose, run = map_pose_in_world(world_yaml)
    if run["scenario"] != scenario or run["seed"] != seed:
        raise NavigationError(
            f"the map was built from a simulated run of the '{run['scenario']}' world, seed {run['seed']} "
            f"({world_yaml}); the loop's world is '{scenario}', seed {seed} (--scenario, localisation.seed in --config)")
    differ = other_world_settings(scenario, seed, run["settings"])
    if differ:
        raise NavigationError(
            f"the map was built from a simulated run of another '{scenario}' block ({world_yaml}): its world settings "
            f"{', '.join(differ[:4])} are not the scenario's (in parentheses), whose world the loop drives")
    typer.echo(f"orchard-navigate: note: the map's '{frame}' frame is placed in the '{scenario}' world at its run's "
               f"start ({pose[0]:.3f}, {pose[1]:.3f}, yaw {pose[2]:.4f}), T_map_odom_at_start of {world_yaml}", err=True)
    return pose, str(world_yaml)


def _mission_status(summary: dict, out) -> int:
    """0 for a mission completed without a collision or stopped by the user (Ctrl-C, --live), else
    MISSION_FAILED with its one line."""
    failure = None if summary["status"] == "interrupted" else mission_failure(summary)
    if failure is None:
        return 0
    typer.echo(f"orchard-navigate: error: {failure}; its results are in {out}", err=True)
    return MISSION_FAILED


def plan_main() -> None:
    plan_app()


def navigate_main() -> None:
    navigate_app()
