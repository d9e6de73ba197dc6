"""orchard-map --ground-truth on a planar laser's run (2D SLAM on a LaserScan topic) reports the
trajectory error, as it does for a 3D LiDAR's through the odometry. Before, the file was taken
and ignored: exit 0, no figure and no word. Simulated orchard-rows bag (4 s, seed 3), its /scan
(the 3D sweep's height band) mapped with --scan-topic against the simulator's ground truth."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from slam.cli import map_app


@pytest.fixture(scope="module")
def run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 4.0, 3)


def test_the_planar_runs_trajectory_error_is_reported_against_the_ground_truth(run, tmp_path):
    result = CliRunner().invoke(map_app, [str(run / "bag"), "--scan-topic", "/scan", "--ground-truth",
                                          str(run / "ground_truth.tum"), "-o", str(tmp_path / "out"), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["poses"].startswith("2D SLAM on the scans")  # the source of the poses, not a count
    assert summary["ground_truth"] == str(run / "ground_truth.tum")
    assert summary["ate_poses"] == 40
    # measured 0.0151 m, 0.26 deg: the 2D SLAM of a 3 m drive with the wheels
    assert 0.0 < summary["ate_rmse_m"] < 0.03 and summary["ate_max_m"] < 0.06
    assert summary["ate_rot_rmse_deg"] < 0.6
    on_file = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert on_file["ate_rmse_m"] == summary["ate_rmse_m"]


def test_the_figure_is_the_aligned_distance_to_the_truth_of_the_poses_written(run, tmp_path):
    from datasets.metrics import matched_poses
    from datasets.trajectory_io import read_tum

    result = CliRunner().invoke(map_app, [str(run / "bag"), "--scan-topic", "/scan", "--ground-truth",
                                          str(run / "ground_truth.tum"), "-o", str(tmp_path / "out"), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    est, ref, _ = matched_poses(read_tum(tmp_path / "out" / "trajectory.tum"), read_tum(run / "ground_truth.tum"))
    # the best rigid motion of the plane onto the truth (closed form), then the RMS distance
    e, r = est[:, :2, 3], ref[:, :2, 3]
    u, _, vt = np.linalg.svd((e - e.mean(0)).T @ (r - r.mean(0)))
    d = np.diag([1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    R = vt.T @ d @ u.T
    aligned = (e - e.mean(0)) @ R.T + r.mean(0)
    rmse = float(np.sqrt(np.mean(np.sum((aligned - r) ** 2, axis=1))))
    assert summary["ate_rmse_m"] == pytest.approx(rmse, abs=1e-6)


def test_a_ground_truth_on_another_clock_is_refused_in_one_line(run, tmp_path):
    shifted = tmp_path / "other_clock.tum"
    lines = [line.split() for line in (run / "ground_truth.tum").read_text().splitlines() if not line.startswith("#")]
    shifted.write_text("".join(f"{float(v[0]) - 1.7e9:.9f} {' '.join(v[1:])}\n" for v in lines))
    result = CliRunner().invoke(map_app, [str(run / "bag"), "--scan-topic", "/scan", "--ground-truth", str(shifted),
                                          "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines() == [
        f"orchard-map: error: no pose of the ground truth {shifted} lies within 0.01 s of a scan (ground truth "
        "0.000-4.000 s, scans 1700000000.000-1700000003.900 s: another clock?)"]
    assert not (tmp_path / "out").exists()
