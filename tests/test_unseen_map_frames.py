"""orchard-map takes a KITTI/PCD frame folder as orchard-odometry does (a temporary bag of its
clouds, its poses the ground truth). Before: exit 1, "a KITTI/PCD frame folder, not a bag
(orchard-odometry and orchard-info read it)"."""

import json

import numpy as np
from typer.testing import CliRunner

from tests.conftest import require_file

runner = CliRunner()


def test_orchard_map_maps_a_frame_folder_as_the_folders_own_poses_map_it(shared_data, tmp_path):
    from datasets.kitti import read_kitti_frames
    from datasets.map_io import load_map
    from datasets.trajectory_io import write_tum
    from slam.cli import map_app, odometry_app
    from slam.slam2d_eval import map_agreement

    folder = require_file(shared_data / "kitti_frames")
    result = runner.invoke(odometry_app, [str(folder), "-o", str(tmp_path / "odo")])
    assert result.exit_code == 0, result.output
    result = runner.invoke(map_app, [str(folder), "-o", str(tmp_path / "map")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "map" / "summary.json").read_text())
    assert summary["input"] == str(folder) and summary["scans_mapped"] == 30
    assert summary["odometry"]["ate_rmse_m"] < 0.03  # against the folder's poses (0.0169 m)
    odometry = (tmp_path / "odo" / "trajectory.tum").read_text()
    assert (tmp_path / "map" / "trajectory.tum").read_text() == odometry
    # The reference: the same clouds mapped from the folder's own poses (the LiDAR's, from its first).
    write_tum(tmp_path / "truth.tum", read_kitti_frames(folder).reference)
    result = runner.invoke(map_app, [str(folder), "--poses", str(tmp_path / "truth.tum"), "-o", str(tmp_path / "truth")])
    assert result.exit_code == 0, result.output
    # The poses given are scored against the folder's own (the same poses: 4e-10 m over 30).
    truth_summary = json.loads((tmp_path / "truth" / "summary.json").read_text())
    assert truth_summary["ground_truth"] == "the frame folder's poses" and truth_summary["ate_poses"] == 30
    assert truth_summary["ate_rmse_m"] < 1e-6
    agreement = map_agreement(load_map(tmp_path / "map" / "map.yaml"), load_map(tmp_path / "truth" / "map.yaml"),
                              np.zeros(3), tolerance_cells=1)
    # Measured (5 cm cells, 71 k occupied): F1 within a cell 0.9967, IoU 0.744. The odometry's map
    # moved by 5 cm gives 0.968 / 0.62, turned by 0.5 deg 0.84 / 0.48: a frame or pose mix-up fails.
    assert agreement["f1_1cell"] > 0.99, agreement
    assert agreement["iou"] > 0.70, agreement
