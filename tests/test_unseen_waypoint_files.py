"""Waypoint files that are not a YAML mapping: a CSV with an `x,y,yaw` header (the columns of
orchard-plan's path.csv), one with the header alone, an empty file, a bare YAML list of waypoints.
Before, every one said 'expected a non-empty list under 'waypoints'', which names a key the CSV
never had. Now the line says what the file holds instead."""

import pytest

from navigation.errors import MissionError
from navigation.mission import load_mission

EXPECTED = "expected 'waypoints: [{x, y, yaw, dwell_s}]' (YAML)"


@pytest.mark.parametrize("name, text, holds", [
    ("wp.csv", "x,y,yaw\n1.0,2.0,0\n5.0,2.0,0\n", "text, not YAML keys (a CSV?)"),
    ("header.csv", "x,y,yaw\n", "text, not YAML keys (a CSV?)"),
    ("empty.yaml", "", "nothing"),
    ("list.yaml", "- {x: 1.0, y: 2.0}\n- {x: 5.0, y: 2.0}\n", "a bare list (put it under 'waypoints:')"),
    ("number.yaml", "42\n", "a number"),
])
def test_a_file_that_is_not_a_mapping_says_what_it_holds(tmp_path, name, text, holds):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MissionError) as caught:
        load_mission(path)
    assert str(caught.value) == f"{path} holds {holds}: {EXPECTED}"


def test_a_mapping_without_waypoints_keeps_its_line(tmp_path):
    path = tmp_path / "wp.yaml"
    path.write_text("waypoints: []\n")
    with pytest.raises(MissionError) as caught:
        load_mission(path)
    assert str(caught.value) == f"{path}: expected a non-empty list under 'waypoints'"


def test_a_waypoint_file_given_through_a_pipe_is_read(tmp_path):
    """--waypoints <(...) or /dev/stdin: before, 'waypoint file not found: /dev/fd/63' (not a regular file)."""
    import os
    import threading

    fifo = tmp_path / "wp.fifo"
    os.mkfifo(fifo)
    writer = threading.Thread(target=lambda: fifo.write_text("waypoints:\n  - {x: 1.0, y: 2.0, yaw: 0.5}\n"), daemon=True)
    writer.start()
    mission = load_mission(fifo)
    writer.join(timeout=10)
    assert [(w.x, w.y, w.yaw) for w in mission.waypoints] == [(1.0, 2.0, 0.5)]


def test_a_folder_given_as_the_waypoint_file_is_named_as_such(tmp_path):
    with pytest.raises(MissionError, match=f"^waypoint file {tmp_path} is a folder$"):
        load_mission(tmp_path)
