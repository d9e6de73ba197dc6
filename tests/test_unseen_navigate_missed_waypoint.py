"""A mission that 'completed' by a lost estimate is a failed mission (exit 3, one line), not a
success. Measured: orchard-navigate --sim --scenario obstacles (seed 5) on the world's ground-truth
map, 3 waypoints around the block: AMCL lost its pose while the robot turned on the spot at the
second waypoint (24, 2) (estimate 29 m off at worst, the filter's own lost flag up for 224 s); it
came back, and the waypoint was taken as reached while the robot stood facing the other way
(179.7 deg off its yaw). Before: status completed, exit 0, no word. The figures below are that
run's summary."""

import pytest

from navigation.cli import MISSION_FAILED, _mission_status, mission_failure

WAYPOINTS = [
    {"x": 24.0, "y": -2.0, "longitudinal_m": -0.0087, "lateral_m": 0.0060, "heading_deg": -0.97},
    {"x": 24.0, "y": 2.0, "longitudinal_m": -0.0422, "lateral_m": -0.0104, "heading_deg": 179.67},
    {"x": -3.0, "y": 2.0, "longitudinal_m": -0.0239, "lateral_m": 0.0190, "heading_deg": 0.40},
]


def summary(waypoints, lost_s=224.2) -> dict:
    return {"status": "completed", "reason": "", "collided": False, "closest_obstacle_m": 0.185,
            "waypoints": waypoints, "localisation_lost_s": lost_s}


def test_a_waypoint_reached_facing_the_other_way_fails_the_mission_in_one_line(tmp_path, capsys):
    assert mission_failure(summary(WAYPOINTS)) == (
        "the mission completed by the robot's estimate, but the robot stopped 0.04 m and 179.7 deg from the "
        "waypoint at (24.00, 2.00); the localisation was lost for 224.2 s")
    assert _mission_status(summary(WAYPOINTS), tmp_path) == MISSION_FAILED
    assert capsys.readouterr().err.strip().endswith(f"; its results are in {tmp_path}")


def test_a_stop_far_from_its_waypoint_fails_it_too():
    far = [dict(WAYPOINTS[0], longitudinal_m=0.61, lateral_m=0.2, heading_deg=3.0)]
    assert mission_failure(summary(far, lost_s=0.0)) == (
        "the mission completed by the robot's estimate, but the robot stopped 0.64 m and 3.0 deg from the "
        "waypoint at (24.00, -2.00)")


@pytest.mark.parametrize("heading_deg, off_m", [(0.4, 0.04), (44.9, 0.0), (0.0, 0.49)])
def test_stops_within_the_bounds_complete(heading_deg, off_m):
    """A mission localised from a map built by odometry stops within 0.1 m and a few degrees."""
    near = [dict(WAYPOINTS[0], longitudinal_m=off_m, lateral_m=0.0, heading_deg=heading_deg)]
    assert mission_failure(summary(near, lost_s=0.0)) is None
