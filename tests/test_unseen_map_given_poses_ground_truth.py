"""orchard-map BAG --poses FILE --ground-truth FILE on a 3D LiDAR's bag scores the poses given, as
the odometry scores its own when it runs. Before, with --poses no odometry ran and the ground truth
was taken and ignored (exit 0, no figure, no word). Simulated orchard-rows bag (4 s, seed 3)."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from slam.cli import map_app


@pytest.fixture(scope="module")
def run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 4.0, 3)


def moved_copy(path, out, dx_m: float, dy_m: float, dyaw_rad: float):
    """The TUM file `path` with every pose moved by one rigid motion of the plane (about the origin)."""
    rows = np.array([[float(v) for v in line.split()] for line in path.read_text().splitlines()
                     if line and not line.startswith("#")])
    R = Rotation.from_euler("z", dyaw_rad)
    xyz = R.apply(rows[:, 1:4]) + [dx_m, dy_m, 0.0]
    q = (R * Rotation.from_quat(rows[:, 4:8])).as_quat()
    out.write_text("".join(f"{r[0]:.9f} {' '.join(f'{v:.9f}' for v in (*p, *qq))}\n" for r, p, qq in zip(rows, xyz, q)))
    return out


def test_the_poses_given_are_scored_against_the_ground_truth(run, tmp_path):
    poses = moved_copy(run / "ground_truth.tum", tmp_path / "moved.tum", 1.5, -0.7, 0.4)
    result = CliRunner().invoke(map_app, [str(run / "bag"), "--poses", str(poses), "--ground-truth",
                                          str(run / "ground_truth.tum"), "-o", str(tmp_path / "out"), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["ground_truth"] == str(run / "ground_truth.tum") and summary["ate_poses"] == 40
    # the truth itself, moved rigidly in the plane: nothing is left after the alignment
    assert summary["ate_rmse_m"] < 1e-6 and summary["ate_rot_rmse_deg"] < 1e-4
    assert "odometry" not in summary
