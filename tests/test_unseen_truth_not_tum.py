"""A KITTI pose file (12 numbers a row, no stamps) given as orchard-odometry --ground-truth: the
one line says what the file lacks. Before: 'no pose of the ground truth ... lies within the scans'
time span (...: another clock?)', blaming the clock for a file that is not TUM at all."""

import numpy as np
import pytest
from typer.testing import CliRunner

runner = CliRunner()


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    from datasets.config import from_dict
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate

    out = tmp_path_factory.mktemp("sim")
    simulate(from_dict(SimConfig, {"duration_s": 1.0, "seed": 2}), out)
    np.savetxt(out / "poses.txt", np.tile(np.eye(4)[:3].ravel(), (10, 1)))
    return out


def test_kitti_file_as_ground_truth_is_refused_as_not_tum(tmp_path, sim):
    from slam.cli import odometry_app

    result = runner.invoke(odometry_app, [str(sim / "bag"), "--ground-truth", str(sim / "poses.txt"),
                                          "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines() == [
        f"orchard-odometry: error: {sim / 'poses.txt'}:1: expected 8 numbers 'timestamp tx ty tz qx qy qz qw', got 12"]
