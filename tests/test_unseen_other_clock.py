"""A TUM file on another clock than the recording (seconds from 0 for a bag in Unix time) given as
orchard-odometry --ground-truth or orchard-localize --odometry: the one line gives both time spans,
as orchard-map --poses does. Before: 'no matching stamps between estimate (20 poses) and reference
(401 poses) within 0.01 s' after the whole odometry run, and 'no scan of BAG lies within the
odometry's time span' after a pass over every scan; then the odometry's refusal still came after
every scan was stepped (the file's span is now checked against the bag's before the stream)."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.records import Trajectory
from datasets.trajectory_io import read_tum, write_tum
from slam.errors import SlamError

runner = CliRunner()


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    from datasets.config import from_dict
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate

    out = tmp_path_factory.mktemp("sim")
    simulate(from_dict(SimConfig, {"duration_s": 2.0, "seed": 2}), out)
    truth = read_tum(out / "ground_truth.tum")
    write_tum(out / "relative.tum", Trajectory(truth.stamps_ns - truth.stamps_ns[0], truth.poses, truth.frame,
                                               truth.body))
    return out


def count_steps(monkeypatch) -> list:
    from slam.lio import LioOdometry

    stepped, step = [], LioOdometry.step

    def counted(self, *args, **kwargs):
        stepped.append(1)
        return step(self, *args, **kwargs)

    monkeypatch.setattr(LioOdometry, "step", counted)
    return stepped


def test_odometry_with_ground_truth_on_another_clock_is_refused_before_any_scan_with_both_spans(tmp_path, sim,
                                                                                                monkeypatch):
    from slam.cli import odometry_app

    stepped = count_steps(monkeypatch)  # before: all 20 scans, then the refusal
    result = runner.invoke(odometry_app, [str(sim / "bag"), "--ground-truth", str(sim / "relative.tum"),
                                          "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-odometry: error: no pose of the ground truth {sim / 'relative.tum'} lies within the scans' time "
        "span (ground truth 0.000-2.000 s, scans 1700000000.000-1700000002.000 s: another clock?)")
    assert stepped == [] and not (tmp_path / "run" / "map.pcd").exists()


def test_orchard_map_with_ground_truth_on_another_clock_is_refused_before_any_scan(tmp_path, sim, monkeypatch):
    from slam.map_pipeline import build_map

    stepped = count_steps(monkeypatch)
    with pytest.raises(SlamError, match=r"ground truth 0\.000-2\.000 s, scans 1700000000\.000-1700000002\.000 s"):
        build_map(sim / "bag", tmp_path / "map", ground_truth=sim / "relative.tum")
    assert stepped == []


def test_the_span_check_reads_a_comma_separated_file_with_comments_and_lets_a_bad_one_be_read_later(tmp_path):
    from datasets.errors import DatasetError
    from slam.pipeline import _tum_span_ns

    (tmp_path / "gt.tum").write_text("# frame: base_link\n\n0.5,0,0,0,0,0,0,1\n1.25,0,0,0,0,0,0,1\n"
                                     "1700000002.000000001,0,0,0,0,0,0,1\n# end\n\n")
    assert _tum_span_ns(tmp_path / "gt.tum") == (500_000_000, 1_700_000_002_000_000_001)
    (tmp_path / "bad.tum").write_text("start 0 0 0 0 0 0 1\n")
    assert _tum_span_ns(tmp_path / "bad.tum") is None  # read_tum names the line when the run reads it
    with pytest.raises(DatasetError, match="TUM file not found"):
        _tum_span_ns(tmp_path / "missing.tum")


def test_odometry_with_ground_truth_in_a_window_of_the_bag_still_runs(tmp_path, sim):
    from slam.pipeline import run_odometry

    truth = read_tum(sim / "ground_truth.tum")
    late = truth.stamps_ns >= truth.stamps_ns[0] + 1_000_000_000  # the second half only
    write_tum(tmp_path / "late.tum", Trajectory(truth.stamps_ns[late], truth.poses[late], truth.frame, truth.body))
    result = run_odometry(sim / "bag", ground_truth=tmp_path / "late.tum", start_s=1.0)
    # the scans of 1.0-1.9 s, all scored; ATE 0.0095 m
    assert len(result.trajectory) == result.metrics["ate"]["n"] == 10
    assert result.metrics["ate"]["rmse_m"] < 0.02


def test_localize_with_odometry_on_another_clock_gives_both_spans(tmp_path, sim):
    from slam.cli import localize_app

    result = runner.invoke(localize_app, [str(sim / "bag"), "--map", str(sim / "ground_truth_map.yaml"),
                                          "--odometry", str(sim / "relative.tum"), "-o", str(tmp_path / "loc")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-localize: error: no scan of {sim / 'bag'} lies within the odometry's time span "
        "(odometry 0.000-2.000 s, scans 1700000000.000-1700000001.900 s: another clock?)")


def test_localize_with_odometry_on_the_bags_clock_still_runs(tmp_path, sim):
    from datasets.transforms import yaw_of
    from slam.cli import localize_app

    T = read_tum(sim / "ground_truth.tum").poses[0]
    start = f"{T[0, 3]},{T[1, 3]},{yaw_of(T)}"
    result = runner.invoke(localize_app, [str(sim / "bag"), "--map", str(sim / "ground_truth_map.yaml"),
                                          "--odometry", str(sim / "ground_truth.tum"), "--initial-pose", start,
                                          "--ground-truth", str(sim / "ground_truth.tum"), "-o", str(tmp_path / "loc")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "loc" / "summary.json").read_text())
    assert summary["matched"] == 20 and summary["position_rmse_m"] < 0.05  # 0.028 m (0.038 m on the 6 s bag)


def test_a_carmen_log_with_odometry_on_another_clock_gives_both_spans(tmp_path):
    from slam.localize_inputs import open_recording
    from tests.test_carmen import small_log

    (tmp_path / "small.log").write_text(small_log())  # logger time: scans at 0.050-3.850 s
    stamps_ns = 1_700_000_000_000_000_000 + np.arange(40, dtype=np.int64) * 100_000_000
    write_tum(tmp_path / "unix.tum", Trajectory(stamps_ns, np.tile(np.eye(4), (40, 1, 1)), "odom", "base_link"))
    with pytest.raises(SlamError) as error:
        open_recording(tmp_path / "small.log", str(tmp_path / "unix.tum"))
    assert str(error.value) == (
        f"no scan of {tmp_path / 'small.log'} lies within the odometry's time span "
        "(odometry 1700000000.000-1700000003.900 s, scans 0.050-3.850 s: another clock?)")
