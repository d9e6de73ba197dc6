"""Commands of the data layer: `orchard-info`, `orchard-sim` and `orchard-replay`."""

from __future__ import annotations

from datasets.cli_start import quiet_interrupt_while_starting

quiet_interrupt_while_starting()  # before the heavy imports

import logging
from pathlib import Path
from typing import Optional

import typer

from datasets.cli_common import (
    ConfigOpt, DumpConfigOpt, JsonOpt, OutputOpt, VersionOpt, dump_config_and_exit, guarded,
    make_app, print_summary, progress_bar, run_and_exit, write_results,
)
from datasets.errors import ConfigError
from datasets.live_cli import (
    ConnectOpt, DomainOpt, KeyStyleOpt, ListenOpt, NamespaceOpt, ZenohConfigOpt, live_config, refuse_without_live,
)
from datasets.results_folder import results_dir

info_app = make_app("Describe a bag, log or frame folder: topics, rates, LiDAR fields, IMU gravity, static transforms.")
sim_app = make_app("Simulate an orchard run and write a bag with ground truth.")
replay_app = make_app("Publish a bag's messages over Zenoh (ROS 2 CDR) with their original timing scaled by --rate.")


@info_app.command()
@guarded("orchard-info", report_recovery=False)  # its report carries the notes
def info(
    path: Path = typer.Argument(..., help="ROS 1 .bag, ROS 2 bag folder/.db3/.mcap, CARMEN log, KITTI/PCD folder "
                                "or EuRoC sequence folder."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Folder to write summary.json to (default: "
                                          "none, the report is printed)."),
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> None:
    from datasets.info import describe, render

    report = describe(path)
    if output is not None:
        write_results(results_dir("orchard-info", output), report)
    if json_out:
        write_results(None, report, as_json=True)
    else:
        from rich.console import Console

        Console().print(render(report))


@sim_app.command()
@guarded("orchard-sim")
def sim(
    scenario: Optional[str] = typer.Option(None, "--scenario", help="orchard-rows, waypoints, calibration or obstacles (default: the config's, else orchard-rows)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Seconds to simulate (default: the scenario's)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="World and noise seed; the same seed gives the same bag (default: the config's, else 0)."),
    bag_format: Optional[str] = typer.Option(None, "--format", help="ros1 or ros2 (default: the config's, else ros2)."),
    output: Optional[Path] = OutputOpt,
    config: Optional[Path] = ConfigOpt,
    live: bool = typer.Option(False, "--live", help="Run the robot as a live node: publish its sensors over Zenoh at "
                              "real time, drive from cmd_vel (until Ctrl-C, or --duration)."),
    sensor: Optional[str] = typer.Option(None, "--sensor", help="--live: points (PointCloud2, the default) or scan (LaserScan)."),
    listen: Optional[list[str]] = ListenOpt,
    connect: Optional[list[str]] = ConnectOpt,
    zenoh_config: Optional[Path] = ZenohConfigOpt,
    namespace: str = NamespaceOpt,
    key_style: str = KeyStyleOpt,
    domain_id: int = DomainOpt,
    dump_config: bool = DumpConfigOpt,
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> None:
    from datasets.sim import scenario_config, simulate

    if live and bag_format is not None:
        raise ConfigError(f"--live publishes over Zenoh and writes no bag: it takes no --format ({bag_format})")
    if not live:
        refuse_without_live(listen, connect, zenoh_config, namespace, key_style, domain_id,
                            "orchard-sim writes a bag of every sensor and opens no connection", ("--sensor",) if sensor else ())
    cfg = scenario_config(scenario, config_path=config, duration_s=duration, seed=seed, bag_format=bag_format)
    scenario = cfg.scenario
    if dump_config:
        dump_config_and_exit(cfg)
    if live:
        from datasets.sim.live_node import LiveSimConfig, live_command

        node = LiveSimConfig(sensor=sensor or "points", duration_s=duration)
        endpoints = live_config(listen, connect, zenoh_config, namespace, key_style, domain_id)
        summary, out = live_command(cfg, node, endpoints, output)
        write_results(out, summary, cfg, as_json=json_out)
        if not json_out:
            print_summary(f"orchard-sim --live {scenario} -> {out}", summary)
        return
    out = results_dir("orchard-sim", output)
    with progress_bar(f"simulating {scenario}") as update:
        summary = simulate(cfg, out, progress=update)
    write_results(out, summary, cfg, as_json=json_out)
    if not json_out:
        print_summary(f"orchard-sim {scenario} -> {out}", summary)


@replay_app.command()
@guarded("orchard-replay")
def replay(
    bag: Path = typer.Argument(..., help="ROS 1 .bag, ROS 2 bag folder, .db3, .mcap or CARMEN log."),
    rate: float = typer.Option(1.0, "--rate", help="Bag seconds per wall second (2 = twice real time)."),
    topics: Optional[list[str]] = typer.Option(None, "--topics", help="Topic to publish (repeatable; default all)."),
    wait: float = typer.Option(60.0, "--wait", help="Seconds to wait for a subscriber before starting (0: start at once)."),
    start: Optional[float] = typer.Option(None, "--start", help="Seconds from the bag start."),
    end: Optional[float] = typer.Option(None, "--end", help="Seconds from the bag start."),
    listen: Optional[list[str]] = ListenOpt,
    connect: Optional[list[str]] = ConnectOpt,
    zenoh_config: Optional[Path] = ZenohConfigOpt,
    namespace: str = NamespaceOpt,
    key_style: str = KeyStyleOpt,
    domain_id: int = DomainOpt,
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> None:
    from datasets.live import LiveSession
    from datasets.live_signals import stop_on_signals
    from datasets.replay import ReplayConfig, replay_bag

    logging.basicConfig(format="orchard-replay: %(message)s", level=logging.INFO)
    live = live_config(listen, connect, zenoh_config, namespace, key_style, domain_id)
    cfg = ReplayConfig(rate=rate, topics=tuple(topics or ()), wait_for_subscribers_s=wait, start_s=start, end_s=end)
    with stop_on_signals() as stop, LiveSession(live) as session:
        summary = replay_bag(bag, session, cfg, stop=stop)
    write_results(None, summary, as_json=json_out)
    if not json_out:
        print_summary(f"orchard-replay {bag.name}", summary)


def replay_main() -> None:
    replay_app()


def info_main() -> None:
    info_app()


def sim_main() -> None:
    run_and_exit(sim_app)
