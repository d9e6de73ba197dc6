"""A yaw written in degrees (orchard-plan --start 1,2,90, a waypoint with yaw: 180). Before, it was
read as radians without a word: 90 rad is 1.33 rad (76 deg) once wrapped, and the plan or the robot
ended facing there. Now a yaw beyond a full turn is refused with its value in radians, exit 1."""

import subprocess

import pytest

from navigation.errors import MissionError
from navigation.mission import parse_waypoints
from test_unseen_navigate_failed_mission import BIN, orchard_map  # noqa: F401 (orchard_map: a fixture)


@pytest.mark.parametrize("option, value, line", [
    ("--start", "2.5,2,90", "start yaw 90 is beyond a full turn (2 pi): yaws are radians (90 deg is 1.5708)"),
    ("--goal", "2.5,10,-180", "goal yaw -180 is beyond a full turn (2 pi): yaws are radians (-180 deg is -3.1416)"),
])
def test_orchard_plan_refuses_a_yaw_in_degrees(orchard_map, tmp_path, option, value, line):
    poses = {"--start": "2.5,2", "--goal": "2.5,10", option: value}
    res = subprocess.run([str(BIN / "orchard-plan"), "--map", str(orchard_map), "--start", poses["--start"],
                          "--goal", poses["--goal"], "-o", str(tmp_path / "plan")], capture_output=True, text=True)
    assert res.returncode == 1
    assert res.stderr.strip() == f"orchard-plan: error: {line}"
    assert not (tmp_path / "plan").exists()


def test_a_waypoint_yaw_in_degrees_is_refused_and_radians_up_to_a_full_turn_still_read():
    with pytest.raises(MissionError, match=r"^wp.yaml: waypoint 1 yaw 180 is beyond a full turn \(2 pi\): yaws are "
                                           r"radians \(180 deg is 3.1416\)$"):
        parse_waypoints({"waypoints": [{"x": 1, "y": 2, "yaw": 0.5}, {"x": 3, "y": 2, "yaw": 180}]}, "wp.yaml")
    waypoints = parse_waypoints({"waypoints": [{"x": 1, "y": 2, "yaw": -6.2831853}, {"x": 3, "y": 2, "yaw": 4.5}]})
    assert [w.yaw for w in waypoints] == [-6.2831853, 4.5]
