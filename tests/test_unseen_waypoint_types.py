"""A waypoint value that YAML reads as text or a boolean (`x: "8"`, `y: yes`): before, float()
turned them into 8.0 and 1.0 and the robot drove there (exit 0); now they are refused as
non-numeric, like `y: a`."""

import pytest

from navigation.errors import MissionError
from navigation.mission import parse_waypoints


@pytest.mark.parametrize("entry", [{"x": "8", "y": 2.0}, {"x": 1.0, "y": True}, {"x": 1.0, "y": 2.0, "yaw": "0.5"},
                                   {"x": 1.0, "y": 2.0, "dwell_s": False}])
def test_text_or_boolean_values_are_non_numeric(entry):
    with pytest.raises(MissionError, match=r"^m: waypoint 0 has a non-numeric value$"):
        parse_waypoints({"waypoints": [entry]}, "m")


def test_integers_and_floats_still_read():
    (w,) = parse_waypoints({"waypoints": [{"x": 8, "y": 2.5, "yaw": 0, "dwell_s": 3}]}, "m")
    assert (w.x, w.y, w.yaw, w.dwell_s) == (8.0, 2.5, 0.0, 3.0)
