"""orchard-navigate --sim with a mission that does not complete (it times out, or the robot gets
stuck) or that collides. Before, the command exited 0 with status 'timeout' / 'stuck' only in the
summary, so `orchard-navigate ... && next` went on. Now the results are written as before, one
line names how the mission ended, and the exit status is 3 (1 stays the refusal of bad input)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from datasets.map_io import save_map
from navigation.experiments import framed
from navigation.synthetic_maps import orchard_grid

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def orchard_map(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("map") / "orchard.yaml"
    save_map(framed(orchard_grid(20, 20)), path)
    return path


def navigate(orchard_map, tmp_path, config_text: str):
    wp = tmp_path / "wp.yaml"
    wp.write_text("start: {x: 2.5, y: 2.0, yaw: 1.5708}\nwaypoints:\n  - {x: 2.5, y: 10.0, yaw: 1.5708}\n")
    config = tmp_path / "config.yaml"
    config.write_text(config_text)
    return subprocess.run([str(BIN / "orchard-navigate"), "--map", str(orchard_map), "--waypoints", str(wp), "--sim",
                           "--localisation", "ground-truth", "--config", str(config), "-o", str(tmp_path / "nav"),
                           "--json"], capture_output=True, text=True, timeout=300)


def test_a_mission_that_times_out_exits_3_with_one_line_and_its_results(orchard_map, tmp_path):
    res = navigate(orchard_map, tmp_path, "mission:\n  max_duration_s: 2.0\n")
    assert res.returncode == 3, res.stderr
    out = tmp_path / "nav"
    assert res.stderr.strip() == (f"orchard-navigate: error: the mission ended 'timeout' (waypoint 0 not reached "
                                  f"within 2 s); its results are in {out}")
    summary = json.loads(res.stdout)
    assert summary["status"] == "timeout" and summary["waypoints_reached"] == 0
    assert json.loads((out / "summary.json").read_text())["status"] == "timeout"
    # driven.csv: every 0.1 s control step of the 2 s from the start pose, the robot heading for the
    # waypoint no faster than the cruise speed (measured 1.14 m); config.yaml: the settings it ran with
    driven = np.loadtxt(out / "driven.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(driven[:, 0], 0.1 * np.arange(20), atol=1e-6)
    np.testing.assert_allclose(driven[0, 1:4], [2.5, 2.0, 1.5708], atol=1e-4)
    assert 0.5 < driven[-1, 2] - 2.0 <= 0.8 * 2.0 and abs(driven[-1, 1] - 2.5) < 0.1
    assert yaml.safe_load((out / "config.yaml").read_text())["mission"]["max_duration_s"] == 2.0


def test_a_completed_mission_still_exits_0_without_a_line(orchard_map, tmp_path):
    res = navigate(orchard_map, tmp_path, "mission:\n  max_duration_s: 120.0\n")
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip() == ""
    assert json.loads(res.stdout)["status"] == "completed"


def test_a_live_mission_that_gets_no_pose_exits_3_with_its_reason(orchard_map, tmp_path):
    # --live as --sim: before, exit 0 with status 'no_pose' in the summary alone.
    from tests.test_live_navigate import free_port

    wp = tmp_path / "wp.yaml"
    wp.write_text("start: {x: 2.5, y: 2.0, yaw: 1.5708}\nwaypoints:\n  - {x: 2.5, y: 10.0, yaw: 1.5708}\n")
    res = subprocess.run([str(BIN / "orchard-navigate"), "--map", str(orchard_map), "--waypoints", str(wp), "--live",
                          "--listen", f"tcp/127.0.0.1:{free_port()}", "--wait-for-pose", "1", "-o", str(tmp_path / "nav"),
                          "--json"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 3, res.stderr
    assert res.stderr.strip().splitlines()[-1] == (
        "orchard-navigate: error: the mission ended 'no_pose' (no pose (amcl_pose and tf map -> odom) within 1 s); "
        f"its results are in {tmp_path / 'nav'}")
    assert json.loads((tmp_path / "nav" / "summary.json").read_text())["status"] == "no_pose"
