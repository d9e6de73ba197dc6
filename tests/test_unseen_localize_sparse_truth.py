"""orchard-localize --ground-truth with a reference at 10 Hz (a GNSS/INS track, another run's
trajectory: orchard-map's trajectory.tum of a 10 Hz laser bag) whose stamps are not the scans':
the poses were interpolated only within 10 ms of a reference pose, so a scan posed 50 ms from
the nearest one was never scored, and the run ended with exit 0, "matched": 0 and no error
figures. Now a TUM reference is interpolated within one median spacing of its poses; a dropout
longer than two spacings still scores nothing."""

import json

import numpy as np
from typer.testing import CliRunner

from datasets.records import Trajectory
from datasets.trajectory_io import read_tum, write_tum
from slam.cli import localize_app
from slam.localize_pipeline import reference_gap_ns
from tests.test_localize_cli import room_run

runner = CliRunner()


def _localised(tmp_path, bag, map_yaml, truth):
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                          "--ground-truth", str(truth), "-o", str(tmp_path / truth.stem), "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def _resampled(truth: Trajectory, stamps_ns: np.ndarray) -> Trajectory:
    """The 50 Hz truth at `stamps_ns`, which lie on its samples (exact poses, no interpolation)."""
    idx = np.searchsorted(truth.stamps_ns, stamps_ns)
    assert np.array_equal(truth.stamps_ns[idx], stamps_ns)
    return Trajectory(truth.stamps_ns[idx], truth.poses[idx], "map", "base_link")


def test_a_10_hz_truth_off_the_scan_stamps_is_scored_as_the_full_truth(tmp_path):
    bag, map_yaml, truth_path = room_run(tmp_path / "room", duration_s=4.0)
    truth = read_tum(truth_path)
    full = _localised(tmp_path, bag, map_yaml, truth_path)
    # Scans every 0.2 s from the first stamp; the track's poses 60 ms after each of them and 40 ms before.
    sparse = _resampled(truth, truth.stamps_ns[3::5])
    write_tum(tmp_path / "track_10hz.tum", sparse)
    scored = _localised(tmp_path, bag, map_yaml, tmp_path / "track_10hz.tum")
    assert full["matched"] == 20
    assert scored["matched"] == 19  # the first scan lies before the track's first pose (was 0)
    # The same 19 scans against the 50 Hz truth, on whose samples they lie: the track's linear
    # interpolation over 0.1 s of a 0.5 m/s drive is within 1 mm of it (0.013 m).
    poses = read_tum(tmp_path / "track_10hz" / "trajectory.tum")
    on_truth = _resampled(truth, poses.stamps_ns[1:])
    error_m = np.linalg.norm(poses.poses[1:, :2, 3] - on_truth.poses[:, :2, 3], axis=1)
    assert abs(scored["position_rmse_all_m"] - np.sqrt(np.mean(error_m ** 2))) < 0.001
    assert abs(scored["position_max_all_m"] - error_m.max()) < 0.001


def test_a_dropout_in_the_track_stays_unscored():
    stamps = np.r_[np.arange(0, 10) * 100_000_000, 2_000_000_000 + np.arange(0, 10) * 100_000_000]
    track = Trajectory(stamps, np.repeat(np.eye(4)[None], stamps.size, axis=0), "map", "base_link")
    gap_ns = reference_gap_ns("track.tum", reference=track)
    assert gap_ns == 100_000_000
    from slam.odometry_history import OdometryHistory

    covered = OdometryHistory.of(track, "reference", gap_ns).covers(np.array([950_000_000, 1_450_000_000,
                                                                              1_950_000_000]))
    assert covered.tolist() == [True, False, True]


def test_a_200_hz_truth_keeps_the_10_ms_window():
    stamps = np.arange(0, 400) * 5_000_000
    track = Trajectory(stamps, np.repeat(np.eye(4)[None], stamps.size, axis=0), "map", "base_link")
    assert reference_gap_ns("truth.tum", reference=track) == 10_000_000
    assert reference_gap_ns("truth.tum") == 10_000_000


def test_a_truth_of_another_part_of_the_recording_is_said_to_score_no_scan(tmp_path):
    # A truth of the first second against the scans from 2 s on: exit 0 and "matched": 0, and
    # before this line nothing said why the error figures were missing.
    bag, map_yaml, truth_path = room_run(tmp_path / "room", duration_s=4.0)
    truth = read_tum(truth_path)
    first = truth.stamps_ns < truth.stamps_ns[0] + 1_000_000_000
    write_tum(tmp_path / "first_second.tum", Trajectory(truth.stamps_ns[first], truth.poses[first], "map", "base_link"))
    truth_path = tmp_path / "first_second.tum"
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "2,2,0", "--start", "2",
                                          "--ground-truth", str(truth_path), "-o", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert ("orchard-localize: warning: no scan was scored: none of the 10 scans (1002.000-1003.800 s) lies within "
            f"0.02 s of a pose of the ground truth {truth_path} (1000.000-1000.980 s)") in result.output
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["matched"] == 0
