"""Commands of the SLAM layer: `orchard-odometry`, `orchard-map` and `orchard-localize`."""

from __future__ import annotations

from datasets.cli_start import collector_off_while_starting, quiet_interrupt_while_starting

quiet_interrupt_while_starting()  # before the heavy imports
collector_off_while_starting()

from pathlib import Path
from typing import Optional

import typer

from datasets.cli_common import (
    ConfigOpt, DumpConfigOpt, JsonOpt, OutputOpt, VersionOpt, dump_config_and_exit, guarded,
    make_app, print_summary, progress_bar, run_and_exit, write_results,
)
from datasets.live_cli import (
    ConnectOpt, DomainOpt, KeyStyleOpt, ListenOpt, NamespaceOpt, ZenohConfigOpt, live_config, refuse_without_live,
)
from datasets.results_folder import results_dir

TBaseLidarOpt = typer.Option(None, "--T-base-lidar", help="x,y,z,qx,qy,qz,qw of the LiDAR in base_link.")
TBaseImuOpt = typer.Option(None, "--T-base-imu", help="x,y,z,qx,qy,qz,qw of the IMU in base_link.")
HeaderStampOpt = typer.Option(None, "--lidar-header-stamp", help="start or end: where a sweep's header stamp lies when "
                              "its point times count up from it, e.g. Ouster's 't' (default: a live recording's log times tell, else start).")

odometry_app = make_app("LiDAR-inertial odometry over a bag: trajectories, biases, diagnostics, map.")
map_app = make_app("Build a 2D occupancy map from a bag or a laser log: odometry (3D LiDAR) or 2D SLAM "
                   "(planar laser + odometry, loop closures), projection, cleanup.")
localize_app = make_app("Localise a recording in a 2D map with a particle filter (AMCL).")


@odometry_app.command()
@guarded("orchard-odometry", started_by_progress=True)
def odometry(
    bag: Path = typer.Argument(..., help="ROS 1 .bag, ROS 2 bag folder, .db3 or .mcap, or a KITTI/PCD frame folder "
                                         "(its poses, when present, are the ground truth)."),
    output: Optional[Path] = OutputOpt,
    lidar_topic: Optional[str] = typer.Option(None, "--lidar-topic", help="PointCloud2 topic (auto when one)."),
    imu_topic: Optional[str] = typer.Option(None, "--imu-topic", help="Imu topic (auto when one)."),
    odom_topic: Optional[str] = typer.Option(None, "--odom-topic", help="Wheel odometry topic (auto when one)."),
    config: Optional[Path] = ConfigOpt,
    ground_truth: Optional[Path] = typer.Option(None, "--ground-truth", help="TUM file of the base frame for ATE/RPE."),
    T_base_lidar: Optional[str] = TBaseLidarOpt,
    T_base_imu: Optional[str] = TBaseImuOpt,
    calibration: Optional[Path] = typer.Option(None, "--calibration", help="calibration.yaml of orchard-calibrate: T_lidar_imu and the IMU time offset (over /tf_static)."),
    start: Optional[float] = typer.Option(None, "--start", help="Seconds from the bag start."),
    end: Optional[float] = typer.Option(None, "--end", help="Seconds from the bag start."),
    lidar_header_stamp: Optional[str] = HeaderStampOpt,
    dump_config: bool = DumpConfigOpt,
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> None:
    from datasets.config import load_config
    from slam.config import OdometryConfig
    from slam.pipeline import run_odometry

    cfg = load_config(OdometryConfig, config)
    _header_stamp_option(cfg, lidar_header_stamp)
    if dump_config:
        dump_config_and_exit(cfg)
    from contextlib import nullcontext

    from datasets.kitti import frames_as_bag, is_frame_folder
    from datasets.sweep_stamps import header_stamps_at

    out = results_dir("orchard-odometry", output)
    source = frames_as_bag(bag) if is_frame_folder(bag) else nullcontext((bag, None))
    with (header_stamps_at(cfg.lidar_header_stamp), source as (bag_path, reference),
          progress_bar(f"odometry {bag.name}") as update):
        result = run_odometry(bag_path, out, cfg, lidar_topic, imu_topic, odom_topic, ground_truth or reference,
                              T_base_lidar, T_base_imu, start, end, progress=update, calibration=calibration)
    for line in result.warnings:
        typer.echo(f"orchard-odometry: warning: {line}", err=True)
    write_results(out, result.summary, cfg, as_json=json_out)
    if not json_out:
        print_summary(f"orchard-odometry {bag.name} -> {out}", result.summary)


@map_app.command()
@guarded("orchard-map", started_by_progress=True)
def build(
    sources: list[Path] = typer.Argument(..., help="Bag (3D LiDAR or LaserScan), KITTI/PCD frame folder or CARMEN log; several 3D bags "
                                         "of one site: one graph, one map."),
    output: Optional[Path] = OutputOpt,
    config: Optional[Path] = ConfigOpt,
    poses: Optional[Path] = typer.Option(None, "--poses", help="TUM file (base frame) or corrected CARMEN log: no odometry or SLAM runs "
                                         "(without it a planar-laser input is mapped by 2D SLAM)."),
    lidar_topic: Optional[str] = typer.Option(None, "--lidar-topic", help="PointCloud2 topic (auto when one)."),
    scan_topic: Optional[str] = typer.Option(None, "--scan-topic", help="LaserScan topic (auto when one)."),
    imu_topic: Optional[str] = typer.Option(None, "--imu-topic", help="Imu topic (auto when one)."),
    odom_topic: Optional[str] = typer.Option(None, "--odom-topic", help="Wheel odometry topic (auto when one)."),
    ground_truth: Optional[list[Path]] = typer.Option(None, "--ground-truth", help="TUM file of the base frame: the "
                                                      "odometry reports ATE/RPE (once per bag with several)."),
    loop_closure: Optional[bool] = typer.Option(None, "--loop-closure/--no-loop-closure", help="Loop closure after "
                                                "the odometry (default: on for 3D runs of 40 m or more, and for several bags)."),
    prior_map: Optional[Path] = typer.Option(None, "--prior-map", help="Results folder of an earlier orchard-map run: "
                                             "its bag joins the graph as the first session."),
    T_base_lidar: Optional[str] = TBaseLidarOpt,
    T_base_imu: Optional[str] = TBaseImuOpt,
    lidar_header_stamp: Optional[str] = HeaderStampOpt,
    dump_config: bool = DumpConfigOpt,
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> None:
    from datasets.config import load_config
    from slam.map_pipeline import MapPipelineConfig, build_map

    cfg = load_config(MapPipelineConfig, config)
    _header_stamp_option(cfg.odometry, lidar_header_stamp)
    cfg.odometry.T_base_lidar, cfg.odometry.T_base_imu = _extrinsic_options(
        T_base_lidar, T_base_imu, cfg.odometry.T_base_lidar, cfg.odometry.T_base_imu)
    if loop_closure is not None:
        cfg.loop_closure.enabled = loop_closure
        cfg.loop_closure.min_run_length_m = 0.0 if loop_closure else cfg.loop_closure.min_run_length_m
        cfg.slam2d.loop_closure = loop_closure  # a planar-laser input: the loop closures of its 2D SLAM
    if dump_config:
        dump_config_and_exit(cfg)
    _refuse_grid_beyond_memory(cfg.mapping.grid)
    sources = list(sources)
    if prior_map is not None:
        from slam.map_sessions import prior_map_bag

        sources.insert(0, prior_map_bag(prior_map))
    ground_truth = list(ground_truth or [])
    out = results_dir("orchard-map", output)
    name = " + ".join(s.name for s in sources)
    from datasets.sweep_stamps import header_stamps_at

    with header_stamps_at(cfg.odometry.lidar_header_stamp), progress_bar(f"mapping {name}") as update:
        if len(sources) > 1:
            from slam.map_sessions import build_session_map

            if prior_map is not None and ground_truth:
                ground_truth.insert(0, None)
            summary = build_session_map(sources, out, cfg, progress=update, lidar_topic=lidar_topic,
                                        ground_truths=ground_truth, imu_topic=imu_topic, odom_topic=odom_topic)
        else:
            summary = build_map(sources[0], out, cfg, poses=poses, progress=update, lidar_topic=lidar_topic,
                                scan_topic=scan_topic, ground_truth=ground_truth[0] if ground_truth else None,
                                imu_topic=imu_topic, odom_topic=odom_topic)
    for line in summary.get("warnings", []):
        typer.echo(f"orchard-map: warning: {line}", err=True)
    if json_out:
        write_results(None, summary, as_json=True)
    else:
        print_summary(f"orchard-map {name} -> {out}", summary)
        if "odometry" in summary:
            print_summary("odometry", summary["odometry"])
        if "loop_closure" in summary:
            print_summary("loop closure", {k: v for k, v in summary["loop_closure"].items() if not isinstance(v, list)})
        if "slam2d" in summary:
            print_summary("2D SLAM", summary["slam2d"])


@localize_app.command()
@guarded("orchard-localize")
def localize(
    source: Optional[Path] = typer.Argument(None, help="ROS 1 .bag, ROS 2 bag folder, .db3, .mcap or CARMEN log "
                                            "(none with --live)."),
    map_path: Path = typer.Option(..., "--map", help="map_server YAML of the map to localise in."),
    output: Optional[Path] = OutputOpt,
    initial_pose: Optional[str] = typer.Option(None, "--initial-pose", help="x,y,yaw in the map frame (m, rad); "
                                               "without it the filter localises globally."),
    ground_truth: Optional[Path] = typer.Option(None, "--ground-truth", help="TUM file of base_link in the map frame "
                                                "(or the corrected CARMEN log): RMSE and max error."),
    odometry: str = typer.Option("wheel", "--odometry", help="wheel, lio, or a TUM file of base_link in odom."),
    lidar_topic: Optional[str] = typer.Option(None, "--lidar-topic", help="PointCloud2 topic, sliced (auto when one)."),
    scan_topic: Optional[str] = typer.Option(None, "--scan-topic", help="LaserScan topic instead of a PointCloud2."),
    odom_topic: Optional[str] = typer.Option(None, "--odom-topic", help="nav_msgs/Odometry topic (auto when one)."),
    imu_topic: Optional[str] = typer.Option(None, "--imu-topic", help="Imu topic that levels the sweeps (auto when "
                                            "one; --live: imu)."),
    T_base_lidar: Optional[str] = TBaseLidarOpt,
    T_base_imu: Optional[str] = typer.Option(None, "--T-base-imu", help="x,y,z,qx,qy,qz,qw of the IMU in base_link "
                                             "(levels the sweeps; --odometry lio)."),
    lidar_header_stamp: Optional[str] = HeaderStampOpt,
    config: Optional[Path] = ConfigOpt,
    start: Optional[float] = typer.Option(None, "--start", help="Seconds from the first scan."),
    end: Optional[float] = typer.Option(None, "--end", help="Seconds from the first scan."),
    live: bool = typer.Option(False, "--live", help="Localise live over Zenoh (points/scan, odom, tf_static, "
                              "initialpose in; amcl_pose, tf, particle_cloud out) until Ctrl-C or SIGTERM."),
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
    from datasets.config import load_config
    from slam.amcl_alternatives import relocalised_message
    from slam.config import LocalizeConfig
    from slam.live_stats import localisation_warning
    from slam.localize_pipeline import run_localization

    cfg = load_config(LocalizeConfig, config)
    cfg.lio.T_base_lidar, cfg.lio.T_base_imu = _extrinsic_options(T_base_lidar, T_base_imu, cfg.lio.T_base_lidar,
                                                                  cfg.lio.T_base_imu)
    cfg.T_base_lidar = T_base_lidar or cfg.T_base_lidar  # the slice of the sweep, and the LiDAR odometry
    _header_stamp_option(cfg.lio, lidar_header_stamp)  # the sliced sweeps, and the LiDAR odometry's
    if dump_config:
        dump_config_and_exit(cfg)
    if live:
        from slam.live_localize import live_command

        endpoints = live_config(listen, connect, zenoh_config, namespace, key_style, domain_id)
        summary, out = live_command(source, map_path, output, cfg, endpoints, initial_pose, ground_truth,
                                    lidar_topic, scan_topic, odom_topic,
                                    {"--odometry": None if odometry == "wheel" else odometry, "--start": start, "--end": end},
                                    imu_topic=imu_topic)
        write_results(None, summary, as_json=json_out)
        if not json_out:
            print_summary(f"orchard-localize --live -> {out}", summary)
        return  # `localize_main` skips the interpreter's teardown once `guarded` has settled the folder
    refuse_without_live(listen, connect, zenoh_config, namespace, key_style, domain_id,
                        "orchard-localize reads SOURCE and opens no connection")
    if source is None:
        from slam.errors import SlamError

        raise SlamError("SOURCE is missing: give a bag or CARMEN log, or --live")
    out = results_dir("orchard-localize", output)
    from datasets.sweep_stamps import header_stamps_at

    with header_stamps_at(cfg.lio.lidar_header_stamp), progress_bar(f"localising {source.name}") as update:
        summary = run_localization(map_path, source, out, cfg, initial_pose=initial_pose, ground_truth=ground_truth,
                                   odometry=odometry, lidar_topic=lidar_topic, scan_topic=scan_topic,
                                   odom_topic=odom_topic, progress=update, start_s=start, end_s=end,
                                   imu_topic=imu_topic)
    if summary.get("scans") and not summary.get("updates"):
        which, poses = (("the one scan gave the filter no", "pose is") if summary["scans"] == 1 else
                        (f"none of the {summary['scans']} scans gave the filter a", "poses are"))
        typer.echo(f"orchard-localize: warning: {which} measurement (no beam with a usable range, or no motion): "
                   f"the {poses} the odometry's alone", err=True)
    elif lost := localisation_warning(summary):
        typer.echo(f"orchard-localize: warning: {lost}", err=True)
    for relocalised in summary.get("relocalised", []):
        typer.echo(f"orchard-localize: warning: {relocalised_message(relocalised)}", err=True)
    if json_out:
        write_results(None, summary, as_json=True)
    else:
        print_summary(f"orchard-localize {source.name} -> {out}", summary)


def _extrinsic_options(T_base_lidar: str | None, T_base_imu: str | None, configured_lidar: str | None,
                       configured_imu: str | None) -> tuple[str | None, str | None]:
    """The options over the config's extrinsics, each checked now (a bad one fails before any work)."""
    from datasets.transforms import parse_pose

    for text, what in ((T_base_lidar, "T_base_lidar"), (T_base_imu, "T_base_imu")):
        if text is not None:
            parse_pose(text, what)
    return T_base_lidar or configured_lidar, T_base_imu or configured_imu


def _header_stamp_option(cfg, option: str | None) -> None:
    """--lidar-header-stamp over the config's lidar_header_stamp."""
    from datasets.errors import ConfigError

    if option is not None:
        if option not in ("start", "end"):
            raise ConfigError(f"--lidar-header-stamp must be start or end, got '{option}'")
        cfg.lidar_header_stamp = option


def _refuse_grid_beyond_memory(grid) -> None:
    """A grid resolution too fine for this machine's memory fails before any work, not with the run
    killed once the odometry is done: the square of cells one scan reaches (max_range_m about the
    sensor) must fit with its cells' bytes. The grid is stored in tiles allocated where rays land,
    so its growth costs no margin and no copy."""
    import math

    from datasets.errors import ConfigError
    from datasets.memory import available_bytes, finest_fitting_m
    from mapping.grid import LogOddsGrid

    res = grid.resolution_m
    cell_bytes = LogOddsGrid(grid).cell_bytes
    side_m = 2 * grid.max_range_m
    cells = math.ceil(side_m / res) + 1
    need, available = cells**2 * cell_bytes, available_bytes()
    if need <= available:
        return
    finest = finest_fitting_m(side_m, cell_bytes, available)
    raise ConfigError(
        f"mapping.grid.resolution_m {res:g} makes the {side_m:g} x {side_m:g} m one scan may reach (max_range_m "
        f"{grid.max_range_m:g} about the sensor) {cells} x {cells} cells, {need / 1e9:.1f} GB ({cell_bytes} bytes "
        f"a cell); {available / 1e9:.1f} GB of memory is available: use {finest:.2g} m or coarser, or a shorter "
        f"max_range_m")


def odometry_main() -> None:
    run_and_exit(odometry_app)


def map_main() -> None:
    run_and_exit(map_app)


def localize_main() -> None:
    run_and_exit(localize_app)


posegraph_app = make_app("Optimise a pose graph (g2o 2D/3D, TORO 2D): optimized.g2o, objective, picture.")


@posegraph_app.command()
@guarded("orchard-posegraph")
def posegraph(
    graph_file: Path = typer.Argument(..., help="g2o (EDGE_SE2 / EDGE_SE3:QUAT) or TORO 2D (EDGE2) file."),
    output: Optional[Path] = OutputOpt,
    config: Optional[Path] = ConfigOpt,
    init: Optional[str] = typer.Option(None, "--init", help="chordal (default), shonan, odometry or file."),
    isotropic: Optional[bool] = typer.Option(None, "--isotropic/--full-information",
                                             help="Optimise SE-Sync's isotropic problem (to compare with its published optima)."),
    robust: Optional[str] = typer.Option(None, "--robust", help="none (default), gnc (wrong loop edges expected), gnc-gtsam, huber or cauchy."),
    dump_config: bool = DumpConfigOpt,
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> None:
    import dataclasses

    from datasets.config import load_config
    from datasets.errors import ConfigError
    from slam.posegraph import PoseGraphConfig
    from slam.posegraph_pipeline import run_posegraph

    cfg = load_config(PoseGraphConfig, config)
    overrides = {k: v for k, v in {"initialisation": init, "isotropic": isotropic, "robust": robust}.items() if v is not None}
    try:
        cfg = dataclasses.replace(cfg, **overrides)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if dump_config:
        dump_config_and_exit(cfg)
    out = results_dir("orchard-posegraph", output)
    summary = run_posegraph(graph_file, out, cfg)
    write_results(out, summary, cfg, as_json=json_out)
    if not json_out:
        print_summary(f"orchard-posegraph {graph_file.name} -> {out}", summary)


def posegraph_main() -> None:
    posegraph_app()
