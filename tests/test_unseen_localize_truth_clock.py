"""orchard-localize --ground-truth on another clock (stamps from 0 against a bag in another epoch):
before, the filter ran, no scan was paired with the truth and the run ended with exit 0 and
'matched: 0', no error figures and no word why. Now it is refused before the filter runs, with
both time spans, as orchard-odometry refuses such a ground truth."""

import json

from typer.testing import CliRunner

from datasets.records import Trajectory
from datasets.trajectory_io import read_tum, write_tum
from slam.cli import localize_app
from tests.test_localize_cli import T0_NS, room_run

runner = CliRunner()


def test_ground_truth_on_another_clock_is_refused_with_both_spans(tmp_path):
    bag, map_yaml, truth = room_run(tmp_path / "room", duration_s=4.0)
    moved = read_tum(truth)
    write_tum(tmp_path / "from_zero.tum", Trajectory(moved.stamps_ns - T0_NS, moved.poses, "map", "base_link"))
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                          "--ground-truth", str(tmp_path / "from_zero.tum"), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    assert result.output.strip() == (
        f"orchard-localize: error: no pose of the ground truth {tmp_path / 'from_zero.tum'} lies within the "
        "recording's time span (ground truth 0.000-3.980 s, odometry 1000.000-1003.980 s: another clock?)")
    assert not (tmp_path / "out" / "trajectory.tum").exists()


def test_ground_truth_on_the_recordings_clock_is_scored(tmp_path):
    bag, map_yaml, truth = room_run(tmp_path / "room", duration_s=4.0)
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                          "--ground-truth", str(truth), "-o", str(tmp_path / "out"), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["matched"] == 20 and summary["position_rmse_all_m"] < 0.04  # 0.016 m
