"""`orchard-calibrate`: the IMU's extrinsic and clock offset against the LiDAR (or a given trajectory)."""

from __future__ import annotations

from datasets.cli_start import quiet_interrupt_while_starting

quiet_interrupt_while_starting()  # before the heavy imports

import os

# Before numpy loads OpenBLAS: the estimation's least squares are tall and thin (thousands of rows,
# 7-11 columns), where OpenBLAS's threads only add CPU (a 9000 x 9 lstsq: 24 against 2.5 ms; the
# 5-minute estimation 7.8 -> 5.6 s, the same numbers). The odometry's segments inherit it (their
# poses are the same too). A user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path
from typing import Optional

import typer

from datasets.cli_common import (
    ConfigOpt, DumpConfigOpt, JsonOpt, OutputOpt, VersionOpt, dump_config_and_exit, guarded,
    make_app, print_summary, progress_bar, write_results,
)
from datasets.results_folder import results_dir
from slam.cli import HeaderStampOpt, _header_stamp_option

calibrate_app = make_app("LiDAR-IMU extrinsic and time offset from an ordinary recording, with what the motion "
                         "could and could not determine.")


@calibrate_app.command()
@guarded("orchard-calibrate")
def calibrate(
    bag: Optional[Path] = typer.Argument(None, help="ROS 1 .bag, ROS 2 bag folder, .db3/.mcap, or a EuRoC sequence folder (with --trajectory)."),
    output: Optional[Path] = OutputOpt,
    lidar_topic: Optional[str] = typer.Option(None, "--lidar-topic", help="PointCloud2 topic (auto when one)."),
    imu_topic: Optional[str] = typer.Option(None, "--imu-topic", help="Imu topic (auto when one)."),
    trajectory: Optional[Path] = typer.Option(None, "--trajectory", help="TUM poses of the other sensor instead of LiDAR odometry."),
    initial_guess: Optional[str] = typer.Option(None, "--initial-guess", help="x,y,z,qx,qy,qz,qw of the IMU in the LiDAR frame (the prior)."),
    base_frame: Optional[str] = typer.Option(None, "--base-frame", help="Robot frame for T_base_imu (default base_link when in /tf_static)."),
    lidar_header_stamp: Optional[str] = HeaderStampOpt,
    config: Optional[Path] = ConfigOpt,
    dump_config: bool = DumpConfigOpt,
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> None:
    from calibration.config import CalibrationConfig
    from calibration.pipeline import calibrate as run
    from datasets.config import load_config

    cfg = load_config(CalibrationConfig, config)
    _header_stamp_option(cfg.odometry, lidar_header_stamp)  # the LiDAR odometry's sweeps
    if dump_config:
        dump_config_and_exit(cfg)
    from calibration.errors import CalibrationError

    if bag is None:
        raise CalibrationError("give a recording: orchard-calibrate BAG [-o DIR] ...")
    for option, value in (("--lidar-topic", lidar_topic), ("--lidar-header-stamp", lidar_header_stamp)):
        if trajectory is not None and value is not None:  # it would be ignored without a word
            raise CalibrationError(f"--trajectory gives the poses, so no LiDAR odometry runs: it takes no {option} ({value})")
    out = results_dir("orchard-calibrate", output)
    from datasets.sweep_stamps import header_stamps_at

    with header_stamps_at(cfg.odometry.lidar_header_stamp), progress_bar(f"calibrating {bag.name}") as update:
        result = run(bag, out, cfg, lidar_topic, imu_topic, trajectory, initial_guess, base_frame, progress=update)
    write_results(out, result.summary, cfg, as_json=json_out)
    if not json_out:
        print_summary(f"orchard-calibrate {bag.name} -> {out}", result.summary)
        for key, value in result.summary["sigma"].items():
            typer.echo(f"sigma {key}: {value}")
        for key, reason in result.summary["unobservable"].items():
            typer.echo(f"unobservable {key}: {reason}; kept the prior ({result.summary['prior_source']})")
        if result.summary["motion_checklist"]:
            typer.echo("the recording is not enough for everything; to excite what is missing, drive:")
            for line in result.summary["motion_checklist"]:
                typer.echo(f"  - {line}")


def calibrate_main() -> None:
    calibrate_app()
