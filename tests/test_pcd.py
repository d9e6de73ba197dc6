import numpy as np
import pytest

from datasets.errors import DatasetError
from datasets.pcd import read_pcd, write_pcd


def test_a_written_map_reads_back_in_open3d_and_in_our_reader(tmp_path):
    import open3d as o3d

    points = np.random.default_rng(0).uniform(-50, 50, (1000, 3))
    write_pcd(tmp_path / "map.pcd", points)
    theirs = np.asarray(o3d.io.read_point_cloud(str(tmp_path / "map.pcd")).points)
    ours = read_pcd(tmp_path / "map.pcd")
    assert theirs.shape == (1000, 3)
    assert np.abs(theirs - points).max() < 1e-5  # float32 at 50 m: 4e-6 m
    assert np.abs(np.column_stack([ours["x"], ours["y"], ours["z"]]) - theirs).max() == 0.0


def test_an_empty_map_is_a_valid_file_and_a_missing_one_is_named(tmp_path):
    write_pcd(tmp_path / "empty.pcd", np.zeros((0, 3)))
    assert len(read_pcd(tmp_path / "empty.pcd")) == 0
    with pytest.raises(DatasetError, match=r"PCD file not found: .*nothing.pcd"):
        read_pcd(tmp_path / "nothing.pcd")
