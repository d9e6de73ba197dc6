"""KITTI frame folders: the shared 30 Velodyne frames with their poses, PCD files made here, bad input."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from datasets.errors import DatasetError
from datasets.kitti import read_kitti_frames
from datasets.pcd import read_pcd
from tests.conftest import require_file


@pytest.fixture(scope="module")
def frames(shared_data):
    return read_kitti_frames(require_file(shared_data / "kitti_frames"))


def test_shared_frames_are_thirty_clouds_in_numeric_order_at_ten_hertz(frames):
    assert len(frames) == 30
    assert [p.name for p in frames.cloud_paths[:12]] == [f"{k}.pcd" for k in range(12)]
    assert frames.stamp_source == "synthetic 10 Hz"
    assert frames.stamps_ns.tolist() == [k * 100_000_000 for k in range(30)]
    scan = frames.scan(0)
    assert 120_000 < len(scan) < 130_000
    assert not scan.deskewable and (scan.point_stamps_ns == 0).all()
    assert scan.frame == "velodyne"
    # An HDL-64 sees tens of metres around the car.
    ranges = np.linalg.norm(scan.points, axis=1)
    assert 20.0 < np.percentile(ranges, 95) < 120.0


def test_reference_is_the_velodyne_trajectory_driving_forward_about_24_m(frames):
    ref = frames.reference
    assert ref.frame == "velodyne_0" and len(ref) == 30
    np.testing.assert_allclose(ref.poses[0], np.eye(4), atol=1e-8)
    # Velodyne x is forward (the camera's z): the car drives along +x.
    final = ref.positions_xyz[-1]
    assert final[0] == pytest.approx(24.4, abs=1.0)
    assert abs(final[1]) < 3.0 and abs(final[2]) < 1.0
    assert ref.length_m == pytest.approx(24.0, abs=1.5)
    # T_velo0_velok = Tr^-1 P_k Tr: rotations stay rotations.
    R = ref.poses[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)


def above_ground_nearby(points):
    """Points above the road (the sensor sits 1.73 m up) within 30 m: structure that overlaps."""
    return points[(points[:, 2] > -1.2) & (np.linalg.norm(points[:, :2], axis=1) < 30.0)]


@pytest.mark.parametrize("k", [10, 20])
def test_reference_poses_register_a_later_cloud_onto_the_first(frames, k):
    first = cKDTree(above_ground_nearby(frames.scan(0).points))
    later = above_ground_nearby(frames.scan(k).points)[::5]
    T = frames.reference.poses[k]
    aligned_m = first.query(later @ T[:3, :3].T + T[:3, 3])[0]
    unmoved_m = first.query(later)[0]
    # Registration-consistent poses (loose tolerance): most structure lands within 20 cm, and far
    # better than assuming no motion.
    assert np.median(aligned_m) < 0.15
    assert np.mean(aligned_m < 0.2) > 0.6
    assert np.median(aligned_m) < 0.2 * np.median(unmoved_m)


def write_pcd(path, header_fields, dtype, points, mode="binary"):
    names, sizes, types, counts = zip(*header_fields)
    head = ["# .PCD v0.7", "VERSION 0.7", f"FIELDS {' '.join(names)}", f"SIZE {' '.join(map(str, sizes))}",
            f"TYPE {' '.join(types)}", f"COUNT {' '.join(map(str, counts))}", f"WIDTH {len(points)}", "HEIGHT 1",
            "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {len(points)}", f"DATA {mode}"]
    body = np.asarray(points, dtype).tobytes() if mode == "binary" else "\n".join(
        " ".join(str(v) for v in np.atleast_1d(row).tolist()) for row in points).encode()
    path.write_bytes(("\n".join(head) + "\n").encode() + body)


def test_pcd_reader_handles_binary_with_extra_fields_and_ascii(tmp_path):
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<u2"), ("t", "<f8")])
    points = np.zeros(3, dtype)
    points["x"], points["y"], points["z"] = [1, 2, 3], [4, 5, 6], [7, 8, 9]
    points["intensity"], points["t"] = [10, 20, 30], [0.1, 0.2, 0.3]
    fields = [("x", 4, "F", 1), ("y", 4, "F", 1), ("z", 4, "F", 1), ("intensity", 2, "U", 1), ("t", 8, "F", 1)]
    write_pcd(tmp_path / "b.pcd", fields, dtype, points)
    cloud = read_pcd(tmp_path / "b.pcd")
    assert cloud["x"].tolist() == [1, 2, 3] and cloud["intensity"].tolist() == [10, 20, 30]
    np.testing.assert_allclose(cloud["t"], [0.1, 0.2, 0.3])
    rows = [[1.5, 2.5, 3.5], [4.0, 5.0, 6.0]]
    write_pcd(tmp_path / "a.pcd", fields[:3], None, rows, mode="ascii")
    cloud = read_pcd(tmp_path / "a.pcd")
    assert cloud["x"].tolist() == [1.5, 4.0] and cloud["z"].tolist() == [3.5, 6.0]


def test_frame_folder_without_calibration_uses_the_poses_as_they_are(tmp_path):
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    fields = [("x", 4, "F", 1), ("y", 4, "F", 1), ("z", 4, "F", 1)]
    (tmp_path / "clouds").mkdir()
    for k in (8, 9, 10, 11):
        cloud = np.zeros(2, dtype)
        cloud["x"] = [k, np.nan]
        write_pcd(tmp_path / "clouds" / f"{k}.pcd", fields, dtype, cloud)
    lines = [f"1 0 0 {k} 0 1 0 0 0 0 1 0" for k in range(4)]
    (tmp_path / "poses.txt").write_text("\n".join(lines) + "\n")
    (tmp_path / "times.txt").write_text("0.0\n0.103\n0.2\n0.31\n")
    frames = read_kitti_frames(tmp_path)
    assert [p.name for p in frames.cloud_paths] == ["8.pcd", "9.pcd", "10.pcd", "11.pcd"]
    assert frames.first_number == 8
    assert frames.stamps_ns.tolist() == [0, 103_000_000, 200_000_000, 310_000_000]
    assert frames.T_cam_velo is None
    assert frames.reference.positions_xyz[:, 0].tolist() == [0, 1, 2, 3]
    scan = frames.scan(2)
    assert len(scan) == 1 and scan.points[0, 0] == 10.0  # the NaN point dropped


def write_bin(path, points):
    rows = np.zeros((len(points), 4), "<f4")
    rows[:, :3] = points
    rows.tofile(path)


def pose_rows(xs, four_by_four):
    """One pose a line, translation x along x, 3x4 (12 numbers) or 4x4 (16)."""
    rows = []
    for x in xs:
        T = np.eye(4)
        T[0, 3] = x
        rows.append(" ".join(f"{v:g}" for v in (T if four_by_four else T[:3]).ravel()))
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("four_by_four", [False, True])
def test_a_segment_cut_out_of_a_sequence_reads_its_lines_of_the_sequence_files(tmp_path, four_by_four):
    # Frames 60..100 as zero-padded .bin files; poses.txt and times.txt are the whole sequence's.
    (tmp_path / "velodyne").mkdir()
    for k in range(60, 101):
        write_bin(tmp_path / "velodyne" / f"{k:06d}.bin", [[k, 0.0, 0.0], [0.0, k, 0.0]])
    (tmp_path / "poses.txt").write_text(pose_rows(0.5 * np.arange(120), four_by_four))
    (tmp_path / "times.txt").write_text("".join(f"{0.1 * k:.6e}\n" for k in range(120)))
    frames = read_kitti_frames(tmp_path)
    assert len(frames) == 41 and frames.first_number == 60
    assert frames.cloud_paths[0].name == "000060.bin" and frames.cloud_paths[-1].name == "000100.bin"
    assert frames.stamp_source == "times.txt"
    assert frames.stamps_ns[0] == 6_000_000_000 and frames.stamps_ns[-1] == 10_000_000_000
    # The reference starts at the identity at frame 60 and moves 0.5 m a frame.
    np.testing.assert_allclose(frames.reference.positions_xyz[:, 0], 0.5 * np.arange(41), atol=1e-9)
    assert frames.scan(40).points[0, 0] == 100.0


def test_per_frame_pose_files_may_be_four_by_four_matrices_numbered_like_the_clouds_or_from_zero(tmp_path):
    (tmp_path / "velodyne").mkdir()
    (tmp_path / "poses").mkdir()
    for k in (60, 61, 62):
        write_bin(tmp_path / "velodyne" / f"{k:06d}.bin", [[1.0, 2.0, 3.0]])
        T = np.eye(4)
        T[1, 3] = 2.0 * k
        np.savetxt(tmp_path / "poses" / f"{k:06d}.txt", T)  # 4 lines of 4 numbers
    frames = read_kitti_frames(tmp_path)
    np.testing.assert_allclose(frames.reference.positions_xyz[:, 1], [0.0, 2.0, 4.0], atol=1e-9)
    for k in (60, 61, 62):
        (tmp_path / "poses" / f"{k:06d}.txt").rename(tmp_path / "poses" / f"{k - 60}.txt")
    np.testing.assert_allclose(read_kitti_frames(tmp_path).reference.positions_xyz[:, 1], [0.0, 2.0, 4.0], atol=1e-9)


def test_the_shared_frames_renamed_as_a_zero_padded_segment_with_four_by_four_poses_read_the_same(frames, tmp_path):
    (tmp_path / "clouds").mkdir()
    (tmp_path / "poses").mkdir()
    cam = np.stack([np.loadtxt(frames.path / "poses" / f"{k}.txt").reshape(3, 4) for k in range(10, 15)])
    for j, k in enumerate(range(10, 15)):
        (tmp_path / "clouds" / f"{k:06d}.pcd").symlink_to(frames.cloud_paths[k])
        np.savetxt(tmp_path / "poses" / f"{k:06d}.txt", np.vstack([cam[j], [0, 0, 0, 1]]))
    (tmp_path / "calib.txt").symlink_to(frames.path / "poses" / "calib.txt")
    segment = read_kitti_frames(tmp_path)
    assert segment.first_number == 10 and len(segment) == 5
    expected = np.linalg.inv(frames.reference.poses[10]) @ frames.reference.poses[10:15]
    np.testing.assert_allclose(segment.reference.poses, expected, atol=1e-5)  # the shared rotations are orthonormal to 1e-6
    assert len(segment.scan(4)) == len(frames.scan(14))


def test_frame_folders_with_gaps_or_bad_pose_files_name_the_problem(tmp_path):
    (tmp_path / "velodyne").mkdir()
    for k in (60, 61, 62, 65):
        write_bin(tmp_path / "velodyne" / f"{k:06d}.bin", [[1.0, 2.0, 3.0]])
    with pytest.raises(DatasetError, match=r"velodyne: cloud files are not numbered contiguously: "
                                           r"frames 63..64 missing between 000062.bin and 000065.bin$"):
        read_kitti_frames(tmp_path)
    (tmp_path / "velodyne" / "000065.bin").unlink()
    write_bin(tmp_path / "velodyne" / "61.bin", [[1.0, 2.0, 3.0]])
    with pytest.raises(DatasetError, match=r"two cloud files for frame 61: 000061.bin and 61.bin$"):
        read_kitti_frames(tmp_path)
    (tmp_path / "velodyne" / "61.bin").unlink()
    (tmp_path / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(DatasetError, match=r"poses.txt:2: a pose is 12 numbers \(3x4 row-major\) or 16 \(4x4\), got 11$"):
        read_kitti_frames(tmp_path)
    (tmp_path / "poses.txt").write_text(pose_rows([0, 1], True).replace("0 0 0 1\n", "0 0 1 1\n", 1))
    with pytest.raises(DatasetError, match=r"poses.txt:1: a 4x4 pose's last row must be 0 0 0 1, got 0 0 1 1$"):
        read_kitti_frames(tmp_path)
    (tmp_path / "poses.txt").write_text(pose_rows([0, 1], False))
    with pytest.raises(DatasetError, match=r"poses.txt: 3 clouds \(frames 60..62\) but 2 poses$"):
        read_kitti_frames(tmp_path)
    (tmp_path / "poses.txt").write_text(pose_rows([0, 1, 2], False))
    (tmp_path / "times.txt").write_text("0.0\n0.1\n0.1\n")
    with pytest.raises(DatasetError, match=r"times.txt: stamps must increase \(frame 62 is not after frame 61\)$"):
        read_kitti_frames(tmp_path)
    (tmp_path / "times.txt").unlink()
    (tmp_path / "poses.txt").unlink()
    (tmp_path / "poses").mkdir()
    for k in (5, 6, 7):
        (tmp_path / "poses" / f"{k}.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(DatasetError, match=r"poses: pose files start at frame 5, the clouds at 60$"):
        read_kitti_frames(tmp_path)


def test_bad_frame_folders_and_pcd_files_name_the_problem(tmp_path):
    with pytest.raises(DatasetError, match=r"KITTI frame folder not found: .*nowhere"):
        read_kitti_frames(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match=r"no clouds \(looked for clouds/\*.pcd"):
        read_kitti_frames(tmp_path)
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    fields = [("x", 4, "F", 1), ("y", 4, "F", 1), ("z", 4, "F", 1)]
    write_pcd(tmp_path / "0.pcd", fields, dtype, np.zeros(100, dtype))
    data = (tmp_path / "0.pcd").read_bytes()
    (tmp_path / "0.pcd").write_bytes(data[:-100])
    with pytest.raises(DatasetError, match=r"0.pcd: truncated PCD \(1100 data bytes, 1200 expected for 100 points\)"):
        read_pcd(tmp_path / "0.pcd")
    (tmp_path / "junk.pcd").write_bytes(b"hello world")
    with pytest.raises(DatasetError, match=r"junk.pcd: not a PCD file \(no DATA line in the header\)"):
        read_pcd(tmp_path / "junk.pcd")
    with pytest.raises(DatasetError, match=r"junk.pcd: frame file name carries no frame number"):
        read_kitti_frames(tmp_path)
    (tmp_path / "junk.pcd").unlink()
    (tmp_path / "0.pcd").write_bytes(data)
    (tmp_path / "poses").mkdir()
    (tmp_path / "poses" / "0.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    (tmp_path / "poses" / "1.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(DatasetError, match=r"1 clouds but 2 poses"):
        read_kitti_frames(tmp_path)
    (tmp_path / "poses" / "1.txt").unlink()
    (tmp_path / "calib.txt").write_text("P0: 1 2 3\nTr: 1 0 0\n")
    with pytest.raises(DatasetError, match=r"calib.txt:2: Tr needs 12 numbers"):
        read_kitti_frames(tmp_path)


def kiss_icp_end_drift_m(frames, idx):
    """KISS-ICP 1.3.0's own odometry (voxel 1.0 m, no deskew) over the frames `idx`: end-point error (m)."""
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    config = KISSConfig()
    config.mapping.voxel_size, config.data.deskew, config.data.max_range = 1.0, False, 100.0
    kiss = KissICP(config)
    for k in idx:
        points = np.array(frames.scan(k).points, dtype=np.float64)
        kiss.register_frame(points, np.zeros(len(points)))
    return float(np.linalg.norm(kiss.last_pose[:3, 3] - frames.reference.poses[idx[-1], :3, 3]))


def lidar_only_end_drift_m(frames, idx, tmp_path):
    """Our odometry (defaults) over the frames `idx` written to a ROS 2 bag: end-point error (m)
    and the run."""
    from datasets.bag_writer import BagWriter
    from slam.pipeline import run_odometry

    with BagWriter(tmp_path / "bag", fmt="ros2", lidar_layout="velodyne") as writer:
        for k in idx:
            writer.write("/velodyne_points", frames.scan(k))
    run = run_odometry(tmp_path / "bag")
    return float(np.linalg.norm(run.trajectory.poses[-1, :3, 3] - frames.reference.poses[idx[-1], :3, 3])), run


@pytest.mark.parametrize("every, bound_pct", [(5, 2.0), (3, 0.5)])
def test_every_fifth_and_third_frame_drift_at_most_as_kiss_icp_and_within_bound(frames, tmp_path, every, bound_pct,
                                                                                 record_property):
    # Every 5th frame: 6 frames 4.1 m apart, the first registration from rest must find 4.1 m.
    # Measured: 0.35-0.40 % (25 % before the coarse stage; KISS-ICP 0.79 %). Every 3rd frame,
    # 2.5 m apart: 0.43 % (0.43 % before; KISS-ICP 0.73 %). Every frame: test_real_kitti_lidar_only.py.
    idx = list(range(0, len(frames), every))
    length_m = float(np.linalg.norm(np.diff(frames.reference.poses[idx, :3, 3], axis=0), axis=1).sum())
    drift_m, run = lidar_only_end_drift_m(frames, idx, tmp_path)
    record_property("end_drift_pct", float(100 * drift_m / length_m))
    assert run.diagnostics["reset"].sum() == 0
    assert drift_m <= bound_pct / 100 * length_m
    assert drift_m <= kiss_icp_end_drift_m(frames, idx)


def test_a_dropped_stretch_of_frames_is_bridged_by_constant_velocity_over_the_longer_interval(frames, tmp_path):
    # Every 2nd frame with frames 9..13 missing: the interval triples once. The guess stretches the
    # last motion to it and the coarse search confirms it. Measured: at most 0.11 m off along the
    # way, 0.06 m at the frame after the gap (2.6 m there when the guess was the last step).
    idx = [0, 2, 4, 6, 8, 14, 16, 18, 20, 22, 24, 26, 28]
    _, run = lidar_only_end_drift_m(frames, idx, tmp_path)
    err_m = np.linalg.norm(run.trajectory.poses[:, :3, 3] - frames.reference.poses[idx, :3, 3], axis=1)
    assert run.diagnostics["reset"].sum() == 0
    assert err_m[5] < 0.15 and err_m.max() < 0.2


def test_orchard_odometry_runs_on_a_frame_folder_against_its_own_poses(shared_data, tmp_path):
    exe = Path(sys.executable).parent / "orchard-odometry"
    frames = require_file(shared_data / "kitti_frames")
    done = subprocess.run([str(exe), str(frames), "-o", str(tmp_path / "run"), "--json"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    # 30 frames, 24.4 m: LiDAR-only, scored against the folder's poses (measured ATE 0.016 m, 0.63 %).
    assert summary["scans"] == 30 and summary["mode"] == "lidar"
    assert summary["ate_rmse_m"] < 0.03 and summary["kitti_t_err_pct"] < 1.2
    gap = tmp_path / "gap"
    gap.mkdir()
    for k in (0, 1, 2, 4):
        shutil.copy(frames / "clouds" / f"{k}.pcd", gap / f"{k}.pcd")
    done = subprocess.run([str(exe), str(gap), "-o", str(tmp_path / "bad")], capture_output=True, text=True)
    assert done.returncode == 1
    assert done.stderr.strip() == (f"orchard-odometry: error: {gap}: cloud files are not numbered contiguously: "
                                   "frame 3 missing between 2.pcd and 4.pcd")
