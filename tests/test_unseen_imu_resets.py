"""orchard-odometry says so when the smoother restarts on many scans.

A gyro in deg/s on a straight drive (the first 8 s of the orchard-rows bag, before its turn at 10 s)
is beyond the units check, which compares the gyro with the LiDAR only where they turn: the smoother
reset on 75 of 80 scans ('implausible IMU bias'), the run was nearly LiDAR-only (ATE 14.1 -> 33.0 mm
on an 8 s seed 3 bag), and it ended with exit 0 and no warning; the count sat in summary.json alone.
"""

import dataclasses
import json
import re

import numpy as np
from typer.testing import CliRunner

from tests.conftest import copy_sim_bag

RESETS = re.compile(r"orchard-odometry: warning: the smoother reset on (\d+) of (\d+) scans on /points \(the first "
                    r"at \d+\.\d{3} s: implausible IMU bias\): are the rates on /imu in rad/s and its accelerations "
                    r"in m/s\^2\? \(use_imu: false runs LiDAR-only\)")


def in_deg_per_s(topic, record):
    if topic == "/imu":
        record = dataclasses.replace(record, gyro=np.degrees(record.gyro))
    return [(topic, record)]


def _run(bag, out):
    from slam.cli import odometry_app

    result = CliRunner().invoke(odometry_app, [str(bag), "--end", "8", "-o", str(out)])
    return result, json.loads((out / "summary.json").read_text())


def test_a_gyro_in_deg_per_s_on_a_straight_drive_is_warned_of(tmp_path):
    from datasets.sim import cached_run

    bag = copy_sim_bag(cached_run("orchard-rows", 20.0, 0) / "bag", tmp_path / "bag", in_deg_per_s)
    result, summary = _run(bag, tmp_path / "run")
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if RESETS.fullmatch(line)]
    assert len(lines) == 1, result.output
    resets, scans = (int(v) for v in RESETS.fullmatch(lines[0]).groups())
    assert scans == summary["scans"] and resets == summary["resets"] and resets > 0.5 * scans
    assert lines[0][len("orchard-odometry: warning: "):] in summary["warnings"]


def test_the_same_drive_in_rad_per_s_resets_never_and_says_nothing(tmp_path):
    from datasets.sim import cached_run

    result, summary = _run(cached_run("orchard-rows", 20.0, 0) / "bag", tmp_path / "run")
    assert result.exit_code == 0 and summary["resets"] == 0
    assert "smoother reset" not in result.output
