"""orchard-navigate --sim with a mission whose start no plan can leave: in the unknown space beyond a
built map's border wall (AMCL accepts unknown cells), or inside a trunk with --localisation
ground-truth (which checks nothing). Before, the simulator ran 10 s of a robot that never moved,
the summary said status 'no_path' and the command exited 0 (the ground-truth one 'collided'). Now
the start is refused before anything drives, as a waypoint no plan can reach already was."""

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
    save_map(framed(orchard_grid(20, 20)), path)  # x, y -1..21 m; the wall at 0 and 20, unknown beyond
    return path


def navigate(orchard_map, tmp_path, start, *options):
    wp = tmp_path / "wp.yaml"
    wp.write_text(f"start: {start}\nwaypoints:\n  - {{x: 2.5, y: 10.0}}\n")
    return subprocess.run([str(BIN / "orchard-navigate"), "--map", str(orchard_map), "--waypoints", str(wp), "--sim",
                           "-o", str(tmp_path / "nav"), *options], capture_output=True, text=True, timeout=300)


def test_a_start_in_unknown_space_beyond_the_wall_is_refused_before_driving(orchard_map, tmp_path):
    res = navigate(orchard_map, tmp_path, "{x: -0.7, y: 10.0, yaw: 0.0}")
    assert res.returncode == 1
    assert res.stderr.strip() == ("orchard-navigate: error: the mission's start (-0.70, 10.00) lies in unknown space "
                                  "and no free cell is within 0.50 m")
    assert not (tmp_path / "nav" / "summary.json").exists()


def test_a_start_inside_a_trunk_with_ground_truth_localisation_is_refused(orchard_map, tmp_path):
    res = navigate(orchard_map, tmp_path, "{x: 5.0, y: 4.0, yaw: 0.0}", "--localisation", "ground-truth")
    assert res.returncode == 1
    assert res.stderr.strip() == "orchard-navigate: error: the mission's start (5.00, 4.00) lies in lethal obstacle (cost 254)"

