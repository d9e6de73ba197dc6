"""Corrupted bags that rosbags reads wrongly or refuses without saying what is wrong. Before: a
ROS 2 bag whose storage file disagrees with metadata.yaml on a topic (its type hash, its name, its
row count) was read without that topic's missing messages and without a word; a ROS 1 message whose
record disagrees with the index failed with 'cannot read message N (AssertionError)'; a stored
message definition that does not parse was refused with the whole definition pasted in, one whose
type hash differs with the two hashes and no topic. A ROS 1 index whose connection record is damaged
was not rebuilt from the intact chunks, and was named as a Python tuple; a ROS 2 message that does not
deserialise named no topic. Now each is one line naming the topic and what is wrong (or the damaged
ROS 1 index is rebuilt, with a note), and the commands end with it, exit 1."""

import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.errors import DatasetError
from datasets.records import ImuSample, WheelOdometry
from datasets.transforms import from_xyz_rpy

T0_NS = 1_700_000_000_000_000_000


def write_bag(path, fmt="ros2", storage="sqlite3"):
    """1 s of IMU at 100 Hz and wheel odometry at 10 Hz."""
    with BagWriter(path, fmt=fmt, storage=storage) as writer:
        for i in range(100):
            writer.write("/imu", ImuSample(T0_NS + i * 10_000_000, (0.0, 0.0, 0.1), (0.0, 0.0, 9.81), "imu_link"))
            if i % 10 == 0:
                writer.write("/odom", WheelOdometry(T0_NS + i * 10_000_000, from_xyz_rpy(0.01 * i, 0, 0, 0, 0, 0),
                                                    [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], "odom", "base_link"))
    return path


def edit_db3(bag, sql, *args):
    with sqlite3.connect(next(Path(bag).glob("*.db3"))) as con:
        con.execute(sql, args)


def refusal(path) -> str:
    with pytest.raises(DatasetError) as refused:
        with BagReader(path) as bag:
            for _ in bag.records(list(bag.topics)):
                pass
    return str(refused.value)


# 1. ROS 2: metadata.yaml's topics against the storage file's.
def test_a_topic_whose_type_hash_differs_in_the_db3_is_refused_not_left_out(tmp_path):
    bag = write_bag(tmp_path / "run")
    edit_db3(bag, "UPDATE topics SET type_description_hash = 'RIHS01_' || substr(type_description_hash, 8, 10) "
                  "|| '~' || substr(type_description_hash, 19) WHERE name = '/odom'")
    assert refusal(bag) == (f"{bag}: metadata.yaml lists 10 messages on /odom (nav_msgs/msg/Odometry), run.db3 "
                            "holds none of them (its type hash differs in run.db3 from metadata.yaml's); the bag is corrupt")


def test_a_topic_renamed_in_the_db3_is_refused(tmp_path):
    bag = write_bag(tmp_path / "run")
    edit_db3(bag, "UPDATE topics SET name = '/odon' WHERE name = '/odom'")
    assert refusal(bag) == (f"{bag}: metadata.yaml lists 10 messages on /odom (nav_msgs/msg/Odometry), run.db3 "
                            "holds none of them (no topic /odom there); the bag is corrupt")


def test_rows_missing_from_the_db3_are_counted_against_metadata(tmp_path):
    bag = write_bag(tmp_path / "run")
    edit_db3(bag, "DELETE FROM messages WHERE id IN (SELECT messages.id FROM messages JOIN topics "
                  "ON topic_id = topics.id WHERE name = '/imu' ORDER BY timestamp LIMIT 3 OFFSET 40)")
    assert refusal(bag) == (f"{bag}: metadata.yaml lists 100 messages on /imu (sensor_msgs/msg/Imu), run.db3 "
                            "holds 97; the bag is corrupt")


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_an_intact_ros2_bag_reads_every_message(tmp_path, storage):
    with BagReader(write_bag(tmp_path / "run", storage=storage)) as bag:
        counts = {}
        for topic, _ in bag.records(list(bag.topics)):
            counts[topic] = counts.get(topic, 0) + 1
    assert counts == {"/imu": 100, "/odom": 10}


# 2. ROS 1: a message record against the index.
def test_a_ros1_record_whose_time_disagrees_with_the_index_is_named(tmp_path):
    from rosbags.rosbag1 import Reader

    bag = write_bag(tmp_path / "run.bag", fmt="ros1")
    with Reader(bag) as reader:
        imu = next(c for c in reader.connections if c.topic == "/imu")
        entry = reader.indexes[imu.id][35]  # the 40th message: 35 IMU and 4 odometry before it
        record_at = reader.chunks[entry.chunk_pos].datapos + entry.offset
    data = bytearray(bag.read_bytes())
    time_at = data.index(b"time=", record_at) + len(b"time=") + 4  # its nanoseconds
    data[time_at] ^= 0x01
    bag.write_bytes(bytes(data))
    assert refusal(bag) == (f"{bag}: cannot read message 40 (/imu at 0.350 s, in the chunk at byte {entry.chunk_pos}: "
                            "the record there has another time than the index gives; the chunk or the index is corrupt)")


# 3. Message definitions that do not parse.
def test_a_db3_definition_that_does_not_parse_is_named_by_topic_and_type(tmp_path):
    bag = write_bag(tmp_path / "run")
    edit_db3(bag, "UPDATE message_definitions SET encoded_message_definition = "
                  "replace(encoded_message_definition, 'float64 x', 'float64]x') WHERE topic_type = 'sensor_msgs/msg/Imu'")
    assert refusal(bag) == (f"{bag}: cannot read as a ROS 2 bag: the message definition stored for /imu "
                            "(sensor_msgs/msg/Imu) does not parse")


def test_a_ros1_definition_that_does_not_parse_is_named_by_topic_and_type(tmp_path):
    bag = write_bag(tmp_path / "run.bag", fmt="ros1")
    data = bag.read_bytes()
    assert data.count(b"float64 x") >= 2  # in the chunk's connection record and the index's
    bag.write_bytes(data.replace(b"float64 x", b"float64]x"))
    named = "the message definition stored for /imu (sensor_msgs/msg/Imu) does not parse"
    assert refusal(bag) == (f"{bag}: unreadable ROS 1 bag ({named}); rebuilding its index from the chunks "
                            f"failed too ({named})")


def test_a_db3_definition_that_does_not_give_its_type_hash_is_named_by_topic_and_type(tmp_path):
    bag = write_bag(tmp_path / "run")
    # still parses, but hashes to another RIHS01 than the one stored with the topic
    edit_db3(bag, "UPDATE message_definitions SET encoded_message_definition = "
                  "replace(encoded_message_definition, 'orientation_covariance', 'orientation_variance') "
                  "WHERE topic_type = 'sensor_msgs/msg/Imu'")
    assert refusal(bag) == (f"{bag}: cannot read as a ROS 2 bag: the message definition stored for /imu "
                            "(sensor_msgs/msg/Imu) differs from the type hash stored with it; the bag is corrupt")


# 4. ROS 1: a damaged connection record, in the index at the end or in a chunk.
def _spoil_ros1_definition(bag, topic: str, in_index: bool, in_chunk: bool) -> int:
    """A non-UTF-8 byte in `topic`'s stored definition, in the index's connection record and/or the
    chunk's; the byte of the chunk holding the topic's first message."""
    from rosbags.rosbag1 import Reader

    with Reader(bag) as reader:
        conn = next(c for c in reader.connections if c.topic == topic)
        chunk_pos = reader.indexes[conn.id][0].chunk_pos
    data = bytearray(bag.read_bytes())
    index_pos = int.from_bytes(data[data.index(b"index_pos=") + 10:][:8], "little")
    marker = b"topic=" + topic.encode()
    for at, spoil in ((data.index(marker, chunk_pos), in_chunk), (data.index(marker, index_pos), in_index)):
        if spoil:
            data[data.index(b"message_definition=", at) + len(b"message_definition=")] = 0xFF
    bag.write_bytes(bytes(data))
    return chunk_pos


def test_a_ros1_index_whose_connection_record_is_damaged_is_rebuilt_from_the_chunks(tmp_path):
    bag = write_bag(tmp_path / "run.bag", fmt="ros1")
    _spoil_ros1_definition(bag, "/imu", in_index=True, in_chunk=False)
    with BagReader(bag) as reader:
        counts = {}
        for topic, _ in reader.records(list(reader.topics)):
            counts[topic] = counts.get(topic, 0) + 1
        notes = reader.notes
    assert counts == {"/imu": 100, "/odom": 10}
    assert re.fullmatch(r"index unreadable \(the connection record for /imu at byte \d+ holds a message definition "
                        r"that is not UTF-8 text\); rebuilt from the chunks", notes[0]), notes


def test_a_ros1_connection_record_damaged_in_index_and_chunk_is_named_in_both(tmp_path):
    bag = write_bag(tmp_path / "run.bag", fmt="ros1")
    chunk_pos = _spoil_ros1_definition(bag, "/imu", in_index=True, in_chunk=True)
    message = refusal(bag)
    assert re.fullmatch(
        rf"{re.escape(str(bag))}: unreadable ROS 1 bag \(the connection record for /imu at byte \d+ holds a message "
        rf"definition that is not UTF-8 text\); rebuilding its index from the chunks failed too \(the connection "
        rf"record for /imu in the chunk at byte {chunk_pos} holds a message definition that is not UTF-8 text\)",
        message), message


# 5. ROS 2: a message whose bytes do not deserialise.
def test_a_ros2_message_that_does_not_deserialise_names_its_topic_and_time(tmp_path):
    bag = write_bag(tmp_path / "run")
    edit_db3(bag, "UPDATE messages SET data = substr(data, 1, 30) WHERE id = (SELECT messages.id FROM messages "
                  "JOIN topics ON topic_id = topics.id WHERE name = '/odom' ORDER BY timestamp LIMIT 1 OFFSET 3)")
    assert refusal(bag) == f"{bag}: cannot read message 35 (/odom at 0.300 s: Invalid string length 10 at offset 20.)"


# 6. The commands end with the one line.
def _renamed_topic(tmp_path):
    bag = write_bag(tmp_path / "run")
    edit_db3(bag, "UPDATE topics SET name = '/odon' WHERE name = '/odom'")
    return bag, ("metadata.yaml lists 10 messages on /odom (nav_msgs/msg/Odometry), run.db3 holds none of them "
                 "(no topic /odom there); the bag is corrupt")


def _hash_mismatch(tmp_path):
    bag = write_bag(tmp_path / "run")
    edit_db3(bag, "UPDATE message_definitions SET encoded_message_definition = "
                  "replace(encoded_message_definition, 'orientation_covariance', 'orientation_variance') "
                  "WHERE topic_type = 'sensor_msgs/msg/Imu'")
    return bag, ("cannot read as a ROS 2 bag: the message definition stored for /imu (sensor_msgs/msg/Imu) differs "
                 "from the type hash stored with it; the bag is corrupt")


def _ros1_connection_damaged(tmp_path):
    bag = write_bag(tmp_path / "run.bag", fmt="ros1")
    chunk_pos = _spoil_ros1_definition(bag, "/imu", in_index=True, in_chunk=True)
    what = "holds a message definition that is not UTF-8 text"
    return bag, (f"unreadable ROS 1 bag (the connection record for /imu at byte 52120 {what}); rebuilding its index "
                 f"from the chunks failed too (the connection record for /imu in the chunk at byte {chunk_pos} {what})")


@pytest.mark.parametrize("damage", [_renamed_topic, _hash_mismatch, _ros1_connection_damaged])
@pytest.mark.parametrize("command", ["orchard-info", "orchard-odometry"])
def test_commands_end_with_the_one_line_on_a_corrupted_bag(tmp_path, command, damage):
    bag, line = damage(tmp_path)
    exe = Path(sys.executable).parent / command
    done = subprocess.run([str(exe), str(bag), "-o", str(tmp_path / "out")] if command == "orchard-odometry"
                          else [str(exe), str(bag)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [f"{command}: error: {bag}: {line}"]
