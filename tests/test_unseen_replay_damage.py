"""orchard-replay on a bag whose storage is damaged mid-stream. Before, its raw stream (ROS 2 bytes
published as stored) gave rosbags' words alone, 'cannot read message 35 (database disk image is
malformed)', naming neither the topic nor the time nor the chunk that the odometry's stream names,
nor what had gone out before it. Now the line is the reader's, followed by what was published."""

import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from datasets.bags import BagReader
from datasets.errors import DatasetError
from test_replay import free_port
from test_unseen_bag_storage_damage import (
    MALFORMED, _chunks, spoil, spoil_overflow_page, storage_file, write_bag,
)


def raw_refusal(bag) -> str:
    with pytest.raises(DatasetError) as refused:
        with BagReader(bag) as reader:
            for _ in reader.raw_messages(list(reader.topics)):
                pass
    return str(refused.value)


def damaged_row(tmp_path) -> Path:
    bag = write_bag(tmp_path / "run")
    spoil_overflow_page(storage_file(bag), "/points", 3)  # the 4th cloud, at 0.300 s
    return bag


def test_a_raw_db3_row_that_does_not_read_is_named_by_topic_and_time(tmp_path):
    bag = damaged_row(tmp_path)
    assert raw_refusal(bag) == (f"{bag}: cannot read message 35 (/points at 0.300 s: the bag is damaged: its row in "
                                f"run.db3 does not read ({MALFORMED}))")


def test_a_raw_compressed_message_that_does_not_decompress_is_named_by_topic_and_time(tmp_path):
    bag = write_bag(tmp_path / "run", compression="zstd")
    with sqlite3.connect(storage_file(bag)) as con:  # the 41st IMU message's zstd frame loses its magic number
        con.execute("UPDATE messages SET data = CAST(X'00000000' || substr(data, 5) AS BLOB) WHERE id = (SELECT messages.id FROM "
                    "messages JOIN topics ON topic_id = topics.id WHERE name = '/imu' ORDER BY timestamp LIMIT 1 OFFSET 40)")
    assert raw_refusal(bag) == (f"{bag}: cannot read message 45 (/imu at 0.400 s: the bag is damaged: its compressed "
                                "bytes do not decompress (Unable to decompress Zstandard data: Unknown frame descriptor))")


def test_a_raw_mcap_chunk_that_does_not_read_is_named_by_byte_topics_and_times(tmp_path):
    bag = write_bag(tmp_path / "run", storage="mcap", points=4000, scans=20)
    mcap = storage_file(bag)
    chunk = _chunks(mcap)[1]
    spoil(mcap, chunk.chunk_start_offset + 9 + 40 + len(chunk.compression) + 1, (2**63 - 1).to_bytes(8, "little"))
    assert raw_refusal(bag) == (f"{bag}: cannot read message 51 (the bag is damaged: the chunk at byte "
                                f"{chunk.chunk_start_offset} of run.mcap (/imu, /points at 0.410-0.850 s) does not read: "
                                "Truncated record at offset 9: expected 9223372036854775807 bytes, got 1170666.)")


def test_the_replay_of_a_damaged_bag_ends_with_the_line_and_what_it_published(tmp_path):
    bag = damaged_row(tmp_path)
    done = subprocess.run([sys.executable, "-c", "from datasets.cli import replay_main; replay_main()", str(bag),
                           "--wait", "0", "--rate", "10", "--listen", f"tcp/127.0.0.1:{free_port()}"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    # 31 IMU messages (0-0.300 s) and 3 clouds went out before the 4th cloud
    assert done.stderr.strip().splitlines() == [
        f"orchard-replay: error: {bag}: cannot read message 35 (/points at 0.300 s: the bag is damaged: its row in "
        f"run.db3 does not read ({MALFORMED})); the replay stopped there, 34 messages up to 0.300 s published"]
