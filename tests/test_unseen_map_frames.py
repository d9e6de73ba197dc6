"""orchard-map takes a KITTI/PCD frame folder as orchard-odometry does (a temporary bag of its
clouds, its poses the ground truth). Before: exit 1, "a KITTI/PCD frame folder, not a bag
(orchard-odometry and orchard-info read it)"."""

import json

from typer.testing import CliRunner

from tests.conftest import require_file

runner = CliRunner()


def test_orchard_map_maps_a_frame_folder_from_the_odometry_of_orchard_odometry(shared_data, tmp_path):
    from slam.cli import map_app, odometry_app

    folder = require_file(shared_data / "kitti_frames")
    result = runner.invoke(odometry_app, [str(folder), "-o", str(tmp_path / "odo")])
    assert result.exit_code == 0, result.output
    result = runner.invoke(map_app, [str(folder), "-o", str(tmp_path / "map")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "map" / "summary.json").read_text())
    assert summary["input"] == str(folder) and summary["scans_mapped"] == 30
    assert summary["odometry"]["ate_rmse_m"] < 0.03  # against the folder's poses (0.0169 m)
    assert summary["occupied_cells"] > 1000 and summary["free_cells"] > 10 * summary["occupied_cells"]
    odometry = (tmp_path / "odo" / "trajectory.tum").read_text()
    assert (tmp_path / "map" / "trajectory.tum").read_text() == odometry
