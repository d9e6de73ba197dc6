"""orchard-map BAG --poses FILE.tum whose '# frame:' line names the LiDAR (orchard-sim's
ground_truth_lidar_link.tum) rather than the base. Before, the poses were taken for base_link's
and the base->LiDAR mount put on them once more: the map came out shifted by the mount (0.25 m
forward, its height band 1.15 m higher; here 0.6 % of the cells differ from the map of
ground_truth.tum, on a 6 s bag it was a column wider) and nothing said so. Now poses of the LiDAR take no
mount and those of another frame /tf_static knows (imu_link) take the LiDAR's mount from that frame."""

import cv2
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
    simulate(from_dict(SimConfig, {"duration_s": 2.0, "seed": 2}), out)
    return out


def mapped(sim, poses, out):
    from slam.cli import map_app

    result = runner.invoke(map_app, [str(sim / "bag"), "--poses", str(sim / poses), "-o", str(out)])
    assert result.exit_code == 0, result.output
    return cv2.imread(str(out / "map.pgm"), cv2.IMREAD_UNCHANGED)


@pytest.mark.parametrize("frame", ["lidar_link", "imu_link"])
def test_poses_of_another_frame_give_the_map_of_the_base_frame_poses(sim, tmp_path, frame):
    base = mapped(sim, "ground_truth.tum", tmp_path / "base")
    other = mapped(sim, f"ground_truth_{frame}.tum", tmp_path / frame)
    assert base.shape == other.shape
    assert np.mean(base != other) < 0.0005
