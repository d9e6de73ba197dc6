"""The odometry's reader thread and fast decoders: the same results as the serial path, and a
failure while reading surfaces as the one-line error, never a hang."""

import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from datasets.errors import DatasetError
from datasets.prefetch import Prefetch
from slam.pipeline import run_odometry

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sim_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)  # the bag tests/test_odometry_pipeline.py uses


def test_prefetched_items_come_in_order_and_the_reader_stays_a_bounded_distance_ahead():
    made = []

    def source():
        for k in range(1000):
            made.append(k)
            yield k

    with Prefetch(source, depth=2, chunk=10) as items:
        first = next(items)
        time.sleep(0.3)  # the reader fills the queue and waits
        ahead = len(made)
        rest = list(items)
    assert [first, *rest] == list(range(1000))
    assert ahead <= 10 * (2 + 2)  # two queued chunks, one being built, the one handed over


def test_a_chunk_goes_at_once_after_an_item_marked_for_flushing():
    gate = threading.Event()

    def source():
        yield "imu"
        yield "scan"
        gate.wait(5.0)  # the reader is stuck after the scan: the scan must already be out
        yield "imu"

    with Prefetch(source, chunk=64, flush=lambda item: item == "scan") as items:
        assert [next(items), next(items)] == ["imu", "scan"]
        gate.set()
        assert list(items) == ["imu"]


def test_an_error_in_the_reader_is_raised_in_the_consumer_after_the_items_before_it():
    def source():
        yield 1
        yield 2
        raise DatasetError("bag.db3: cannot read message 3 (truncated)")

    got = []
    with pytest.raises(DatasetError, match=r"^bag\.db3: cannot read message 3 \(truncated\)$"):
        with Prefetch(source, chunk=1) as items:
            for item in items:
                got.append(item)
    assert got == [1, 2]


def test_leaving_early_stops_the_reader_thread():
    def source():
        k = 0
        while True:
            k += 1
            yield k

    before = threading.active_count()
    with Prefetch(source, depth=1, chunk=4) as items:
        assert next(items) == 1
    assert threading.active_count() == before


def test_fast_imu_and_odometry_decoding_is_bit_identical_to_the_generic_path(sim_run):
    from datasets.bags import BagReader
    from datasets.messages import CONVERTERS

    with BagReader(sim_run / "bag") as reader:
        fast = list(reader.records(["/imu", "/odom"], end_s=5.0))
        slow = [(t, CONVERTERS[reader.msgtype_of(t)][1](m)) for t, _, m in reader.messages(["/imu", "/odom"], end_s=5.0)]
    assert len(fast) == len(slow) > 1000
    for (topic, a), (topic_b, b) in zip(fast, slow):
        assert topic == topic_b and a.stamp_ns == b.stamp_ns and a.frame == b.frame
        if topic == "/imu":
            assert np.array_equal(a.gyro, b.gyro) and np.array_equal(a.accel, b.accel)
        else:
            assert a.child_frame == b.child_frame and np.array_equal(a.T_odom_base, b.T_odom_base)
            assert np.array_equal(a.linear_mps, b.linear_mps) and np.array_equal(a.angular_radps, b.angular_radps)


def test_the_threaded_run_gives_the_serial_runs_trajectory(sim_run):
    from slam.config import IcpConfig, OdometryConfig

    # One ICP thread: KISS-ICP's parallel sums (first registration) vary in the last bits between runs.
    config = OdometryConfig(icp=IcpConfig(threads=1))
    gt = sim_run / "ground_truth.tum"
    threaded = run_odometry(sim_run / "bag", end_s=8.0, config=config, ground_truth=gt)
    serial = run_odometry(sim_run / "bag", end_s=8.0, config=config, read_ahead_chunks=0, ground_truth=gt)
    assert len(threaded.trajectory) == len(serial.trajectory) > 70
    assert np.abs(threaded.trajectory.poses - serial.trajectory.poses).max() < 1e-9
    assert np.abs(threaded.trajectory_imu_rate.poses - serial.trajectory_imu_rate.poses).max() < 1e-9
    np.testing.assert_array_equal(threaded.diagnostics["correspondences"], serial.diagnostics["correspondences"])
    assert threaded.metrics["ate"]["rmse_m"] < 0.05
    stages = threaded.summary["stage_cpu_s"]
    assert stages["decode"] > 0 and stages["registration"] > 0 and serial.summary["stage_cpu_s"]["decode"] > 0


def test_the_reader_thread_pairs_the_scans_with_their_imu_and_checks_the_gyro_units(sim_run, monkeypatch):
    from slam.gyro_units import GyroUnitsCheck
    from slam.pipeline import ScanSync

    threads = set()
    for cls, name in ((ScanSync, "add_imu"), (ScanSync, "_release"), (GyroUnitsCheck, "see")):
        def spy(*args, _original=getattr(cls, name), _name=name, **kwargs):
            threads.add((_name, threading.current_thread().name))
            return _original(*args, **kwargs)
        monkeypatch.setattr(cls, name, spy)
    result = run_odometry(sim_run / "bag", end_s=3.0)
    assert threads == {("add_imu", "prefetch"), ("_release", "prefetch"), ("see", "prefetch")}
    assert result.summary["stage_cpu_s"]["stream"] > 0 and len(result.trajectory) > 25


def _broken_copy(sim_run, tmp_path) -> Path:
    """The 20 s bag with its 30th point cloud cut to 100 bytes."""
    import shutil

    bag = tmp_path / "broken"
    shutil.copytree(sim_run / "bag", bag)
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        (topic_id,) = con.execute("SELECT id FROM topics WHERE name = '/points'").fetchone()
        (msg_id,) = con.execute("SELECT id FROM messages WHERE topic_id = ? ORDER BY timestamp LIMIT 1 OFFSET 29",
                                (topic_id,)).fetchone()
        con.execute("UPDATE messages SET data = substr(data, 1, 100) WHERE id = ?", (msg_id,))
    return bag


# the reader's line: the message's topic and time, then the deserialiser's own words (they are the library's)
BROKEN_MESSAGE = ("cannot read message 756 (/points at 2.900 s: Could not deserialize 'sensor_msgs/msg/PointCloud2': "
                  "unpack_from requires a buffer of at least 100 bytes for unpacking 4 bytes at offset 96 "
                  "(actual buffer size is 96))")


def test_a_message_broken_mid_bag_stops_the_run_with_the_readers_error(sim_run, tmp_path):
    bag = _broken_copy(sim_run, tmp_path)
    with pytest.raises(DatasetError) as refused:
        run_odometry(bag)
    assert str(refused.value) == f"{bag}: {BROKEN_MESSAGE}"


def test_the_command_reports_a_broken_message_in_one_line_and_exits(sim_run, tmp_path):
    exe = Path(sys.executable).parent / "orchard-odometry"
    bag = _broken_copy(sim_run, tmp_path)
    done = subprocess.run([str(exe), str(bag), "-o", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()  # the 29 scans before it are kept (tests/test_unseen_partial_results.py)
    assert lines == [f"orchard-odometry: error: {bag}: {BROKEN_MESSAGE}; the results up to 2.900 s are in {tmp_path / 'out'}"]


def test_the_run_log_keeps_rows_across_blocks_in_order():
    from slam.pipeline import _Columns

    cols = _Columns(3)
    cols.BLOCK = 4
    rows = np.arange(33, dtype=float).reshape(11, 3)
    cols.append(rows[0])
    cols.extend(rows[1:7])
    cols.extend(rows[7:])
    np.testing.assert_array_equal(cols.array, rows)
    np.testing.assert_array_equal(cols.take(np.array([10, 0, 5, 4])), rows[[10, 0, 5, 4]])
