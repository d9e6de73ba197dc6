"""Read ROS 1 bags and ROS 2 bags (folder, `.db3`, `.mcap`) as one time-ordered stream of records.

Everything goes through rosbags (`AnyReader`); messages are read one at a time, so memory stays
bounded whatever the bag's length. Every failure of the underlying readers, including the bare
assertions rosbags raises on some malformed files, becomes a one-line `DatasetError` naming the
file. A ROS 1 bag whose index records are damaged or missing is read anyway: its index is rebuilt
by scanning the chunks, see `datasets.ros1_recovery`.

`BagReader` ties the parts together, in the order a read goes through them: opening and format
detection (datasets.bag_open), topics and their lookup (datasets.bag_topics), the message stream
(datasets.bag_stream), records decoded from it in stamp order (datasets.bag_stamps, with its
warnings), and what the index or the TF topics tell (datasets.bag_spans, datasets.bag_tf).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from datasets.bag_open import open_bag, split_part_note
from datasets.bag_spans import time_spans_ns
from datasets.bag_stamps import MAX_STAMP_STEP_BACK_NS, UNSET_STAMP_LOG_NS, StampLog, StampPass
from datasets.bag_stream import message_stream, raw_stream, time_range_ns
from datasets.bag_tf import all_transforms, replaced_transforms, unchanging_transforms
from datasets.bag_topics import KINDS, BagTopics, TopicInfo
from datasets.errors import DatasetError, TopicError
from datasets.messages import CONVERTERS
from datasets.pointcloud import decode_pointcloud2, detect_time_field
from datasets.records import LaserScan2D, LidarScan
from datasets.rosbags_errors import one_line
from datasets.sweep_stamps import SAMPLE_SWEEPS, SweepTimes, header_position, stamped_at_end
from datasets.tf import TfTree

__all__ = ["KINDS", "MAX_STAMP_STEP_BACK_NS", "BagReader", "TopicInfo"]


class BagReader:
    """A ROS 1 `.bag`, ROS 2 bag folder, `.db3` or `.mcap`, opened for reading.

    topics : {name: TopicInfo}.  start_ns / end_ns : first and last log time.  duration_s.
    notes : what the reader had to do to read the file (e.g. a rebuilt index), for reports.
    dropped : (topic, 'repeated', 'earlier' or 'non-finite') -> records dropped by `records` (stamp not
    after the previous one's; an IMU or wheel odometry sample with a NaN or inf).  unstamped : topic -> records of
    header stamp 0 that `records` stamped by log time.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._reader, note = open_bag(self.path)
        self.split_part = split_part_note(self.path)  # one file of a split bag, read alone
        self.notes = [n for n in (note, self.split_part) if n]
        self.ros1 = not self._reader.is2
        self._topics = BagTopics(self._reader.connections, self.ros1, self.path.name)
        self.topics: dict[str, TopicInfo] = self._topics.topics
        if sum(t.count for t in self.topics.values()):
            self.start_ns = int(self._reader.start_time)
            self.end_ns = max(int(self._reader.end_time) - 1, self.start_ns)
        else:
            self.start_ns = self.end_ns = 0
        self._static: TfTree | None = None
        self._stamps = StampLog()
        self.dropped = self._stamps.dropped
        self.unstamped = self._stamps.unstamped
        self._header_at: dict[str, str] = {}  # LiDAR topic -> where its header stamps lie in the sweep
        self._sweep_notes: list[str] = []
        self._sweeps: dict[str, list[SweepTimes]] = {}  # PointCloud2 topic -> its first sweeps' times
        self._sweep_frame: dict[str, str] = {}  # LiDAR topic -> the frame its scans are read in (its first's)
        self._frame_moves: dict[tuple[str, str], np.ndarray] = {}  # (topic, other frame) -> T_first_other

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def close(self) -> None:
        if self._reader is not None:
            reader, self._reader = self._reader, None
            try:
                reader.close()
            except Exception:  # closing a half-read broken file must not hide the first error
                pass

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # 1. Topics by kind.
    def kind_of(self, topic: str) -> str | None:
        """'lidar', 'imu', 'odom', 'scan', 'pose', 'fix', 'tf' or None for the topic's message type."""
        return self._topics.kind_of(topic)

    def topics_of_kind(self, kind: str) -> list[str]:
        return self._topics.of_kind(kind)

    def empty_topics_of_kind(self, kind: str) -> list[str]:
        return self._topics.empty_of(kind)

    def find_topic(self, kind: str, requested: str | None = None) -> str | None:
        """The topic of `kind` to use: `requested` (checked), the only candidate, or None when none.

        Raises TopicError when `requested` is missing or of another kind, or several candidates exist.
        """
        return self._topics.find(kind, requested)

    def unread_lidar(self) -> list[str]:
        """One line per topic of a LiDAR driver's own message type (Livox CustomMsg, raw packets): the
        sweeps are there but not as PointCloud2."""
        return self._topics.unread_lidar()

    def msgtype_of(self, topic: str) -> str:
        """The topic's message type spelled the rosbags way, pkg/msg/Name."""
        return self._topics.msgtype[topic]

    # 2. Raw messages, in log-time order.
    def messages(self, topics: Iterable[str] | str, start_s: float | None = None, end_s: float | None = None,
                 progress: Callable[[float, float], None] | None = None) -> Iterator[tuple[str, int, Any]]:
        """(topic, log_time_ns, deserialised message) for `topics` within [start_s, end_s] of the bag.

        start_s / end_s : seconds from the bag's first message (end inclusive).
        progress(done_s, total_s) : bag seconds covered so far, called at most ~200 times a pass.
        """
        for topic, log_ns, message, _ in self._stream(topics, start_s, end_s, progress, {}):
            yield topic, log_ns, message

    def _stream(self, topics, start_s, end_s, progress, fast: dict) -> Iterator[tuple[str, int, Any, Any]]:
        """datasets.bag_stream.message_stream over `topics` within [start_s, end_s]."""
        connections = self._topics.selected(topics)
        start, stop = time_range_ns(self.start_ns, start_s, end_s)
        if not connections:
            return
        yield from message_stream(self._reader, self.path, connections, start, stop,
                                  (self.start_ns, self.end_ns), progress, fast)

    def first_messages(self, topic: str, limit: int) -> list[tuple[int, Any]]:
        """Up to `limit` (log_time_ns, message) from the start of `topic`."""
        out = []
        for _, log_ns, message in self.messages([topic]):
            out.append((log_ns, message))
            if len(out) >= limit:
                break
        return out

    def raw_messages(self, topics: Iterable[str] | str) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log_time_ns, bytes as stored: CDR in ROS 2 bags, ROS 1 wire format in ROS 1 bags)."""
        yield from raw_stream(self._reader, self.path, self._topics.selected(topics), self.start_ns)

    # 3. Records.
    def records(self, topics: Iterable[str] | str, start_s: float | None = None, end_s: float | None = None,
                progress: Callable[[float, float], None] | None = None,
                in_stamp_order: bool = True) -> Iterator[tuple[str, Any]]:
        """(topic, record) in log-time order, one message in memory at a time; TFMessage topics
        give lists of StaticTransform. Time range and progress as in `messages`. IMU and wheel
        odometry of ROS 2 bags are decoded straight from their bytes (datasets.cdr_fast). A record
        of header stamp 0 is stamped with its log time; with `in_stamp_order`, each topic's records
        come with rising header stamps; an IMU or wheel odometry sample that is not finite is dropped
        (datasets.bag_stamps)."""
        from datasets.cdr_fast import FAST_DECODERS

        names = [topics] if isinstance(topics, str) else list(topics)
        msgtype = self._topics.msgtype
        for name in names:
            if name in self.topics and msgtype[name] not in CONVERTERS:
                raise TopicError(f"topic {name} carries {self.topics[name].msgtype}, which has no record type")
        fast = {} if self.ros1 else FAST_DECODERS
        stamps = StampPass(self._stamps, self.path, self.start_ns)
        at_end = {name for name in names if self.header_stamp_at(name) == "end"}
        for topic, log_ns, message, record in self._stream(names, start_s, end_s, progress, fast):
            if record is None:
                record = self._decoded(topic, msgtype[topic], log_ns, message)
            if topic in at_end:
                record = stamped_at_end(record)
            if type(record) in (LidarScan, LaserScan2D) and self._sweep_frame.setdefault(topic, record.frame) != record.frame:
                record = self._in_first_frame(topic, record)
            if getattr(record, "stamp_ns", None) == 0 and log_ns > UNSET_STAMP_LOG_NS:
                record = stamps.by_log_time(topic, record, log_ns)
            if not stamps.finite(topic, record):
                continue
            if not in_stamp_order or stamps.in_order(topic, log_ns, getattr(record, "stamp_ns", None)):
                yield topic, record

    def _decoded(self, topic: str, msgtype: str, log_ns: int, message):
        """The record of a deserialised message; a message it cannot be made from, refused."""
        try:
            return CONVERTERS[msgtype][1](message)
        except (DatasetError, ValueError, TypeError, AttributeError) as exc:
            raise DatasetError(f"{self.path}: {topic} at {(log_ns - self.start_ns) / 1e9:.3f} s: {one_line(exc)}") from None

    def header_stamp_at(self, topic: str) -> str:
        """'start' or 'end': where a PointCloud2 topic's header stamps lie in its sweeps, as
        `records` reads them (datasets.sweep_stamps: the setting, else its first sweeps' log times);
        other topics 'start'."""
        if topic not in self._header_at:
            position, note = "start", None
            if self.topics.get(topic) is not None and self._topics.msgtype[topic] == "sensor_msgs/msg/PointCloud2":
                self._sweeps[topic] = self._first_sweeps(topic)
                position, note = header_position(topic, self._sweeps[topic])
            self._header_at[topic] = position
            self._sweep_notes.extend([note] if note else [])
        return self._header_at[topic]

    def _in_first_frame(self, topic: str, scan):
        """A sweep or planar scan in another frame than the topic's first (two sensors on one topic,
        a renamed frame) moved into the first by /tf_static, said once; refused where /tf_static does
        not link the two, or, for a planar scan, where the two are not one spot turned about z (its
        beams cannot start elsewhere), since one mounting would place it wrongly."""
        first, key = self._sweep_frame[topic], (topic, scan.frame)
        what = "sweeps" if type(scan) is LidarScan else "scans"
        if key not in self._frame_moves:
            with BagReader(self.path) as again:  # its own handle: this reader is mid-stream
                tf = again.static_transforms()
            where = (f"{self.path}: {topic} carries {what} in frame {scan.frame} (from "
                     f"{(scan.stamp_ns - self.start_ns) / 1e9:.3f} s) besides {first}")
            if not (tf.has(first) and tf.has(scan.frame)):
                raise DatasetError(f"{where}, and /tf_static does not link the two: one topic per sensor is needed")
            T = tf.lookup(first, scan.frame)
            if what == "scans" and (np.linalg.norm(T[:3, 3]) > 1e-3 or T[2, 2] < 1 - 1e-9):
                raise DatasetError(f"{where}, mounted {np.linalg.norm(T[:3, 3]):.3f} m apart or tilted: a planar scan "
                                   f"cannot be moved into another laser's frame: one topic per laser is needed")
            self._frame_moves[key] = T
            self._sweep_notes.append(f"{topic}: {what} in frame {scan.frame} are moved into {first}, the topic's "
                                     f"first frame, by /tf_static (two sensors or a renamed frame on one topic?)")
        T = self._frame_moves[key]
        if what == "scans":
            return replace(scan, angle_min_rad=scan.angle_min_rad + float(np.arctan2(T[1, 0], T[0, 0])), frame=first)
        return replace(scan, points=scan.points @ T[:3, :3].T + T[:3, 3], frame=first)

    def sweep_times(self, topic: str) -> list[SweepTimes]:
        """The log and point times of a PointCloud2 topic's first sweeps (as read from a header at
        their start), those `header_stamp_at` decides by; none for other topics."""
        if topic not in self._sweeps:
            self.header_stamp_at(topic)
        return self._sweeps.get(topic, [])

    def _first_sweeps(self, topic: str) -> list[SweepTimes]:
        """The times of the topic's first sweeps with points, one sweep decoded at a time; none where
        they cannot be decoded (`records` names that)."""
        sweeps = []
        try:
            for _, log_ns, m in self.messages([topic]):
                scan = decode_pointcloud2(m)
                self._sweep_frame.setdefault(topic, scan.frame)
                sweep = SweepTimes.of(log_ns, scan, detect_time_field(m))
                sweeps.extend([sweep] if sweep else [])
                if len(sweeps) >= SAMPLE_SWEEPS:
                    break
        except DatasetError:
            return []
        return sweeps

    @property
    def sweep_notes(self) -> list[str]:
        """What reading the LiDAR topics so far found of their sweeps: where the header stamps were
        found (or could not be told) to lie, sweeps moved from a second frame."""
        return list(self._sweep_notes)

    def run_notes(self) -> list[str]:
        """What a run over the records says of its input: one file of a split bag read alone, where
        its LiDAR's header stamps were found to lie, then `dropped_notes`."""
        return ([self.split_part] if self.split_part else []) + self._sweep_notes + self.dropped_notes()

    def dropped_notes(self) -> list[str]:
        """One line per topic whose records `records` stamped by log time (header stamp 0), then per topic
        of which it dropped some (stamp not after the previous one's, or not finite)."""
        return self._stamps.notes()

    # 4. What the index and the TF topics tell.
    def static_transforms(self) -> TfTree:
        """The static TF tree of every TFMessage on /tf_static; a bag without /tf_static: the
        transforms of /tf that never change (older recordings publish the mounts there)."""
        if self._static is None:
            transforms = []
            tf_topics = [t for t in self.topics if self.kind_of(t) == "tf" and self.topics[t].count]
            topics = [t for t in tf_topics if t.rstrip("/").endswith("tf_static")]
            if topics:
                transforms = all_transforms(m for _, _, m in self.messages(topics))
                self.notes.extend(replaced_transforms(transforms, ", ".join(topics)))
            elif tf_topics:
                transforms = unchanging_transforms(m for _, _, m in self.messages(tf_topics))
                if transforms:
                    self.notes.append(f"no /tf_static: the mounts are the {len(transforms)} unchanging "
                                      f"transforms of {', '.join(tf_topics)}")
            self._static = TfTree(transforms)
        return self._static

    def time_spans_ns(self) -> dict[str, tuple[int, int]]:
        """{topic: (first, last) log time ns}, from the index where the format has one."""
        return time_spans_ns(self._reader, self.path, self.ros1, self._topics.connections)
