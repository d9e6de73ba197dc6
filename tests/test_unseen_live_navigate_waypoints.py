"""orchard-navigate --live with a waypoint no plan can reach (inside a trunk, outside the map): the
offline command refuses such a mission before the robot moves; the live one subscribed, waited for
a pose and would have driven the waypoints before it, ending in no_path (with --wait-for-pose 1 and
no localiser: status no_pose, exit 0). Now it is refused the same way, before a port is taken."""

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from datasets.map_io import save_map
from navigation.experiments import framed
from navigation.synthetic_maps import orchard_grid

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def orchard_map(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("map") / "orchard.yaml"
    save_map(framed(orchard_grid(20, 20)), path)  # x, y -1..21 m; a trunk at (5, 4)
    return path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("waypoint, line", [
    ("{x: 5.0, y: 4.0}", "waypoint 1: (5.00, 4.00) lies in lethal obstacle and no free cell is within 0.50 m"),
    ("{x: 100.0, y: 2.0}", "waypoint 1: (100.00, 2.00) lies outside the map (x -1.00..21.00 m, y -1.00..21.00 m)"),
])
def test_a_waypoint_no_plan_can_reach_is_refused_before_the_session_opens(orchard_map, tmp_path, waypoint, line):
    wp = tmp_path / "wp.yaml"
    wp.write_text(f"start: {{x: 2.0, y: 2.0, yaw: 0.0}}\nwaypoints:\n  - {{x: 2.5, y: 10.0}}\n  - {waypoint}\n")
    res = subprocess.run([str(BIN / "orchard-navigate"), "--map", str(orchard_map), "--waypoints", str(wp), "--live",
                          "--listen", f"tcp/127.0.0.1:{free_port()}", "--wait-for-pose", "1", "-o", str(tmp_path / "nav")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert res.stderr.strip() == f"orchard-navigate: error: {line}"
    assert not (tmp_path / "nav").exists()
