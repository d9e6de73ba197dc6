"""What keeps an odometry run's memory bounded over long recordings: the IMU-rate poses leave memory
block by block during the run, the ground truth is evaluated and let go before the IMU-rate poses
are assembled, and the trajectory files are formatted in blocks. Structure and exact results, and
what Python's allocation tracer sees held; no RSS figures (they depend on the machine)."""

from __future__ import annotations

import numpy as np
import pytest

from datasets.records import Trajectory
from datasets.transforms import exp_so3


@pytest.fixture(scope="module")
def sim_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)  # the bag tests/test_odometry_pipeline.py uses


def _poses(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = exp_so3(rng.normal(0, 1, (n, 3)))
    poses[:, :3, 3] = rng.normal(0, 50, (n, 3))
    return poses.copy()  # np.tile gives a view: this owns its data, as an array Trajectory.adopt can hold


def test_the_run_logs_imu_rate_poses_keep_one_block_in_memory_and_come_back_exactly():
    from slam.pipeline import RunLog

    log = RunLog()
    cols = log.imu_poses
    cols.BLOCK = 4
    rows = np.random.default_rng(0).normal(0, 1e3, (11, 12))
    cols.append(rows[0])
    cols.extend(rows[1:7])
    cols.extend(rows[7:])
    assert [b is None for b in cols._blocks] == [True, True, False]  # full blocks are on disk
    assert cols._blocks[-1].dtype == np.float64 and cols._blocks[-1].shape == (4, 12)
    np.testing.assert_array_equal(cols.array, rows)
    np.testing.assert_array_equal(cols.take(np.array([10, 0, 5, 4, 3])), rows[[10, 0, 5, 4, 3]])


def test_kitti_files_written_in_blocks_are_the_whole_file_formatting(tmp_path, monkeypatch):
    import datasets.trajectory_io as trajectory_io

    poses = _poses(23)
    expected = "".join(" ".join(row) + "\n" for row in np.char.mod("%.12e", poses[:, :3, :].reshape(-1, 12)).tolist())
    monkeypatch.setattr(trajectory_io, "_KITTI_BLOCK_ROWS", 5)
    trajectory_io.write_kitti(tmp_path / "blocks.kitti", Trajectory(np.arange(23), poses))
    assert (tmp_path / "blocks.kitti").read_text() == expected
    np.testing.assert_allclose(trajectory_io.read_kitti(tmp_path / "blocks.kitti").poses, poses, atol=1e-9)
    trajectory_io.write_kitti(tmp_path / "empty.kitti", Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4))))
    assert (tmp_path / "empty.kitti").read_text() == "\n"


def test_a_run_with_ground_truth_reports_what_its_written_trajectory_scores(sim_run, tmp_path):
    """The ground truth is read and evaluated before the results are assembled: the figures are
    those of the trajectory the run writes, and the picture still shows the ground truth."""
    from datasets.trajectory_io import read_tum
    from slam.outputs import accuracy
    from slam.pipeline import run_odometry

    gt_path = sim_run / "ground_truth.tum"
    result = run_odometry(sim_run / "bag", tmp_path, ground_truth=gt_path, end_s=6.0)
    written = read_tum(tmp_path / "trajectory.tum")
    np.testing.assert_array_equal(written.stamps_ns, result.trajectory.stamps_ns)
    assert result.metrics == accuracy(result.trajectory, read_tum(gt_path))
    assert result.summary["ate_rmse_m"] == result.metrics["ate"]["rmse_m"]
    assert (tmp_path / "trajectory.png").stat().st_size > 0


def test_the_ground_truth_read_for_its_paired_poses_scores_as_the_whole_reference(tmp_path):
    """Only the reference poses paired with the scans become poses: the same pairs, the same figures
    to the bit, the same picture track; also where two scans compete for one reference stamp, ties
    of distance, and scans with no reference within the window."""
    from datasets.trajectory_io import read_tum, write_tum
    from slam.outputs import accuracy, ground_truth_in_odom
    from slam.pipeline import _evaluate

    rng = np.random.default_rng(5)
    t0 = 1_700_000_000_000_000_000
    ref = Trajectory(t0 + np.arange(4000) * 5_000_000, _poses(4000, seed=1), "map", "base_link")
    write_tum(tmp_path / "gt.tum", ref)
    stamps = t0 + np.sort(rng.choice(np.arange(0, 20_000_000_000, 1_000_000), 190, replace=False))
    stamps = np.unique(np.r_[stamps, t0 + 7_502_500_000, t0 + 7_503_000_000, t0 + 7_507_500_000,
                              t0 + 25_000_000_000])  # ties, two scans nearest one stamp, one out of reach
    est = Trajectory(stamps, _poses(len(stamps), seed=2), "odom", "base_link")
    whole = read_tum(tmp_path / "gt.tum")
    warnings = []
    metrics, xy = _evaluate(est, tmp_path / "gt.tum", warnings)
    assert warnings == []  # the file's body is the run's base
    assert metrics == accuracy(est, whole)
    np.testing.assert_array_equal(xy, ground_truth_in_odom(est, whole)[:, :2])


def test_the_ground_truth_table_is_let_go_before_the_figures_and_its_xy_aligned_in_blocks(tmp_path, monkeypatch):
    """While the figures are computed only the paired reference and the (N, 2) xy are held, not the
    (N,) stamps and (N, 7) values of the whole file; the xy aligned in blocks of 7 rows equals the
    whole-array alignment to the bit."""
    import tracemalloc

    from datasets.trajectory_io import read_tum, write_tum
    from slam import outputs, pipeline

    t0 = 1_700_000_000_000_000_000
    ref = Trajectory(t0 + np.arange(40_000) * 5_000_000, _poses(40_000, seed=1), "map", "base_link")
    write_tum(tmp_path / "gt.tum", ref)
    est = Trajectory(t0 + np.arange(2000) * 100_000_000 + 1_000_000, _poses(2000, seed=2), "odom", "base_link")
    held = []

    def measured(*args, call=pipeline.accuracy):
        held.append(tracemalloc.get_traced_memory()[0] - before)
        return call(*args)

    monkeypatch.setattr(pipeline, "accuracy", measured)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        metrics, xy = pipeline._evaluate(est, tmp_path / "gt.tum", [])
    finally:
        tracemalloc.stop()
    whole = read_tum(tmp_path / "gt.tum")
    assert held[0] < 40_000 * 64 // 2  # xy 640 kB and the 2000 paired poses 256 kB: the table (2.56 MB) is gone
    np.testing.assert_array_equal(xy, outputs.ground_truth_in_odom(est, whole)[:, :2])
    blocks = outputs.ground_truth_xy_in_odom(est, whole, whole.positions_xyz, block=7)
    np.testing.assert_array_equal(blocks, xy)
    assert metrics == outputs.accuracy(est, whole)


def test_an_adopted_trajectory_holds_the_arrays_it_is_given_read_only():
    stamps, poses = np.arange(5, dtype=np.int64), _poses(5)
    traj = Trajectory.adopt(stamps, poses, "odom", "imu_link")
    assert traj.stamps_ns is stamps and traj.poses is poses
    assert not poses.flags.writeable and not stamps.flags.writeable
    assert (traj.frame, traj.body, len(traj)) == ("odom", "imu_link", 5)
    with pytest.raises(ValueError, match="assignment destination is read-only"):
        traj.poses[0, 0, 0] = 2.0
    assert Trajectory(np.arange(5), _poses(5)).poses is not poses  # the constructor still copies


@pytest.mark.parametrize("stamps, poses, match", [
    (np.arange(4), _poses(8)[:4], "own their data"),                   # a view: its base stays writable
    (np.arange(4), _poses(4).astype(np.float32), "float64"),
    (np.arange(4, dtype=np.int32), _poses(4), "int64"),
    (np.arange(4), np.asfortranarray(_poses(4)), "C-contiguous"),
    (np.arange(4), _poses(4).reshape(4, 16).copy(), r"expected shape \(-1, 4, 4\), got \(4, 16\)"),
    (np.arange(3), _poses(4), "differ in length"),
])
def test_adopt_refuses_arrays_it_cannot_hold_as_they_are_and_leaves_them_writable(stamps, poses, match):
    with pytest.raises(ValueError, match=match):
        Trajectory.adopt(stamps, poses)
    assert stamps.flags.writeable and poses.flags.writeable


def test_the_imu_rate_trajectory_is_composed_in_blocks_exactly_and_held_without_a_copy():
    """Poses read back from the log's file, composed in blocks of 3 (the last one short) into the
    result: equal to the bit to composing them all at once; repeated stamps keep their first pose."""
    from slam.pipeline import ImuRatePoses, RunLog, _imu_rate_poses

    log = RunLog()
    log.imu_poses.BLOCK = log.imu_stamps.BLOCK = 4
    T_world_body = _poses(11, seed=7)
    stamps = np.array([0, 5, 5, 10, 15, 20, 20, 20, 25, 30, 35], np.int64)
    log.imu_stamps.extend(stamps[:, None])
    log.imu_poses.extend(T_world_body[:, :3].reshape(11, 12))
    T_odom_world, T_body_base = _poses(2, seed=8)
    keep = np.r_[True, np.diff(stamps) > 0]
    expected = T_odom_world @ T_world_body[keep] @ T_body_base
    np.testing.assert_array_equal(_imu_rate_poses(log.imu_poses, keep, T_odom_world, T_body_base, block=3), expected)
    # in blocks of 2 log rows: rows 6-7 (repeated stamps) keep none
    np.testing.assert_array_equal(_imu_rate_poses(log.imu_poses, keep, T_odom_world, T_body_base, block=2), expected)
    imu_rate = ImuRatePoses(log, T_odom_world, T_body_base, "base_link")
    for block in (2, 3):  # the blocks a file is written from: the same poses, none empty
        pieces = [(t.copy(), p.copy()) for t, p in imu_rate.blocks(block)]
        assert all(len(t) == len(p) > 0 for t, p in pieces)
        np.testing.assert_array_equal(np.concatenate([t for t, _ in pieces]), np.unique(stamps))
        np.testing.assert_array_equal(np.concatenate([p for _, p in pieces]), expected)
    traj = imu_rate.trajectory
    assert imu_rate.trajectory is traj  # built once
    np.testing.assert_array_equal(traj.stamps_ns, np.unique(stamps))
    np.testing.assert_array_equal(traj.poses, expected)
    assert traj.poses.flags.owndata and not traj.poses.flags.writeable
    np.testing.assert_array_equal(np.concatenate([p for _, p in imu_rate.blocks(3)]), expected)
    empty = ImuRatePoses(RunLog(), T_odom_world, T_body_base, "base_link")
    assert len(empty) == 0 and list(empty.blocks()) == [] and len(empty.trajectory) == 0


@pytest.mark.parametrize("count, block", [(0, 4), (3, 4), (8, 4), (11, 4)])
def test_the_map_written_in_blocks_is_the_header_and_the_float32_points_byte_for_byte(tmp_path, count, block):
    from datasets.pcd import read_pcd, write_pcd

    points = np.random.default_rng(count).normal(0, 30, (count, 3))
    write_pcd(tmp_path / "blocks.pcd", points, block=block)  # whole blocks, a short last one, none
    header = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
              f"COUNT 1 1 1\nWIDTH {count}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {count}\nDATA binary\n")
    assert (tmp_path / "blocks.pcd").read_bytes() == header.encode() + points.astype("<f4").tobytes()
    write_pcd(tmp_path / "whole.pcd", points, block=max(count, 1))
    assert (tmp_path / "blocks.pcd").read_bytes() == (tmp_path / "whole.pcd").read_bytes()
    cloud = read_pcd(tmp_path / "blocks.pcd")
    np.testing.assert_array_equal(np.column_stack([cloud["x"], cloud["y"], cloud["z"]]), points.astype(np.float32))


def test_the_map_and_picture_are_written_before_the_imu_rate_poses_exist_and_the_text_files_after(
        sim_run, tmp_path, monkeypatch):
    """One large thing at a time, in the calling thread: the picture's pixel arrays (they scale with
    the ground truth's length) never stack on the IMU-rate poses, nor one file's buffers on another's."""
    import threading

    from slam import pipeline

    calls = []
    for name in ("write_map_and_picture", "ImuRatePoses", "write_trajectory_files"):
        def recorded(*args, name=name, call=getattr(pipeline, name)):
            calls.append((name, threading.current_thread()))
            return call(*args)
        monkeypatch.setattr(pipeline, name, recorded)
    pipeline.run_odometry(sim_run / "bag", tmp_path, ground_truth=sim_run / "ground_truth.tum", end_s=3.0)
    here = threading.current_thread()
    assert calls == [("write_map_and_picture", here), ("ImuRatePoses", here), ("write_trajectory_files", here)]
    assert {p.name for p in tmp_path.iterdir()} >= {"map.pcd", "trajectory.png", "trajectory.tum", "trajectory.kitti",
                                                    "trajectory_imu_rate.tum", "biases.csv", "diagnostics.csv"}


def test_a_run_writes_its_imu_rate_file_without_composing_all_its_poses(sim_run, tmp_path, monkeypatch):
    """The IMU-rate file is written from the run log block by block: the whole (N, 4, 4) array (at
    200 Hz 92 MB an hour) is composed only when the result's trajectory_imu_rate is asked for, and
    the file is that trajectory's text to the byte."""
    from datasets.trajectory_io import write_tum
    from slam import pipeline

    composed = []

    def recorded(*args, call=pipeline._imu_rate_poses):
        composed.append(call(*args))
        return composed[-1]

    monkeypatch.setattr(pipeline, "_imu_rate_poses", recorded)
    result = pipeline.run_odometry(sim_run / "bag", tmp_path, end_s=3.0)
    assert composed == []
    traj = result.trajectory_imu_rate
    assert len(composed) == 1 and len(traj) > 10 * len(result.trajectory)  # 200 Hz IMU, 10 Hz scans
    write_tum(tmp_path / "whole.tum", traj)
    assert (tmp_path / "trajectory_imu_rate.tum").read_bytes() == (tmp_path / "whole.tum").read_bytes()


def test_the_imu_rate_file_written_from_the_log_holds_one_block_of_poses(tmp_path):
    """100k logged samples (12.8 MB of (4, 4) poses) written in blocks of 2048 log rows: what the
    allocation tracer sees at most is a few blocks' worth, and the text is write_tum's of the whole."""
    import tracemalloc

    from datasets.trajectory_io import write_tum, write_tum_blocks
    from slam.pipeline import ImuRatePoses, RunLog

    n = 100_000
    log = RunLog()
    log.imu_poses.BLOCK = log.imu_stamps.BLOCK = 4096
    log.imu_stamps.extend(1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64)[:, None] * 5_000_000)
    log.imu_poses.extend(_poses(n, seed=9)[:, :3].reshape(n, 12))
    T_odom_world, T_body_base = _poses(2, seed=10)
    imu_rate = ImuRatePoses(log, T_odom_world, T_body_base, "base_link")
    tracemalloc.start()
    try:
        write_tum_blocks(tmp_path / "blocks.tum", imu_rate.blocks(2048), imu_rate.frame, imu_rate.body)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < n * 128 // 4  # about 2 MB whatever n: the block's scratch arrays and its text
    write_tum(tmp_path / "whole.tum", imu_rate.trajectory)
    assert (tmp_path / "blocks.tum").read_bytes() == (tmp_path / "whole.tum").read_bytes()
