"""ROS 2 storage files whose bytes do not read. Before: sqlite's 'database disk image is malformed'
at open as 'truncated or corrupt sqlite3 database (Cannot open database PATH: ...)', naming neither
the part that does not read nor where; a row whose bytes do not read mid-stream as 'cannot read
message 166 (database disk image is malformed)'; an MCAP chunk that does not read or decompress as
'cannot read message 1 (Python int too large to convert to C ssize_t)' or a ZstdError traceback (an
internal error of the commands); an MCAP summary that does not read as rosbags' decode line ("'utf-8'
codec can't decode byte 0xff ...", 'MemoryError'). Now each is one line naming the file, the topic
and time where the storage gives them, and the damaged part, and the commands end with it, exit 1."""

import json
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.records import ImuSample, LidarScan
from test_unseen_bag_corruption import refusal

T0_NS = 1_700_000_000_000_000_000
MALFORMED = "database disk image is malformed"


def write_bag(path, storage="sqlite3", compression=None, points=2000, scans=10):
    """1 s of IMU at 100 Hz and point clouds of `points` points at 10 Hz (64 kB each with 2000 points,
    beyond one sqlite page: stored on overflow pages)."""
    rng = np.random.default_rng(3)
    with BagWriter(path, storage=storage, compression=compression, lidar_layout="ouster") as writer:
        for i in range(100):
            writer.write("/imu", ImuSample(T0_NS + i * 10_000_000, (0.0, 0.0, 0.1), (0.0, 0.0, 9.81), "imu_link"))
            if i % (100 // scans) == 0:
                stamp = T0_NS + i * 10_000_000
                writer.write("/points", LidarScan(stamp, rng.uniform(-20, 20, (points, 3)),
                                                  stamp + np.sort(rng.integers(0, 99_000_000, points)), "lidar_link",
                                                  True, rng.uniform(0, 255, points).astype(np.float32),
                                                  np.arange(points) % 16))
    return path


def storage_file(bag) -> Path:
    return next(p for p in Path(bag).iterdir() if p.suffix in (".db3", ".mcap"))


def spoil(path: Path, at: int, data: bytes) -> None:
    raw = bytearray(path.read_bytes())
    raw[at:at + len(data)] = data
    path.write_bytes(bytes(raw))


# 1. sqlite3: a row, the messages table, the time index, a file cut off.
def _row_data(db: Path, topic: str, offset: int) -> bytes:
    with sqlite3.connect(db) as con:
        return con.execute("SELECT data FROM messages JOIN topics ON topic_id = topics.id WHERE name = ? "
                           "ORDER BY timestamp LIMIT 1 OFFSET ?", (topic, offset)).fetchone()[0]


def spoil_overflow_page(db: Path, topic: str, offset: int) -> None:
    """The next-page pointer of an overflow page in the middle of the row's bytes set past the file's end:
    sqlite reads the table, and fails on that row's bytes only."""
    data, raw = _row_data(db, topic, offset), db.read_bytes()
    page = int.from_bytes(raw[16:18], "big")
    at = raw.index(data[len(data) // 2: len(data) // 2 + 64])
    if at // page != (at + 64) // page:  # straddles two pages: the piece after it
        at = raw.index(data[len(data) // 2 + 128: len(data) // 2 + 192])
    spoil(db, at // page * page, b"\xff\xff\xff\xff")


def test_a_db3_row_whose_bytes_do_not_read_is_named_by_topic_and_time(tmp_path):
    bag = write_bag(tmp_path / "run")
    spoil_overflow_page(storage_file(bag), "/points", 3)
    # the 4th cloud, at 0.300 s: 31 IMU messages and 3 clouds before it
    assert refusal(bag) == (f"{bag}: cannot read message 35 (/points at 0.300 s: the bag is damaged: its row in run.db3 "
                            f"does not read ({MALFORMED}))")


def spoil_leaf_page(db: Path) -> None:
    """The header of the table page holding the 61st IMU message zeroed: no longer a table page."""
    raw, data = db.read_bytes(), _row_data(db, "/imu", 60)
    page = int.from_bytes(raw[16:18], "big")
    spoil(db, raw.index(data) // page * page, b"\x00" * 8)


# the page holds messages 34 on: 30 IMU messages and 3 clouds before it read
MESSAGES_TABLE = ("cannot read as a ROS 2 bag: the bag is damaged: the messages of run.db3 do not read past the 33rd "
                  f"(/imu at 0.290 s after the first): {MALFORMED}")


def test_a_db3_whose_messages_table_does_not_read_names_the_last_message_that_reads(tmp_path):
    bag = write_bag(tmp_path / "run", points=50)  # rows held on the table's own pages
    spoil_leaf_page(storage_file(bag))
    assert refusal(bag) == f"{bag}: {MESSAGES_TABLE}"


def test_a_db3_whose_time_index_does_not_read_is_named_so(tmp_path):
    bag = write_bag(tmp_path / "run", points=50)
    db = storage_file(bag)
    with sqlite3.connect(db) as con:
        (root,) = con.execute("SELECT rootpage FROM sqlite_master WHERE name = 'timestamp_idx'").fetchone()
    page = int.from_bytes(db.read_bytes()[16:18], "big")
    spoil(db, (root - 1) * page, b"\x00" * 8)
    assert refusal(bag) == (f"{bag}: cannot read as a ROS 2 bag: the bag is damaged: the time index of the messages "
                            f"of run.db3 does not read: {MALFORMED}")


def test_a_db3_cut_off_gives_its_size_and_the_one_its_header_gives(tmp_path):
    bag = write_bag(tmp_path / "run")
    db = storage_file(bag)
    size = db.stat().st_size
    db.write_bytes(db.read_bytes()[: size // 2])
    assert refusal(bag) == (f"{bag}: cannot read as a ROS 2 bag: the bag is damaged: run.db3 is cut off: {size // 2} "
                            f"of the {size} bytes its header gives")


def test_a_compressed_message_that_does_not_decompress_is_named_by_topic_and_time(tmp_path):
    bag = write_bag(tmp_path / "run", compression="zstd")
    with sqlite3.connect(storage_file(bag)) as con:  # the 41st IMU message's zstd frame loses its magic number
        con.execute("UPDATE messages SET data = CAST(X'00000000' || substr(data, 5) AS BLOB) WHERE id = (SELECT messages.id FROM "
                    "messages JOIN topics ON topic_id = topics.id WHERE name = '/imu' ORDER BY timestamp LIMIT 1 OFFSET 40)")
    assert refusal(bag) == (f"{bag}: cannot read message 45 (/imu at 0.400 s: the bag is damaged: its compressed bytes "
                            "do not decompress (Unable to decompress Zstandard data: Unknown frame descriptor))")


# 2. MCAP: a chunk, the summary.
def _chunks(mcap: Path) -> list:
    from rosbags.rosbag2.storage_mcap import McapReader

    reader = McapReader(mcap)
    reader.open()
    chunks = list(reader.chunks)
    reader.close()
    return chunks


def test_an_mcap_chunk_that_does_not_read_is_named_by_byte_topics_and_times(tmp_path):
    bag = write_bag(tmp_path / "run", storage="mcap", points=4000, scans=20)
    mcap = storage_file(bag)
    chunks = _chunks(mcap)
    assert len(chunks) == 3
    chunk = chunks[1]
    first_record = chunk.chunk_start_offset + 9 + 40 + len(chunk.compression)
    spoil(mcap, first_record + 1, (2**63 - 1).to_bytes(8, "little"))  # its first record's length
    assert refusal(bag) == (f"{bag}: cannot read message 51 (the bag is damaged: the chunk at byte "
                            f"{chunk.chunk_start_offset} of run.mcap (/imu, /points at 0.410-0.850 s) does not read: "
                            "Truncated record at offset 9: expected 9223372036854775807 bytes, got 1170666.)")


def mcap_copy(src: Path, dst: Path, zstd: bool = False) -> Path:
    """The bag `src` written again as MCAP at `dst`, with zstd chunks (as `ros2 bag record` compresses
    them) when `zstd`."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    writer = Writer(dst, version=8, storage_plugin=StoragePlugin.MCAP)
    if zstd:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with Reader(src) as reader, writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
                                             serialization_format=c.ext.serialization_format,
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            writer.write(conns[conn.id], stamp, raw)
    return dst


def test_an_mcap_chunk_that_does_not_decompress_is_named_by_byte_topics_and_times(tmp_path):
    bag = mcap_copy(write_bag(tmp_path / "plain", storage="mcap", points=4000, scans=20), tmp_path / "run", zstd=True)
    mcap = storage_file(bag)
    chunk = _chunks(mcap)[1]
    assert chunk.compression == "zstd"
    spoil(mcap, chunk.chunk_start_offset + 9 + 40 + len(chunk.compression), b"\x00" * 4)  # the zstd frame's magic
    assert refusal(bag) == (f"{bag}: cannot read message 51 (the bag is damaged: the chunk at byte "
                            f"{chunk.chunk_start_offset} of run.mcap (/imu, /points at 0.410-0.850 s) does not "
                            "decompress: Unable to decompress Zstandard data: Unknown frame descriptor)")


def test_an_mcap_summary_that_does_not_read_is_named_so(tmp_path):
    bag = write_bag(tmp_path / "run", storage="mcap")
    mcap = storage_file(bag)
    spoil(mcap, mcap.read_bytes().rindex(b"/imu") + 1, b"\xff")  # the summary's channel record of /imu
    assert refusal(bag) == (f"{bag}: cannot read as a ROS 2 bag: the bag is damaged: the summary at the end of run.mcap "
                            "(its topics and chunks) does not read: 'utf-8' codec can't decode byte 0xff in position 1: "
                            "invalid start byte")


def test_an_intact_zstd_chunked_mcap_reads_every_message(tmp_path):
    bag = mcap_copy(write_bag(tmp_path / "plain", storage="mcap", points=4000, scans=20), tmp_path / "run", zstd=True)
    with BagReader(bag) as reader:
        counts = {}
        for topic, _ in reader.records(list(reader.topics)):
            counts[topic] = counts.get(topic, 0) + 1
    assert counts == {"/imu": 100, "/points": 20}


# 3. The commands end with the one line; what the -o folder held stays.
def _run(command: str, bag: Path, out: Path) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).parent / command
    args = [str(exe), str(bag), "-o", str(out)] if command == "orchard-odometry" else [str(exe), str(bag)]
    return subprocess.run(args, capture_output=True, text=True, timeout=300)


def _messages_table(tmp_path):
    bag = write_bag(tmp_path / "run", points=50)
    spoil_leaf_page(storage_file(bag))
    return bag, MESSAGES_TABLE


def _mcap_summary(tmp_path):
    bag = write_bag(tmp_path / "run", storage="mcap")
    mcap = storage_file(bag)
    spoil(mcap, mcap.read_bytes().rindex(b"/imu") + 1, b"\xff")
    return bag, ("cannot read as a ROS 2 bag: the bag is damaged: the summary at the end of run.mcap (its topics and "
                 "chunks) does not read: 'utf-8' codec can't decode byte 0xff in position 1: invalid start byte")


@pytest.mark.parametrize("damage", [_messages_table, _mcap_summary])
@pytest.mark.parametrize("command", ["orchard-info", "orchard-odometry"])
def test_commands_end_with_the_one_line_on_a_damaged_storage_file(tmp_path, command, damage):
    bag, line = damage(tmp_path)
    done = _run(command, bag, tmp_path / "out")
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [f"{command}: error: {bag}: {line}"]


@pytest.fixture(scope="module")
def sim_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)  # the bag tests/test_odometry_pipeline.py uses


def test_odometry_stopped_by_a_row_that_does_not_read_names_it_and_keeps_the_users_files(sim_run, tmp_path):
    bag = tmp_path / "broken"
    shutil.copytree(sim_run / "bag", bag)
    spoil_overflow_page(storage_file(bag), "/points", 29)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("the user's own file\n")
    done = _run("orchard-odometry", bag, out)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"orchard-odometry: error: {bag}: cannot read message 756 (/points at 2.900 s: the bag is damaged: its row in "
        f"bag.db3 does not read ({MALFORMED})); the results up to 2.900 s are in {out}"]
    assert {"notes.txt", "trajectory.tum", "summary.json"} <= {p.name for p in out.iterdir()}  # the user's file stays
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["stopped_at_s"] == pytest.approx(2.9, abs=0.01)
