"""A bag's messages as one stream in log-time order, one message in memory at a time: the time
range checked, progress reported, and every failure of rosbags as a one-line DatasetError."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from datasets.bag_damage import ros1_misread, unread_ros2_message
from datasets.errors import DatasetError
from datasets.rosbags_errors import one_line, reader_errors

PROGRESS_STEPS = 200  # progress callbacks per pass, at most


def time_range_ns(bag_start_ns: int, start_s: float | None, end_s: float | None) -> tuple[int | None, int | None]:
    """(start, stop) log times ns, stop exclusive, of [start_s, end_s] seconds from the bag's start
    (None: open)."""
    for name, value in (("start", start_s), ("end", end_s)):
        if value is not None and not math.isfinite(value):
            raise DatasetError(f"time range {name} {value} s is not a number of seconds")
        if value is not None and value < 0:
            raise DatasetError(f"time range {name} {value} s is before the bag's start")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise DatasetError(f"time range end {end_s} s is not after its start {start_s} s")
    start = None if start_s is None else bag_start_ns + round(start_s * 1e9)
    stop = None if end_s is None else bag_start_ns + round(end_s * 1e9) + 1
    return start, stop


def message_stream(reader, path: Path, connections: list, start: int | None, stop: int | None,
                   span_ns: tuple[int, int], progress: Callable[[float, float], None] | None,
                   fast: dict) -> Iterator[tuple[str, int, Any, Any]]:
    """(topic, log_time_ns, message, record) of `connections` within [start, stop) of the open
    AnyReader `reader`: `record` where a decoder of `fast` (message type -> decoder of the stored
    bytes) gave one, else None and the deserialised `message`.

    span_ns : the bag's (first, last) log time, for progress(done_s, total_s), called at most
    PROGRESS_STEPS times a pass."""
    first = span_ns[0] if start is None else start
    last = span_ns[1] if stop is None else min(stop - 1, span_ns[1])
    total_s = max((last - first) / 1e9, 0.0)
    step_s, next_report = total_s / PROGRESS_STEPS, 0.0
    errors = reader_errors()
    count, last_ns = 0, None
    stream = reader.messages(connections=connections, start=start, stop=stop)
    while True:
        item = None
        try:
            item = next(stream, None)
            if item is None:
                break
            conn, log_ns, raw = item
            decode = fast.get(conn.msgtype)
            record = decode(raw) if decode is not None else None
            message = reader.deserialize(raw, conn.msgtype) if record is None else None
        except DatasetError:
            raise
        except errors as exc:
            where = (reader, connections, start, stop, count + 1, item, last_ns, span_ns[0])
            raise DatasetError(f"{path}: cannot read message {count + 1} ({_problem(*where, exc)})") from None
        count, last_ns = count + 1, log_ns
        if progress is not None and (log_ns - first) / 1e9 >= next_report:
            progress((log_ns - first) / 1e9, total_s)
            next_report += step_s
        yield conn.topic, log_ns, message, record
    if progress is not None:
        progress(total_s, total_s)


def _problem(reader, connections, start, stop, number: int, item, last_ns: int | None, bag_start_ns: int,
             exc: BaseException) -> str:
    """What went wrong with message `number` (`item`: what the stream gave, None when it failed itself;
    `last_ns`: the log time of the message before it): for a ROS 1 bag, whose rosbags reader fails on some
    damage with a bare assertion, the message's topic, time and chunk and what it means; for a ROS 2
    storage file that does not read, the message's topic and time or the MCAP chunk's; else rosbags'
    words after the topic and time where known."""
    if not reader.is2:
        found = ros1_misread(reader.readers[0], connections, start, stop, number, exc, bag_start_ns)
        if found:
            return found
    elif item is None:
        found = unread_ros2_message(reader.readers[0], connections, last_ns, exc, bag_start_ns)
        if found:
            return found
    if item is not None:  # read, but its bytes do not decode
        conn, log_ns, _ = item
        return f"{conn.topic} at {(log_ns - bag_start_ns) / 1e9:.3f} s: {one_line(exc)}"
    return one_line(exc)


def raw_stream(reader, path: Path, connections: list, bag_start_ns: int) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log_time_ns, bytes as stored) of `connections` of the open AnyReader `reader`; damage is
    named as message_stream names it (topic and time, or the chunk), `bag_start_ns` the bag's first log time."""
    errors = reader_errors()
    stream = reader.messages(connections=connections)
    count, last_ns = 0, None
    while True:
        try:
            item = next(stream, None)
        except errors as exc:
            where = (reader, connections, None, None, count + 1, None, last_ns, bag_start_ns)
            raise DatasetError(f"{path}: cannot read message {count + 1} ({_problem(*where, exc)})") from None
        if item is None:
            return
        count += 1
        conn, log_ns, raw = item
        last_ns = log_ns
        yield conn.topic, log_ns, bytes(raw)
