"""Each topic's first and last log time, from the bag's index where the format has one (ROS 1
index, the sqlite3 message table, MCAP message indexes), else from one pass over the messages."""

from __future__ import annotations

import sqlite3
import struct
from pathlib import Path

from datasets.errors import DatasetError
from datasets.rosbags_errors import one_line, reader_errors


def time_spans_ns(reader, path: Path, ros1: bool, connections: dict[str, list]) -> dict[str, tuple[int, int]]:
    """{topic: (first, last) log time ns} of the open AnyReader `reader` on `path`, whose
    connections by topic are `connections`."""
    owner = reader.readers[0]
    if ros1:
        return _ros1_spans(owner, connections)
    db3 = _db3_files(path)
    if db3:
        return _db3_spans(path, db3)
    errors = reader_errors()
    try:
        mcap = _mcap_spans(owner)
    except errors:
        mcap = None  # the message stream below reports what is wrong
    if mcap is not None:
        return mcap
    spans: dict[str, tuple[int, int]] = {}
    try:
        for conn, log_ns, _ in reader.messages():
            lo, hi = spans.get(conn.topic, (log_ns, log_ns))
            spans[conn.topic] = (min(lo, log_ns), max(hi, log_ns))
    except errors as exc:
        raise DatasetError(f"{path}: cannot read messages ({one_line(exc)})") from None
    return spans


def _ros1_spans(owner, connections: dict[str, list]) -> dict[str, tuple[int, int]]:
    spans: dict[str, tuple[int, int]] = {}
    for topic, conns in connections.items():
        entries = [owner.indexes.get(c.id) or [] for c in conns]
        times = [index[i].time for index in entries if index for i in (0, -1)]
        if times:
            spans[topic] = (min(times), max(times))
    return spans


def _db3_files(path: Path) -> list[Path]:
    if path.suffix == ".db3":
        return [path]
    if path.is_dir():
        return sorted(path.glob("*.db3"))
    return []


def _db3_spans(path: Path, files: list[Path]) -> dict[str, tuple[int, int]]:
    spans: dict[str, tuple[int, int]] = {}
    try:
        for file in files:
            with sqlite3.connect(f"file:{file}?mode=ro", uri=True) as db:
                rows = db.execute("SELECT topics.name, MIN(messages.timestamp), MAX(messages.timestamp) FROM messages "
                                  "JOIN topics ON messages.topic_id = topics.id GROUP BY topics.name").fetchall()
            for name, lo, hi in rows:
                old = spans.get(name, (lo, hi))
                spans[name] = (min(old[0], lo), max(old[1], hi))
        return spans
    except sqlite3.Error as exc:
        raise DatasetError(f"{path}: cannot read the message table ({one_line(exc)})") from None


def _mcap_spans(reader2) -> dict[str, tuple[int, int]] | None:
    """{topic: (first, last) log time} from the message indexes of a single MCAP file (16 bytes a
    message, no chunk decompressed), or None where they are not available."""
    storage = getattr(reader2, "storage", None)
    storages = getattr(storage, "storages", None) or [storage]
    if len(storages) != 1 or type(storages[0]).__name__ != "McapReader":
        return None
    mcap = storages[0]
    chunks, bio, channels = getattr(mcap, "chunks", None), getattr(mcap, "bio", None), getattr(mcap, "channels", None)
    if not chunks or bio is None or not channels:
        return None
    import numpy as np

    spans: dict[str, tuple[int, int]] = {}
    position = bio.tell()
    try:
        for chunk in chunks:
            for channel, offset in chunk.message_index_offsets.items():
                bio.seek(offset)
                # MessageIndex: op (1), record length (8), channel id (2), entries length (4), entries
                head = bio.read(15)
                if len(head) != 15 or head[0] != 0x07:
                    return None
                (length,) = struct.unpack_from("<I", head, 11)
                entries = np.frombuffer(bio.read(length), dtype="<u8")
                if entries.shape[0] < 2:
                    continue
                times = entries[0::2]
                lo, hi = int(times.min()), int(times.max())
                topic = channels[channel].topic
                old = spans.get(topic, (lo, hi))
                spans[topic] = (min(old[0], lo), max(old[1], hi))
    finally:
        bio.seek(position)
    return spans
