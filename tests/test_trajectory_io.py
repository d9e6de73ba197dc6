"""TUM and KITTI files round-trip exactly; association is nearest-neighbour and one-to-one."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets.errors import DatasetError
from datasets.records import Trajectory
from datasets.trajectory_io import associate, read_kitti, read_tum, write_kitti, write_tum


def random_trajectory(n=50, seed=0, frame="map", t0_ns=1_700_000_000_123_456_789, body="lidar_link"):
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    poses[:, :3, 3] = rng.normal(scale=50.0, size=(n, 3))
    stamps = t0_ns + np.cumsum(rng.integers(1, 200_000_000, n))
    return Trajectory(stamps, poses, frame, body)


def test_tum_round_trip_keeps_nanosecond_stamps_frame_and_poses(tmp_path):
    traj = random_trajectory()
    path = tmp_path / "out" / "traj.tum"
    write_tum(path, traj)
    assert path.read_text().splitlines()[:2] == ["# frame: lidar_link", "# parent: map"]
    back = read_tum(path)
    assert (back.frame, back.body) == ("map", "lidar_link")
    assert np.array_equal(back.stamps_ns, traj.stamps_ns)
    np.testing.assert_allclose(back.poses, traj.poses, atol=1e-8)


def test_tum_file_is_read_by_evo_with_the_same_positions_and_quaternions(tmp_path):
    from evo.tools import file_interface

    traj = random_trajectory(seed=3)
    write_tum(tmp_path / "t.tum", traj)
    evo_traj = file_interface.read_tum_trajectory_file(str(tmp_path / "t.tum"))
    np.testing.assert_allclose(evo_traj.positions_xyz, traj.positions_xyz, atol=1e-9)
    np.testing.assert_allclose(evo_traj.poses_se3, traj.poses, atol=1e-8)
    np.testing.assert_allclose(evo_traj.timestamps, traj.stamps_ns * 1e-9, rtol=0, atol=1e-6)


def test_tum_reader_parses_comments_commas_short_stamps_and_defaults_the_frame(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("# timestamp tx ty tz qx qy qz qw\n\n"
                    "12 1 2 3 0 0 0 1\n"
                    "12.5,4,5,6,0,0,0.7071067811865476,0.7071067811865476\n"
                    "13.0000000015 0 0 0 0 0 0 2\n")
    traj = read_tum(path, default_frame="odom")
    assert (traj.frame, traj.body) == ("odom", "base_link")
    assert traj.stamps_ns.tolist() == [12_000_000_000, 12_500_000_000, 13_000_000_002]
    np.testing.assert_allclose(traj.poses[1, :3, :3], Rotation.from_euler("z", 90, degrees=True).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(traj.poses[2, :3, :3], np.eye(3))  # quaternion normalised


def test_tum_reader_names_the_bad_line(tmp_path):
    path = tmp_path / "bad.tum"
    path.write_text("# frame: odom\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=r"bad.tum:3: expected 8 numbers 'timestamp tx ty tz qx qy qz qw', got 7"):
        read_tum(path)
    path.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 x 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=r"bad.tum:2: not a number in '2.0 0 x 0 0 0 0 1'"):
        read_tum(path)
    path.write_text("2.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=r"bad.tum:2: timestamp not after the previous line's"):
        read_tum(path)
    path.write_text("1.0 0 0 0 0 0 0 1\nnan 0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=r"bad.tum:2: non-finite value"):
        read_tum(path)
    path.write_text("2.0 0 0 0 0 0 0 0\n")
    with pytest.raises(DatasetError, match=r"bad.tum:1: zero quaternion"):
        read_tum(path)
    path.write_text("# only a comment\n")
    with pytest.raises(DatasetError, match=r"bad.tum: no poses in TUM file"):
        read_tum(path)
    with pytest.raises(DatasetError, match=r"TUM file not found: .*missing.tum"):
        read_tum(tmp_path / "missing.tum")


def test_kitti_round_trip_and_synthetic_ten_hertz_stamps(tmp_path):
    traj = random_trajectory(n=20, seed=1, frame="odom")
    write_kitti(tmp_path / "t.kitti", traj)
    lines = (tmp_path / "t.kitti").read_text().splitlines()
    assert len(lines) == 20 and all(len(line.split()) == 12 for line in lines)
    back = read_kitti(tmp_path / "t.kitti")
    np.testing.assert_allclose(back.poses, traj.poses, atol=1e-9)
    assert back.stamps_ns.tolist() == [k * 100_000_000 for k in range(20)]
    given = read_kitti(tmp_path / "t.kitti", stamps_ns=traj.stamps_ns, frame="camera")
    assert np.array_equal(given.stamps_ns, traj.stamps_ns) and given.frame == "camera"
    with pytest.raises(DatasetError, match=r"t.kitti: 20 poses but 3 stamps given"):
        read_kitti(tmp_path / "t.kitti", stamps_ns=[1, 2, 3])
    (tmp_path / "bad.kitti").write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=r"bad.kitti:1: expected 12 numbers"):
        read_kitti(tmp_path / "bad.kitti")


def test_associate_pairs_nearest_stamps_within_max_dt():
    a = np.array([0, 100, 205, 300, 1000])
    b = np.array([3, 98, 210, 290, 600])
    idx_a, idx_b = associate(a, b, max_dt_ns=10)
    assert idx_a.tolist() == [0, 1, 2, 3]
    assert idx_b.tolist() == [0, 1, 2, 3]
    idx_a, idx_b = associate(a, b, max_dt_ns=5)
    assert idx_a.tolist() == [0, 1, 2] and idx_b.tolist() == [0, 1, 2]


def test_associate_is_one_to_one_keeping_the_closest():
    a = np.array([100, 104, 109])
    b = np.array([105])
    idx_a, idx_b = associate(a, b, max_dt_ns=10)
    assert idx_a.tolist() == [1] and idx_b.tolist() == [0]


def test_associate_matches_brute_force_and_evo_on_jittered_streams():
    from evo.core.sync import matching_time_indices

    rng = np.random.default_rng(7)
    a = np.arange(2000) * 50_000_000 + rng.integers(-5_000_000, 5_000_000, 2000)
    b = np.arange(1, 1500) * 66_666_667 + rng.integers(-3_000_000, 3_000_000, 1499)
    idx_a, idx_b = associate(a, b, max_dt_ns=10_000_000)
    # Brute force: nearest b per a within max_dt, then unique b by the smallest |dt|.
    diff = np.abs(a[:, None] - b[None, :])
    nearest = diff.argmin(axis=1)
    ok = diff[np.arange(a.size), nearest] <= 10_000_000
    best = {}
    for i in np.flatnonzero(ok):
        j = nearest[i]
        if j not in best or diff[i, j] < diff[best[j], j]:
            best[j] = i
    expected_a = np.array(sorted(best.values()))
    assert np.array_equal(idx_a, expected_a)
    assert np.array_equal(idx_b, nearest[expected_a])
    assert np.unique(idx_b).size == idx_b.size
    # Where evo's (many-to-one) matching is already one-to-one, both agree.
    ea, eb = matching_time_indices(a * 1e-9, b * 1e-9, max_diff=0.01)
    assert np.unique(eb).size == len(eb)
    assert np.array_equal(idx_a, ea) and np.array_equal(idx_b, eb)


def test_associate_rejects_unsorted_stamps():
    with pytest.raises(DatasetError, match="associate: stamps_b_ns must be ascending"):
        associate([1, 2], [5, 3], 10)
