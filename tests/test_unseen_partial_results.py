"""A bag whose storage stops reading mid-stream: the runs keep what they read. Before, orchard-odometry and
orchard-map on the 20 s bag with its 100th point cloud's row damaged said 'cannot read message 2576 (/points at
9.900 s: the bag is damaged: ...)' and wrote nothing: 9.9 s of odometry lost. Now the stream ends at the damage
as at a bag's end, the results of the part that read are written (summary.json with "complete": false, the
stamp of the last pose and the error), and the line says where they are, exit 1. Every pose before the last
is the intact bag's to the bit; the last scan lacks the IMU samples logged after the damage. The map of a
stopped run goes through the grid pass of a whole one, bounded by the last pose (`grid_pass(end_ns=...)`): its
cells are those of the intact bag mapped with the same poses. Several bags, one of them stopped: the bags before it and
its part up to the damage are joined into one map (the loop closure's keyframes read it up to its last pose too),
later bags are not read, and the line says what the map covers."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from slam.errors import PartialRunError
from slam.pipeline import run_odometry
from test_unseen_bag_storage_damage import MALFORMED, mcap_copy, spoil_overflow_page, storage_file

ODOMETRY_FILES = ["biases.csv", "config.yaml", "diagnostics.csv", "map.pcd", "notes.txt", "summary.json",
                  "trajectory.kitti", "trajectory.png", "trajectory.tum", "trajectory_imu_rate.tum"]


@pytest.fixture(scope="module")
def sim_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)  # the bag tests/test_odometry_pipeline.py uses


@pytest.fixture(scope="module")
def intact(sim_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("intact")
    run_odometry(sim_run / "bag", out)
    return out


def damaged(sim_run, tmp_path, cloud: int) -> Path:
    """The 20 s bag (10 Hz clouds) with the row of cloud `cloud` (from 0) not reading."""
    bag = tmp_path / "broken"
    shutil.copytree(sim_run / "bag", bag)
    spoil_overflow_page(storage_file(bag), "/points", cloud)
    return bag


def damaged_mcap(sim_run, tmp_path) -> tuple[Path, object]:
    """An MCAP copy of the 20 s bag (chunks of about 0.3 s) whose chunk from 9.8 s does not read, and that chunk."""
    from test_unseen_bag_storage_damage import _chunks, spoil

    bag = mcap_copy(sim_run / "bag", tmp_path / "run")
    mcap = storage_file(bag)
    chunk = next(c for c in _chunks(mcap) if c.message_start_time - 1_700_000_000_000_000_000 == 9_800_000_000)
    spoil(mcap, chunk.chunk_start_offset + 9 + 40 + len(chunk.compression) + 1, (2**63 - 1).to_bytes(8, "little"))
    return bag, chunk


def run(command: str, bag: Path, out: Path) -> subprocess.CompletedProcess:
    out.mkdir()
    (out / "notes.txt").write_text("the user's own file\n")
    return subprocess.run([str(Path(sys.executable).parent / command), str(bag), "-o", str(out)],
                          capture_output=True, text=True, timeout=600)


def damage_line(bag: Path) -> str:
    return (f"{bag}: cannot read message 2576 (/points at 9.900 s: the bag is damaged: its row in bag.db3 does not "
            f"read ({MALFORMED}))")


def rows(path: Path) -> list[str]:
    return [line for line in path.read_text().splitlines() if not line.startswith("#")]


def test_odometry_stopped_by_damage_writes_the_part_that_read_and_says_where(sim_run, intact, tmp_path):
    bag, out = damaged(sim_run, tmp_path, 99), tmp_path / "out"
    done = run("orchard-odometry", bag, out)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"orchard-odometry: error: {damage_line(bag)}; the results up to 9.900 s are in {out}"]
    assert sorted(p.name for p in out.iterdir()) == ODOMETRY_FILES
    summary = json.loads((out / "summary.json").read_text())
    assert summary["command"] == "orchard-odometry" and summary["complete"] is False
    assert summary["stopped_at_s"] == pytest.approx(9.8999, abs=1e-4)  # the last sweep's end
    assert summary["error"] == damage_line(bag) and summary["scans"] == 99
    # 99 of the intact run's 200 scans; all but the last pose to the bit
    partial, whole = rows(out / "trajectory.tum"), rows(intact / "trajectory.tum")
    assert len(partial) == 99 and len(whole) == 200
    assert partial[:98] == whole[:98]
    a, b = (np.array(r[98].split(), float) for r in (partial, whole))
    assert a[0] == b[0] and np.linalg.norm(a[1:4] - b[1:4]) < 0.01
    # at IMU rate: the intact run's rows up to the last pose, those before the last sweep to the bit
    # (measured 1974 rows, the last sweep's 21 differ)
    imu_partial, imu_whole = rows(out / "trajectory_imu_rate.tum"), rows(intact / "trajectory_imu_rate.tum")
    whole_s = np.array([float(r.split()[0]) for r in imu_whole])
    assert np.median(np.diff(whole_s)) == pytest.approx(0.005, rel=0.01)  # the 200 Hz IMU, to the last pose
    assert whole_s[-1] == pytest.approx(float(whole[-1].split()[0]), abs=0.005)
    last_s, before_last_s = (float(r.split()[0]) for r in (partial[98], partial[97]))
    assert len(imu_partial) == np.count_nonzero(whole_s <= last_s + 1e-6)
    same = np.count_nonzero(whole_s <= before_last_s + 1e-6)
    assert imu_partial[:same] == imu_whole[:same] and len(imu_partial) > same and imu_partial[same] != imu_whole[same]
    assert rows(out / "biases.csv")[:99] == rows(intact / "biases.csv")[:99]  # header and 98 rows


def test_the_library_raises_the_readers_line_with_the_run_up_to_the_damage(sim_run, intact, tmp_path):
    bag = damaged(sim_run, tmp_path, 99)
    with pytest.raises(PartialRunError) as stopped:
        run_odometry(bag)
    assert str(stopped.value) == damage_line(bag)  # no folder: no word of one
    result = stopped.value.result
    assert len(result.trajectory) == 99 and result.summary["complete"] is False
    assert str(stopped.value.cause) == damage_line(bag)


def test_damage_before_any_scan_is_registered_writes_nothing(sim_run, tmp_path):
    bag, out = damaged(sim_run, tmp_path, 1), tmp_path / "out"  # the first scan only fills the map
    done = run("orchard-odometry", bag, out)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"orchard-odometry: error: {bag}: cannot read message 28 (/points at 0.100 s: the bag is damaged: its row in "
        f"bag.db3 does not read ({MALFORMED}))"]
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_map_stopped_by_damage_maps_the_poses_that_read(sim_run, tmp_path):
    bag, out = damaged(sim_run, tmp_path, 99), tmp_path / "out"
    done = run("orchard-map", bag, out)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"orchard-map: error: {damage_line(bag)}; the results up to 9.900 s are in {out}"]
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(ODOMETRY_FILES + ["map.yaml", "map.pgm", "map_clean.yaml", "map_clean.pgm", "map.png",
                                             "map_evidence.npz"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["command"] == "orchard-map" and summary["complete"] is False
    assert summary["error"] == damage_line(bag) and summary["stopped_at_s"] == pytest.approx(9.8999, abs=1e-4)
    assert summary["odometry"]["scans"] == 99
    assert summary["scans_mapped"] == 98  # every cloud within the poses' span (the first sweep starts before it)
    assert summary["occupied_cells"] > 1000
    assert "mapping:" in (out / "config.yaml").read_text()  # the map's settings, not the odometry's


def test_an_mcap_chunk_that_does_not_read_ends_the_run_before_it(sim_run, intact, tmp_path):
    bag, chunk = damaged_mcap(sim_run, tmp_path)
    out = tmp_path / "out"
    with pytest.raises(PartialRunError) as stopped:
        run_odometry(bag, out)
    assert str(stopped.value) == (
        f"{bag}: cannot read message 2549 (the bag is damaged: the chunk at byte {chunk.chunk_start_offset} of "
        "run.mcap (/imu, /odom, /points at 9.800-10.100 s) does not read: Truncated record at offset 9: expected "
        f"9223372036854775807 bytes, got 1542641.); the results up to 9.800 s are in {out}")
    partial, whole = rows(out / "trajectory.tum"), rows(intact / "trajectory.tum")
    assert len(partial) == 98 and partial[:97] == whole[:97]  # the scans before the chunk's
    assert json.loads((out / "summary.json").read_text())["complete"] is False


def poses_before(sim_run, up_to_s: float):
    """The ground-truth base poses up to `up_to_s` s after the bag's first message, and T_base_lidar."""
    from datasets.bags import BagReader
    from datasets.records import Trajectory
    from datasets.trajectory_io import read_tum
    from slam.config import OdometryConfig
    from slam.lidar_grid import lidar_extrinsics

    truth = read_tum(sim_run / "ground_truth.tum")
    with BagReader(sim_run / "bag") as reader:
        keep = truth.stamps_ns <= reader.start_ns + round(up_to_s * 1e9)
    T_base_lidar, _ = lidar_extrinsics(sim_run / "bag", "/points", "base_link", OdometryConfig())
    return Trajectory(truth.stamps_ns[keep], truth.poses[keep], truth.frame), T_base_lidar


def grid_cells(bag, trajectory, T_base_lidar, workers: int, end_ns=None):
    from mapping.builder import MapBuilder
    from slam.lidar_grid import grid_pass

    builder = MapBuilder(frame=trajectory.frame)
    done = grid_pass(bag, "/points", trajectory, T_base_lidar, builder, 0.5, False, workers=workers, end_ns=end_ns)
    return done, builder.grid().data, builder.hit_counts()


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_the_grid_pass_bounded_by_the_last_pose_maps_a_damaged_bag_as_the_intact_one(sim_run, tmp_path, storage):
    if storage == "sqlite3":  # cloud 99 (9.9 s) does not read; the poses end before it, as the odometry's
        bag, up_to_s = damaged(sim_run, tmp_path, 99), 9.8999
    else:  # the chunk from 9.8 s does not read
        bag, up_to_s = damaged_mcap(sim_run, tmp_path)[0], 9.7999
    trajectory, T_base_lidar = poses_before(sim_run, up_to_s)
    _, whole_cells, whole_hits = grid_cells(sim_run / "bag", trajectory, T_base_lidar, workers=1)
    for workers in (1, 2):  # the damage lies within the bound (the last pose + 0.5 s) either way
        done, cells, hits = grid_cells(bag, trajectory, T_base_lidar, workers, end_ns=trajectory.stamps_ns[-1])
        assert done.workers == workers and len(done.scans) == (99 if storage == "sqlite3" else 98)  # all before it
        np.testing.assert_array_equal(cells, whole_cells)
        np.testing.assert_array_equal(hits, whole_hits)


def keyframes_of(bag, trajectory, T_base_lidar, end_ns=None):
    from slam.keyframes import KeyframeConfig, build_keyframes

    return build_keyframes(bag, "/points", trajectory, T_base_lidar, KeyframeConfig(), end_ns=end_ns)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_the_keyframes_bounded_by_the_last_pose_read_a_damaged_bag_as_the_intact_one(sim_run, tmp_path, storage):
    from datasets.errors import DatasetError

    if storage == "sqlite3":
        bag, up_to_s = damaged(sim_run, tmp_path, 99), 9.8999
    else:
        bag, up_to_s = damaged_mcap(sim_run, tmp_path)[0], 9.7999
    trajectory, T_base_lidar = poses_before(sim_run, up_to_s)
    whole = keyframes_of(sim_run / "bag", trajectory, T_base_lidar)
    with pytest.raises(DatasetError, match="the bag is damaged"):  # unbounded, the damage is met
        keyframes_of(bag, trajectory, T_base_lidar)
    cut = keyframes_of(bag, trajectory, T_base_lidar, end_ns=int(trajectory.stamps_ns[-1]))
    assert len(cut) == len(whole) == 3  # 0, 4.8 and 7.4 s
    np.testing.assert_array_equal(cut.stamps_ns, whole.stamps_ns)
    np.testing.assert_array_equal(cut.poses, whole.poses)
    for a, b in zip(cut.clouds, whole.clouds):
        np.testing.assert_array_equal(a, b)


def test_keyframes_bounded_past_the_damage_name_it(sim_run, tmp_path):
    from datasets.errors import DatasetError

    bag = damaged(sim_run, tmp_path, 50)  # 5.0 s: within poses that run to 9.9 s
    trajectory, T_base_lidar = poses_before(sim_run, 9.8999)
    with pytest.raises(DatasetError, match="cannot read message .* at 5.000 s"):
        keyframes_of(bag, trajectory, T_base_lidar, end_ns=int(trajectory.stamps_ns[-1]))


def test_several_bags_one_stopped_by_damage_are_mapped_up_to_it_and_the_line_says_what_the_map_covers(sim_run,
                                                                                                    tmp_path):
    from datasets.trajectory_io import read_tum

    bag, truth = damaged(sim_run, tmp_path, 99), str(sim_run / "ground_truth.tum")
    out = tmp_path / "out"
    out.mkdir()
    done = subprocess.run([str(Path(sys.executable).parent / "orchard-map"), str(sim_run / "bag"), str(bag),
                           "-o", str(out), "--ground-truth", truth, "--ground-truth", truth],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"orchard-map: error: {damage_line(bag)}; the map in {out} covers the bag before it and this one up to "
        f"9.900 s"]
    assert {"map.pgm", "map.yaml", "loop_closures.csv", "trajectory_session0.tum", "trajectory_session1.tum",
            "session0", "session1", "summary.json"} <= {p.name for p in out.iterdir()}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["command"] == "orchard-map" and summary["complete"] is False
    assert summary["stopped_session"] == 1 and summary["error"] == damage_line(bag)
    assert summary["stopped_at_s"] == pytest.approx(9.8999, abs=1e-4)
    assert [s["scans"] for s in summary["sessions"]] == [200, 99]
    session = json.loads((out / "session1" / "summary.json").read_text())
    assert session["complete"] is False and session["scans"] == 99
    # the stopped session is mapped up to its last pose, put by the loop closure onto the whole drive's
    whole, cut = read_tum(out / "trajectory_session0.tum"), read_tum(out / "trajectory_session1.tum")
    assert len(whole) == 200 and len(cut) == 99
    np.testing.assert_array_equal(cut.stamps_ns, whole.stamps_ns[:99])
    assert np.linalg.norm(cut.positions_xyz - whole.positions_xyz[:99], axis=1).max() < 0.02  # the same drive: 6 mm
    lc = summary["loop_closure"]
    assert lc["sessions"] == 2 and lc["accepted"] >= 2 and lc["false_accepted"] == 0
    assert max(lc["ate_loop_closed_m"]) < 0.03  # 1.2 / 1.1 cm
    assert summary["scans_mapped"] == 199 + 98  # each scan within the poses' span, as the single bag's map


def test_the_line_of_a_stopped_multi_bag_map_names_the_bags_it_covers(tmp_path):
    from slam.map_sessions import _covered

    summary = {"stopped_at_s": 2.9}
    assert _covered(summary, 0, 2, tmp_path) == f"the map in {tmp_path} covers this bag up to 2.900 s; the bag after " \
                                                 "it was not read"
    assert _covered(summary, 2, 4, tmp_path) == f"the map in {tmp_path} covers the 2 bags before it and this one up " \
                                                 "to 2.900 s; the bag after it was not read"
    assert _covered(summary, 1, 4, tmp_path).endswith("; the 2 after it were not read")
