"""Read ROS 1 bags and ROS 2 bags (folder, `.db3`, `.mcap`) as one time-ordered stream of records.

Everything goes through rosbags (`AnyReader`); messages are read one at a time, so memory stays
bounded whatever the bag's length. Every failure of the underlying readers, including the bare
assertions rosbags raises on some malformed files, becomes a one-line `DatasetError` naming the
file. A ROS 1 bag whose index records are damaged or missing is read anyway: its index is rebuilt
by scanning the chunks, see `datasets.ros1_recovery`.
"""

from __future__ import annotations

import math
import sqlite3
import struct
from collections import Counter, defaultdict
from dataclasses import replace
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

from datasets.errors import DatasetError, TopicError
from datasets.messages import CONVERTERS, KIND_OF, tfmessage_to_transforms
from datasets.ros1_recovery import open_ros1, starts_with_ros1_magic
from datasets.rosbags_errors import one_line, reader_errors
from datasets.records import LidarScan, StaticTransform
from datasets.tf import TfTree

KINDS = ("lidar", "imu", "odom", "scan", "pose", "fix")
_PROGRESS_STEPS = 200  # progress callbacks per pass, at most
# `records` drops a record whose header stamp is not after its topic's previous one (a message
# recorded twice, or one out of order); a step back longer than this is a clock jump, refused.
MAX_STAMP_STEP_BACK_NS = 1_000_000_000


class TopicInfo(NamedTuple):
    """One topic of a bag: name and message type spelled as in the bag, message count."""

    name: str
    msgtype: str
    count: int


# --- MCAP per-channel time spans --------------------------------------------------------------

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


# --- Opening ----------------------------------------------------------------------------------

def _refuse_other_folder(path: Path) -> None:
    """DatasetError naming the kind of a folder other commands read (EuRoC: orchard-info and
    orchard-calibrate; KITTI/PCD frames: orchard-odometry, orchard-map and orchard-info)."""
    from datasets.euroc import is_euroc_folder
    from datasets.kitti import is_frame_folder

    if is_euroc_folder(path):
        raise DatasetError(f"{path}: an EuRoC sequence folder (IMU and ground truth, no LiDAR or laser scans), not a bag")
    if is_frame_folder(path):
        raise DatasetError(f"{path}: a KITTI/PCD frame folder, not a bag (orchard-odometry, orchard-map and orchard-info read it)")


def _ros2_target(path: Path) -> Path:
    """The path AnyReader should open for a ROS 2 input."""
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return path
        storage = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
        if len(storage) == 1:
            return storage[0]
        if not storage:
            _refuse_other_folder(path)
            raise DatasetError(f"{path}: not a ROS 2 bag folder (no metadata.yaml, .db3 or .mcap inside)")
        raise DatasetError(f"{path}: no metadata.yaml and several storage files ({', '.join(p.name for p in storage)})")
    return path


def _open_any_reader(path: Path):
    """An open AnyReader on `path`, with the index rebuilt for damaged ROS 1 bags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    errors = reader_errors()
    if path.is_file() and path.suffix != ".bag" and starts_with_ros1_magic(path):
        # rosbags picks the ROS version by suffix (a recorder's leftover `x.bag.active`, say)
        raise DatasetError(f"{path}: a ROS 1 bag without the .bag suffix; rename it to end in .bag")
    if path.is_file() and path.suffix == ".bag":
        return open_ros1(path)

    if path.name == "metadata.yaml":
        path = path.parent
    if path.is_file() and path.suffix not in (".db3", ".mcap"):
        raise DatasetError(f"{path}: not a bag (expected a ROS 1 .bag, a ROS 2 bag folder, .db3 or .mcap)")
    target = _ros2_target(path)
    try:
        reader = AnyReader([target], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except errors as exc:
        raise DatasetError(f"{path}: cannot read as a ROS 2 bag: {_ros2_problem(exc)}") from None
    return reader, None


def _ros2_problem(exc: BaseException) -> str:
    text = one_line(exc)
    if "end magic" in text:
        return f"truncated MCAP file ({text})"
    if "malformed" in text:
        return f"truncated or corrupt sqlite3 database ({text})"
    if "not a database" in text or "File magic is invalid" in text:
        return f"not a bag file ({text})"
    return text


def _ros1_spelling(msgtype: str) -> str:
    """rosbags names every type pkg/msg/Name; a ROS 1 bag spells it pkg/Name."""
    pkg, _, name = msgtype.rpartition("/msg/")
    return f"{pkg}/{name}" if pkg else msgtype


# --- The reader -------------------------------------------------------------------------------

class BagReader:
    """A ROS 1 `.bag`, ROS 2 bag folder, `.db3` or `.mcap`, opened for reading.

    topics : {name: TopicInfo}.  start_ns / end_ns : first and last log time.  duration_s.
    notes : what the reader had to do to read the file (e.g. a rebuilt index), for reports.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise DatasetError(f"{self.path}: no such file or folder")
        self._reader, note = _open_any_reader(self.path)
        self.notes = [note] if note else []
        self.ros1 = not self._reader.is2
        self._connections: dict[str, list] = defaultdict(list)
        for conn in self._reader.connections:
            self._connections[conn.topic].append(conn)
        self._msgtype = {topic: conns[0].msgtype for topic, conns in self._connections.items()}
        self.topics: dict[str, TopicInfo] = {}
        for topic, conns in sorted(self._connections.items()):
            msgtype = _ros1_spelling(conns[0].msgtype) if self.ros1 else conns[0].msgtype
            self.topics[topic] = TopicInfo(topic, msgtype, sum(c.msgcount for c in conns))
        total = sum(t.count for t in self.topics.values())
        if total:
            self.start_ns = int(self._reader.start_time)
            self.end_ns = max(int(self._reader.end_time) - 1, self.start_ns)
        else:
            self.start_ns = self.end_ns = 0
        self._static: TfTree | None = None
        self.dropped: Counter = Counter()  # (topic, 'repeated' or 'earlier') -> records dropped by `records`
        self.unstamped: Counter = Counter()  # topic -> records of header stamp 0 that `records` stamped by log time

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
        return KIND_OF.get(self._msgtype.get(topic, ""))

    def topics_of_kind(self, kind: str) -> list[str]:
        return [name for name, info in self.topics.items() if self.kind_of(name) == kind and info.count > 0]

    def find_topic(self, kind: str, requested: str | None = None) -> str | None:
        """The topic of `kind` to use: `requested` (checked), the only candidate, or None when none.

        Raises TopicError when `requested` is missing or of another kind, or several candidates exist.
        """
        if kind not in KINDS:
            raise TopicError(f"unknown topic kind '{kind}' (known: {', '.join(KINDS)})")
        if requested is not None:
            if requested not in self.topics:
                raise TopicError(f"topic {requested} not in {self.path.name} (topics: {', '.join(self.topics) or 'none'})")
            if self.kind_of(requested) != kind:
                raise TopicError(f"topic {requested} carries {self.topics[requested].msgtype}, not {kind} data")
            return requested
        candidates = self.topics_of_kind(kind)
        if len(candidates) > 1:
            raise TopicError(f"several {kind} topics in {self.path.name}: {', '.join(candidates)}; "
                             f"choose one (--{kind}-topic)")
        return candidates[0] if candidates else None

    # 2. Raw messages, in log-time order.
    def _range_ns(self, start_s: float | None, end_s: float | None) -> tuple[int | None, int | None]:
        for name, value in (("start", start_s), ("end", end_s)):
            if value is not None and not math.isfinite(value):
                raise DatasetError(f"time range {name} {value} s is not a number of seconds")
            if value is not None and value < 0:
                raise DatasetError(f"time range {name} {value} s is before the bag's start")
        if start_s is not None and end_s is not None and end_s <= start_s:
            raise DatasetError(f"time range end {end_s} s is not after its start {start_s} s")
        start = None if start_s is None else self.start_ns + round(start_s * 1e9)
        stop = None if end_s is None else self.start_ns + round(end_s * 1e9) + 1
        return start, stop

    def _selected(self, topics: Iterable[str] | str) -> list:
        names = [topics] if isinstance(topics, str) else list(topics)
        missing = [t for t in names if t not in self.topics]
        if missing:
            raise TopicError(f"topic {missing[0]} not in {self.path.name} (topics: {', '.join(self.topics) or 'none'})")
        return [c for t in dict.fromkeys(names) for c in self._connections[t]]

    def messages(self, topics: Iterable[str] | str, start_s: float | None = None, end_s: float | None = None,
                 progress: Callable[[float, float], None] | None = None) -> Iterator[tuple[str, int, Any]]:
        """(topic, log_time_ns, deserialised message) for `topics` within [start_s, end_s] of the bag.

        start_s / end_s : seconds from the bag's first message (end inclusive).
        progress(done_s, total_s) : bag seconds covered so far, called at most ~200 times a pass.
        """
        for topic, log_ns, message, _ in self._stream(topics, start_s, end_s, progress, {}):
            yield topic, log_ns, message

    def _stream(self, topics, start_s, end_s, progress, fast: dict) -> Iterator[tuple[str, int, Any, Any]]:
        """(topic, log_time_ns, message, record): `record` where a decoder of `fast` (message type ->
        decoder of the stored bytes) gave one, else None and the deserialised `message`."""
        connections = self._selected(topics)
        start, stop = self._range_ns(start_s, end_s)
        if not connections:
            return
        first = self.start_ns if start is None else start
        last = self.end_ns if stop is None else min(stop - 1, self.end_ns)
        total_s = max((last - first) / 1e9, 0.0)
        step_s, next_report = total_s / _PROGRESS_STEPS, 0.0
        errors = reader_errors()
        reader = self._reader
        count = 0
        stream = reader.messages(connections=connections, start=start, stop=stop)
        while True:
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
                raise DatasetError(f"{self.path}: cannot read message {count + 1} ({one_line(exc)})") from None
            count += 1
            if progress is not None and (log_ns - first) / 1e9 >= next_report:
                progress((log_ns - first) / 1e9, total_s)
                next_report += step_s
            yield conn.topic, log_ns, message, record
        if progress is not None:
            progress(total_s, total_s)

    # 3. Records.
    def records(self, topics: Iterable[str] | str, start_s: float | None = None, end_s: float | None = None,
                progress: Callable[[float, float], None] | None = None,
                in_stamp_order: bool = True) -> Iterator[tuple[str, Any]]:
        """(topic, record) in log-time order, one message in memory at a time; TFMessage topics
        give lists of StaticTransform. Time range and progress as in `messages`. IMU and wheel
        odometry of ROS 2 bags are decoded straight from their bytes (datasets.cdr_fast). With
        `in_stamp_order`, each topic's records come with rising header stamps (`_in_stamp_order`)."""
        from datasets.cdr_fast import FAST_DECODERS

        names = [topics] if isinstance(topics, str) else list(topics)
        for name in names:
            if name in self.topics and self._msgtype[name] not in CONVERTERS:
                raise TopicError(f"topic {name} carries {self.topics[name].msgtype}, which has no record type")
        fast = {} if self.ros1 else FAST_DECODERS
        last_ns: dict[str, int] = {}
        unstamped: Counter = Counter()  # this pass's: a bag read twice counts its messages once
        for topic, log_ns, message, record in self._stream(names, start_s, end_s, progress, fast):
            if record is None:
                convert = CONVERTERS[self._msgtype[topic]][1]
                try:
                    record = convert(message)
                except (DatasetError, ValueError, TypeError, AttributeError) as exc:
                    raise DatasetError(f"{self.path}: {topic} at {(log_ns - self.start_ns) / 1e9:.3f} s: {one_line(exc)}") from None
            if getattr(record, "stamp_ns", None) == 0:
                record = self._stamped_by_log_time(topic, record, log_ns, unstamped)
            if not in_stamp_order or self._in_stamp_order(topic, log_ns, getattr(record, "stamp_ns", None), last_ns):
                yield topic, record

    def _stamped_by_log_time(self, topic: str, record, log_ns: int, unstamped: Counter):
        """A record whose header stamp is 0 (a driver that never set it) stamped with its log time
        (the recorder's clock, transport delay included); counted in this pass's `unstamped`, and in
        `self.unstamped` as the most of any pass."""
        unstamped[topic] += 1
        self.unstamped[topic] = max(self.unstamped[topic], unstamped[topic])
        if isinstance(record, LidarScan):  # point times were relative to the unset stamp
            return replace(record, stamp_ns=log_ns, point_stamps_ns=record.point_stamps_ns + log_ns)
        return replace(record, stamp_ns=log_ns)

    def _in_stamp_order(self, topic: str, log_ns: int, stamp_ns: int | None, last_ns: dict[str, int]) -> bool:
        """Whether a record stamped `stamp_ns` comes after its topic's previous one (noted in
        `last_ns`); else it is counted in `dropped`. A step back of over a second is refused."""
        previous = last_ns.get(topic)
        if stamp_ns is None or previous is None or stamp_ns > previous:
            last_ns[topic] = stamp_ns
            return True
        if previous - stamp_ns > MAX_STAMP_STEP_BACK_NS:
            raise DatasetError(f"{self.path}: the header stamps of {topic} go back {(previous - stamp_ns) / 1e9:.3f} s at "
                               f"{(log_ns - self.start_ns) / 1e9:.3f} s into the bag (a clock jump?): split the "
                               f"recording there")
        self.dropped[topic, "repeated" if stamp_ns == previous else "earlier"] += 1
        return False

    def dropped_notes(self) -> list[str]:
        """One line per topic whose records `records` stamped by log time (header stamp 0), then per topic
        of which it dropped some (stamp not after the previous one's)."""
        notes = [f"{count} message{'s' * (count > 1)} on {topic} with header stamp 0 (never set by the driver): "
                 f"stamped with the bag's log time, transport delay included" for topic, count in sorted(self.unstamped.items())]
        for topic in sorted({t for t, _ in self.dropped}):
            repeated, earlier = self.dropped[topic, "repeated"], self.dropped[topic, "earlier"]
            notes.append(f"{repeated + earlier} message{'s' * (repeated + earlier > 1)} on {topic} dropped: "
                         f"{repeated} with the previous one's header stamp, {earlier} stamped before it")
        return notes

    def static_transforms(self) -> TfTree:
        """The static TF tree of every TFMessage on /tf_static; a bag without /tf_static: the
        transforms of /tf that never change (older recordings publish the mounts there)."""
        if self._static is None:
            transforms = []
            tf_topics = [t for t in self.topics if self.kind_of(t) == "tf" and self.topics[t].count]
            topics = [t for t in tf_topics if t.rstrip("/").endswith("tf_static")]
            if topics:
                for _, _, message in self.messages(topics):
                    transforms.extend(tfmessage_to_transforms(message))
            elif tf_topics:
                transforms = self._unchanging_transforms(tf_topics)
            self._static = TfTree(transforms)
        return self._static

    def _unchanging_transforms(self, topics: list[str]) -> list[StaticTransform]:
        """The transforms on `topics` whose every message gives the same T_parent_child (to 1e-9)."""
        import numpy as np

        first: dict[tuple[str, str], StaticTransform] = {}
        moving: set[tuple[str, str]] = set()
        for _, _, message in self.messages(topics):
            for tr in tfmessage_to_transforms(message):
                key = (tr.parent, tr.child)
                seen = first.setdefault(key, tr)
                if key not in moving and not np.allclose(seen.T_parent_child, tr.T_parent_child, rtol=0.0, atol=1e-9):
                    moving.add(key)
        kept = [tr for key, tr in first.items() if key not in moving]
        if kept:
            self.notes.append(f"no /tf_static: the mounts are the {len(kept)} unchanging transforms of {', '.join(topics)}")
        return kept

    def time_spans_ns(self) -> dict[str, tuple[int, int]]:
        """{topic: (first, last) log time ns}, from the index where the format has one."""
        spans: dict[str, tuple[int, int]] = {}
        owner = self._reader.readers[0]
        if self.ros1:
            for topic, conns in self._connections.items():
                entries = [owner.indexes.get(c.id) or [] for c in conns]
                times = [index[i].time for index in entries if index for i in (0, -1)]
                if times:
                    spans[topic] = (min(times), max(times))
            return spans
        db3 = self._db3_files()
        if db3:
            try:
                for file in db3:
                    with sqlite3.connect(f"file:{file}?mode=ro", uri=True) as db:
                        rows = db.execute("SELECT topics.name, MIN(messages.timestamp), MAX(messages.timestamp) FROM messages "
                                          "JOIN topics ON messages.topic_id = topics.id GROUP BY topics.name").fetchall()
                    for name, lo, hi in rows:
                        old = spans.get(name, (lo, hi))
                        spans[name] = (min(old[0], lo), max(old[1], hi))
                return spans
            except sqlite3.Error as exc:
                raise DatasetError(f"{self.path}: cannot read the message table ({one_line(exc)})") from None
        errors = reader_errors()
        try:
            mcap = _mcap_spans(owner)
        except errors:
            mcap = None  # the message stream below reports what is wrong
        if mcap is not None:
            return mcap
        try:
            for conn, log_ns, _ in self._reader.messages():
                lo, hi = spans.get(conn.topic, (log_ns, log_ns))
                spans[conn.topic] = (min(lo, log_ns), max(hi, log_ns))
        except errors as exc:
            raise DatasetError(f"{self.path}: cannot read messages ({one_line(exc)})") from None
        return spans

    def _db3_files(self) -> list[Path]:
        if self.path.suffix == ".db3":
            return [self.path]
        if self.path.is_dir():
            return sorted(self.path.glob("*.db3"))
        return []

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
        errors = reader_errors()
        stream = self._reader.messages(connections=self._selected(topics))
        count = 0
        while True:
            try:
                item = next(stream, None)
            except errors as exc:
                raise DatasetError(f"{self.path}: cannot read message {count + 1} ({one_line(exc)})") from None
            if item is None:
                return
            count += 1
            conn, log_ns, raw = item
            yield conn.topic, log_ns, bytes(raw)

    def msgtype_of(self, topic: str) -> str:
        """The topic's message type spelled the rosbags way, pkg/msg/Name."""
        return self._msgtype[topic]
