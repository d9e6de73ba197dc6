"""ROS 1 bags that rosbags cannot open as they are: header checks, and an index rebuilt from the chunks.

A recorder that dies, or a copy cut short, leaves the index records at the end of a `.bag`
damaged or missing while the chunks before them hold every message. A recorder that died also
leaves the header's index position at 0 and may leave a last record cut off: such a bag keeps its
complete chunks (the note says where it was cut). A bag whose header points at an index beyond
its end is a copy cut short and is refused: the full file exists somewhere. `open_ros1` first lets
rosbags read the index; when that fails it scans the chunks instead (what `rosbag reindex` does)
and says so in the note it returns, naming the index record that is damaged.
"""

from __future__ import annotations

import os
import re
from collections import defaultdict
from io import BytesIO
from pathlib import Path

from datasets.bag_damage import definition_problem
from datasets.errors import DatasetError
from datasets.rosbags_errors import one_line, reader_errors

ROS1_MAGIC = b"#ROSBAG V2.0\n"
# What the recovery did to each bag read in this process, {path: note}: commands report it.
RECOVERED: dict[str, str] = {}


def starts_with_ros1_magic(path: Path) -> bool:
    """Whether the file begins with the ROS 1 bag magic line, whatever its suffix."""
    with path.open("rb") as bio:
        return bio.read(len(ROS1_MAGIC)) == ROS1_MAGIC


def _check_header(path: Path) -> int:
    """The header's index position (0: the recorder never wrote its index); DatasetError for an empty
    file, a missing magic line, an unreadable bag header or an index past the end."""
    from rosbags.rosbag1.reader import Header, RecordType, ReaderError

    size = path.stat().st_size
    with path.open("rb") as bio:
        magic = bio.read(len(ROS1_MAGIC))
        if magic != ROS1_MAGIC:
            if not magic:
                raise DatasetError(f"{path}: empty file, not a ROS 1 bag")
            raise DatasetError(f"{path}: not a ROS 1 bag (no '#ROSBAG V2.0' header)")
        try:
            header = Header.read(bio, RecordType.BAGHEADER)
            index_pos = header.get_uint64("index_pos")
        except ReaderError as exc:
            raise DatasetError(f"{path}: truncated or corrupt ROS 1 bag header ({one_line(exc)})") from None
    if index_pos > size:
        raise DatasetError(f"{path}: truncated ROS 1 bag: index expected at byte {index_pos}, file has {size} bytes")
    return index_pos


def _field_problem(exc: BaseException) -> str:
    """What a rosbags 'Could not read string field' error of a record's field means, in words."""
    text = one_line(exc)
    field = re.fullmatch(r"Could not read \w+ field '(\w+)'\.", text)
    if field is None:
        return text
    name = field[1].replace("md5sum", "MD5 sum").replace("_", " ")
    if isinstance(exc.__cause__, KeyError):
        return f"has no {name} field"
    if isinstance(exc.__cause__, UnicodeDecodeError):
        return f"holds a {name} that is not UTF-8 text"
    return f"holds an unreadable {name}"


def _damaged_index_record(path: Path, index_pos: int) -> str | None:
    """The first record of the index at `index_pos` (connections, then chunk infos) that rosbags
    cannot read, in words: 'the connection record for TOPIC at byte N holds ...'; None when all read."""
    from rosbags.rosbag1.reader import Header, ReaderError, RecordType

    with path.open("rb") as bio:
        bio.readline()
        header = Header.read(bio, RecordType.BAGHEADER)
        counts = header.get_uint32("conn_count"), header.get_uint32("chunk_count")
        bio.seek(index_pos)
        for kind, count in zip(("connection", "chunk info"), counts):
            for _ in range(count):
                pos, topic = bio.tell(), ""
                try:
                    record = Header.read(bio, RecordType.CONNECTION if kind == "connection" else RecordType.CHUNK_INFO)
                    if kind == "connection":
                        topic = f" for {record.get_string('topic')}"
                        data = Header.read(bio)
                        for field in ("type", "md5sum", "message_definition"):
                            data.get_string(field)
                    else:
                        bio.seek(8 * record.get_uint32("count"), os.SEEK_CUR)
                except (ReaderError, ValueError) as exc:
                    return f"the {kind} record{topic} at byte {pos} {_field_problem(exc)}"
    return None


def _index_problem(exc: BaseException, path: Path, index_pos: int) -> str:
    """Why rosbags could not open the ROS 1 bag at `path` by its index, in one sentence."""
    from rosbags.rosbag1 import Reader

    if not str(exc):
        return f"{type(exc).__name__} in the index records"
    if not str(exc).startswith("Bag index looks damaged"):  # rosbags quotes the error's args tuple
        return definition_problem(one_line(exc), lambda: Reader(path))
    try:
        found = _damaged_index_record(path, index_pos)
    except Exception:  # the index is damaged beyond naming a record
        found = None
    return found or "the index records at its end are damaged"


def _rebuilt_reader_class(keep_cut_tail: bool, index_pos: int):
    """A rosbags ROS 1 reader whose `open` rebuilds the index from the chunks instead of trusting
    the index records at the end of the file, which start at `index_pos` (0: none) and are not read.
    With `keep_cut_tail` a record cut off by the end of the file ends the scan (`cut_at` is its
    byte) instead of failing it: a recording whose recorder died keeps the chunks it completed, as
    `rosbag reindex` recovers them."""
    from rosbags.interfaces import Connection, ConnectionExtRosbag1, MessageDefinition, MessageDefinitionFormat
    from rosbags.rosbag1 import Reader
    from rosbags.rosbag1.reader import (
        Chunk, ChunkInfo, Header, IndexData, ReaderError, RecordType, decompressors, normalize, read_uint32,
    )
    from rosbags.typesys.msg import normalize_msgtype

    class ReindexedRos1Reader(Reader):
        cut_at: int | None = None

        def _connection(self, header, bio, where: str) -> Connection:
            conn_id = header.get_uint32("conn")
            topic = normalize(header.get_string("topic"))
            try:
                return self._read_connection(conn_id, topic, bio)
            except ReaderError as exc:
                raise ReaderError(f"the connection record for {topic} {where} {_field_problem(exc)}") from None

        def _read_connection(self, conn_id: int, topic: str, bio) -> Connection:
            data = Header.read(bio)
            latching = data.get_string("latching") if "latching" in data else None
            # Bags from before ROS Diamondback define Header as roslib/Header.
            msgdef = data.get_string("message_definition").replace("MSG: roslib/Header\n", "MSG: std_msgs/Header\n")
            return Connection(
                conn_id, topic, normalize_msgtype(data.get_string("type")),
                MessageDefinition(MessageDefinitionFormat.MSG, msgdef),
                data.get_string("md5sum"), 0,
                ConnectionExtRosbag1(data.get_string("callerid") if "callerid" in data else None,
                                     int(latching) if latching not in (None, "") else None),
                self,
            )

        def _scan_chunk(self, chunk_pos: int, raw: bytes, connections: dict, indexes: dict) -> tuple[int, int]:
            bio = BytesIO(raw)
            start, end = 2**63 - 1, 0
            while bio.tell() < len(raw):
                offset = bio.tell()
                header = Header.read(bio)
                op = header.get_uint8("op")
                if op == RecordType.CONNECTION:
                    conn = self._connection(header, bio, f"in the chunk at byte {chunk_pos}")
                    connections.setdefault(conn.id, conn)
                elif op == RecordType.MSGDATA:
                    time = header.get_time("time")
                    indexes[header.get_uint32("conn")].append(IndexData(time, chunk_pos, offset))
                    start, end = min(start, time), max(end, time + 1)
                    bio.seek(read_uint32(bio), os.SEEK_CUR)
                else:
                    bio.seek(read_uint32(bio), os.SEEK_CUR)
            return start, end

        def open(self) -> None:
            try:
                self._rebuild_index()
            except BaseException:
                if self.bio is not None:
                    self.bio.close()
                    self.bio = None
                raise

        def _stop_at_cut(self, pos: int) -> bool:
            if keep_cut_tail:
                self.cut_at = pos
            return keep_cut_tail

        def _rebuild_index(self) -> None:
            self.bio = self.path.open("rb")
            size = os.fstat(self.bio.fileno()).st_size
            self.bio.readline()
            connections: dict[int, Connection] = {}
            indexes: dict[int, list] = defaultdict(list)
            # The index records at the end, possibly what is damaged, are only checked to be whole:
            # the chunks before them define every connection and message the index lists.
            in_index = False
            while self.bio.tell() < size:
                pos = self.bio.tell()
                in_index = in_index or pos == index_pos
                try:
                    header = Header.read(self.bio)
                    op = header.get_uint8("op")
                    datasize = read_uint32(self.bio)
                except (ReaderError, ValueError) as exc:
                    if in_index and self.bio.tell() < size:
                        break
                    if self.bio.tell() >= size:
                        if self._stop_at_cut(pos):
                            break
                        raise DatasetError(f"truncated ROS 1 bag: record at byte {pos} is cut off by the end of the file ({size} bytes)") from None
                    raise DatasetError(f"corrupt ROS 1 bag: record at byte {pos} cannot be read ({one_line(exc)})") from None
                datapos = self.bio.tell()
                if op == RecordType.IDXDATA:
                    # The record's own length is what breaks in damaged bags: the spec fixes it
                    # at 12 bytes (time + offset) per indexed message.
                    datasize = 12 * header.get_uint32("count")
                elif op == RecordType.CHUNK_INFO:
                    datasize = 8 * header.get_uint32("count")
                if datapos + datasize > size:
                    if self._stop_at_cut(pos):
                        break
                    raise DatasetError(
                        f"truncated ROS 1 bag: record at byte {pos} is cut off by the end of the file ({size} bytes)")
                if op == RecordType.CHUNK:
                    compression = header.get_string("compression")
                    if compression not in decompressors:
                        raise DatasetError(f"chunk at byte {pos} uses unsupported compression '{compression}'")
                    chunk = Chunk(datasize, datapos, decompressors[compression])
                    self.chunks[pos] = chunk
                    raw = chunk.decompressor(self.bio.read(datasize))
                    start, end = self._scan_chunk(pos, raw, connections, indexes)
                    self.chunk_infos.append(ChunkInfo(pos, start, end, {}))
                elif op == RecordType.CONNECTION and not in_index:
                    self.bio.seek(datapos - 4)  # its data is itself a length-prefixed header
                    conn = self._connection(header, self.bio, f"at byte {pos}")
                    connections.setdefault(conn.id, conn)
                self.bio.seek(datapos + datasize)
            if self.cut_at is not None and not self.chunk_infos:
                raise DatasetError(f"truncated ROS 1 bag: cut off at byte {self.cut_at} of {size}, before its first complete chunk")
            self.indexes = {cid: sorted(indexes[cid]) for cid in connections}
            self.connections = [conn._replace(msgcount=len(self.indexes[cid])) for cid, conn in sorted(connections.items())]

    return ReindexedRos1Reader


def open_ros1(path: Path):
    """(open AnyReader on the `.bag` at `path`, note or None): the note says when the index was rebuilt."""
    from rosbags.highlevel import AnyReader

    errors = reader_errors()
    index_pos = _check_header(path)
    reader = AnyReader([path])
    try:
        reader.open()
        return reader, None
    except errors as exc:
        index_problem = _index_problem(exc, path, index_pos)
    rebuilt = _rebuilt_reader_class(keep_cut_tail=index_pos == 0, index_pos=index_pos)
    reader = AnyReader([path])
    reader.readers = [rebuilt(path)]
    try:
        reader.open()
    except DatasetError as exc:
        raise DatasetError(f"{path}: {exc}") from None
    except errors as exc:
        raise DatasetError(f"{path}: unreadable ROS 1 bag ({index_problem}); rebuilding its index from the chunks "
                           f"failed too ({definition_problem(one_line(exc), lambda: rebuilt(path))})") from None
    note = f"index unreadable ({index_problem}); rebuilt from the chunks"
    cut_at = reader.readers[0].cut_at
    if cut_at is not None:
        note += (f"; the recording ends in a record cut off at byte {cut_at} of {path.stat().st_size}: "
                 f"read the {len(reader.readers[0].chunk_infos)} complete chunks before it")
    RECOVERED[str(path)] = note
    return reader, note
