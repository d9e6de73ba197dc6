"""Damage in a bag named in words where rosbags fails without saying what is wrong, or says
nothing at all: a stored message definition that does not parse or does not give the type hash
stored with it (its topic and type, not the definition's text or the hashes), a ROS 2 topic whose
storage file disagrees with metadata.yaml (rosbags then silently reads none of its messages), and a
ROS 1 message whose record disagrees with the index."""

from __future__ import annotations

import heapq
import re
from itertools import islice
from pathlib import Path


# 1. Message definitions.
def unparsable_definition(connections) -> str | None:
    """'the message definition stored for TOPIC (TYPE) does not parse' for the first of the rosbags
    `connections` whose definition rosbags cannot parse; None when every one parses."""
    for conn in connections:
        try:
            _parse(conn.msgdef, conn.msgtype)
        except Exception:  # rosbags' TypesysError, or any other failure of its parser on garbage
            return f"the message definition stored for {conn.topic} ({conn.msgtype}) does not parse"
    return None


def _parse(msgdef, msgtype: str) -> None:
    """Parse a stored definition as AnyReader does when it opens a bag."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if msgdef.format == MessageDefinitionFormat.MSG:
        get_types_from_msg(msgdef.data, msgtype)
    elif msgdef.format == MessageDefinitionFormat.IDL:
        sep = "=" * 80 + "\n"
        many = msgdef.data.startswith(f"{sep}IDL: ")  # several IDL files, each after a header line
        for idl in [p.split("\n", 1)[1] for p in msgdef.data.split(sep)[1:]] if many else [msgdef.data]:
            get_types_from_idl(idl)


def definition_problem(text: str, open_reader) -> str:
    """`text` (rosbags' one-line error), or for a 'Could not parse' or 'hash mismatch' one, which topic's
    definition it is: `open_reader()` gives a context manager of the bag's reader on its own, whose
    connections are tried."""
    mismatch = re.fullmatch(r"Message type '([^']+)' hash mismatch \S+ != \S+", text)
    if mismatch:
        return _hash_mismatch(mismatch[1], open_reader)
    if not text.startswith("Could not parse"):
        return text
    try:
        with open_reader() as bag:
            found = unparsable_definition(bag.connections)
    except Exception:  # the bag does not open on its own either: keep the parse error, shortened
        found = None
    return found or "a stored message definition does not parse"


def _hash_mismatch(msgtype: str, open_reader) -> str:
    """The topics of `msgtype` whose stored definition does not give the type hash (ROS 2 RIHS01, ROS 1
    MD5 sum) stored beside it, in words: one of the two was damaged after recording."""
    try:
        with open_reader() as bag:
            topics = sorted({c.topic for c in bag.connections if c.msgtype == msgtype})
    except Exception:  # the bag does not open on its own either: the type alone
        topics = []
    what = f"{', '.join(topics)} ({msgtype})" if topics else msgtype
    return f"the message definition stored for {what} differs from the type hash stored with it; the bag is corrupt"


# 2. ROS 2 metadata.yaml against its storage files.
def missing_from_storage(bag) -> str | None:
    """For a rosbags ROS 2 reader `bag` of a bag folder: the first topic of which metadata.yaml lists more
    messages than its storage files hold under that topic, type, QoS and type hash (rosbags pairs them so
    and reads nothing of a topic without a pair), in words; None when every topic is held whole."""
    folder = getattr(bag, "storage", None)
    storages = getattr(folder, "storages", None)
    if not storages:  # a .db3 or .mcap opened on its own: its tables are the only list
        return None
    stored = [(s.path.name, c) for s in storages for c in s.connections]
    for listed in folder.connections:
        held = sum(c.msgcount for _, c in stored if _pairs(listed, c))
        if held < listed.msgcount:
            files = ", ".join(s.path.name for s in storages)
            verb = "holds" if len(storages) == 1 else "hold"
            what = (f"{verb} {held}" if held else
                    f"{verb} none of them ({_difference(listed, [(n, c) for n, c in stored if c.topic == listed.topic])})")
            return (f"metadata.yaml lists {listed.msgcount} messages on {listed.topic} ({listed.msgtype}), "
                    f"{files} {what}; the bag is corrupt")
    return None


def _pairs(listed, stored) -> bool:
    """rosbags' rule (rosbag2 DirectoryReader.messages) for a metadata connection and a storage one."""
    return (stored.topic == listed.topic and stored.msgtype == listed.msgtype and stored.ext == listed.ext
            and (not stored.digest or not listed.digest or stored.digest == listed.digest))


def _difference(listed, same_topic: list) -> str:
    """What differs between metadata.yaml's entry and the storage file's of the same topic."""
    if not same_topic:
        return f"no topic {listed.topic} there"
    name, stored = same_topic[0]
    if stored.msgtype != listed.msgtype:
        return f"type {stored.msgtype} in {name}"
    if stored.ext.serialization_format != listed.ext.serialization_format:
        return f"serialization format {stored.ext.serialization_format!r} in {name}"
    what = "QoS profiles differ" if stored.ext != listed.ext else "type hash differs"
    return f"its {what} in {name} from metadata.yaml's"


# 3. ROS 1 messages against the index.
def ros1_misread(bag, connections, start: int | None, stop: int | None, number: int, exc: BaseException,
                 bag_start_ns: int) -> str | None:
    """Message `number` (1-based) of a rosbags ROS 1 reader `bag`'s stream over `connections` within
    [start, stop), that failed with `exc`, in words: its topic, index time and chunk, and what the
    failure means; None when the index holds no such message."""
    indexes = [[(*entry, conn.topic) for entry in bag.indexes.get(conn.id, [])] for conn in connections]
    entries = (e for e in heapq.merge(*indexes) if (start is None or e[0] >= start) and (stop is None or e[0] < stop))
    entry = next(islice(entries, number - 1, None), None)
    if entry is None:
        return None
    time_ns, chunk_pos, _, topic = entry
    if isinstance(exc, AssertionError):
        problem = "the record there has another time than the index gives; the chunk or the index is corrupt"
    elif isinstance(exc, KeyError):
        problem = f"the record there names connection {exc.args[0]}, which the bag does not define; the chunk is corrupt"
    else:
        problem = " ".join(str(exc).split())[:200] or type(exc).__name__
    return f"{topic} at {(time_ns - bag_start_ns) / 1e9:.3f} s, in the chunk at byte {chunk_pos}: {problem}"


# 4. ROS 2 storage files whose bytes do not read. rosbags says only what failed ('database disk
# image is malformed', a number too large, a zstd error), not where: the chunk or row it was reading
# is found from its frames or by reading the file again, on the failure path only.
def unread_ros2_message(bag, connections, after_ns: int | None, exc: BaseException, bag_start_ns: int) -> str | None:
    """Where a rosbags ROS 2 reader `bag`'s message stream over `connections` failed with `exc` after its
    message at log time `after_ns` (None: before the first), in words: 'TOPIC at T s: the bag is damaged: ...'
    for a message, the chunk and its topics and times for an MCAP chunk; None when not found."""
    frames = _rosbags_frames(exc)
    chunk = frames.get("msgsrc", {}).get("chunk")
    if chunk is not None:
        mcap = getattr(frames.get("messages", {}).get("self"), "path", None)
        verb = "decompress" if "decompress" in frames else "read"
        return _chunk_problem(chunk, frames["msgsrc"].get("channel_map", {}), mcap, verb, exc, bag_start_ns)
    if "_storage_failed" in frames:  # a storage file's own stream: an sqlite3 row is found by reading again
        for path in _sqlite_files(bag):
            row = _unreadable_row(path, [c.topic for c in connections], after_ns)
            if row is not None:
                return (f"{row[0]} at {(row[1] - bag_start_ns) / 1e9:.3f} s: the bag is damaged: its row in {path.name} "
                        f"does not read ({_cause(exc)})")
        return None
    current = frames.get("messages", {})  # per-message compression: the message read, its bytes not decompressed
    conn, stamp = current.get("storage_conn"), current.get("timestamp")
    if conn is None or stamp is None:
        return None
    return (f"{conn.topic} at {(stamp - bag_start_ns) / 1e9:.3f} s: the bag is damaged: its compressed bytes do not "
            f"decompress ({_cause(exc)})")


def _rosbags_frames(exc: BaseException) -> dict[str, dict]:
    """{function name: its locals} of the rosbags frames `exc` passed through, innermost last;
    '_storage_failed' is there when a storage file's reader (sqlite3, MCAP) raised."""
    chain = [exc]
    while chain[-1].__cause__ is not None and len(chain) < 5:  # AnyReaderError from ReaderError
        chain.append(chain[-1].__cause__)
    frames = {}
    for tb in (e.__traceback__ for e in chain):
        while tb is not None:
            code = tb.tb_frame.f_code
            if "rosbags" in code.co_filename:
                frames[code.co_name] = tb.tb_frame.f_locals
                if "storage_" in Path(code.co_filename).name:
                    frames["_storage_failed"] = {}
            tb = tb.tb_next
    return frames


def _chunk_problem(chunk, channel_map: dict, mcap, verb: str, exc: BaseException, bag_start_ns: int) -> str:
    """An MCAP chunk (rosbags' ChunkInfo) of the file `mcap` that does not `verb` (read, decompress), by its
    byte, topics and times."""
    topics = sorted({channel_map[cid].topic for cid in chunk.channel_count if cid in channel_map})
    span = "-".join(f"{(t - bag_start_ns) / 1e9:.3f}" for t in (chunk.message_start_time, chunk.message_end_time))
    where = f"the chunk at byte {chunk.chunk_start_offset} of {Path(mcap).name if mcap else 'the MCAP file'}"
    return f"the bag is damaged: {where} ({', '.join(topics)} at {span} s) does not {verb}: {_cause(exc)}"


def _cause(exc: BaseException) -> str:
    """The library's words for a failure, folded to one line (its type where it says nothing)."""
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def mcap_open_problem(exc: BaseException) -> str | None:
    """An MCAP file whose summary (the topics and chunks listed at its end) or records did not read as
    rosbags opened it, failing with `exc`, in words; None for a failure elsewhere."""
    frames = _rosbags_frames(exc)
    for step, part in (("read_index", "the summary at the end of {} (its topics and chunks) does not read"),
                       ("meta_scan", "the records of {} do not read")):
        path = getattr(frames.get(step, {}).get("self"), "path", None)
        if path is not None:
            return f"the bag is damaged: {part.format(Path(path).name)}: {_cause(exc)}"
    return None


def sqlite_open_problem(path, exc: BaseException) -> str | None:
    """The part of the sqlite3 storage file `path` that does not read, in words: a table rosbags reads
    as it opens the bag, the messages past the last that reads (its topic and time), or their time
    index; None when every part reads (the failure lies elsewhere)."""
    import sqlite3

    cut = _sqlite_cut(Path(path))
    if cut:
        return f"the bag is damaged: {cut}"
    con = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
    try:
        con.execute("SELECT name FROM sqlite_master").fetchall()
        part = _sqlite_damage(con, Path(path).name)
    except sqlite3.DatabaseError:  # not even its list of tables: the file's own words stay
        part = None
    finally:
        con.close()
    cause = re.sub(r"^Cannot open database .*?: ", "", _cause(exc))  # rosbags' words name the file again
    return f"the bag is damaged: {part}: {cause}" if part else None


def _sqlite_cut(path: Path) -> str | None:
    """'NAME is cut off: ...' when the sqlite3 file is shorter than its header says (a copy or a
    recording that stopped); None otherwise or when the header does not say."""
    with path.open("rb") as f:
        header = f.read(100)
    if len(header) < 100 or not header.startswith(b"SQLite format 3\0"):
        return None
    page = int.from_bytes(header[16:18], "big")
    page = 65536 if page == 1 else page
    pages = int.from_bytes(header[28:32], "big")
    valid = header[24:28] == header[92:96]  # the page count is kept up to date only then
    size = path.stat().st_size
    if not valid or not pages or size >= pages * page:
        return None
    return f"{path.name} is cut off: {size} of the {pages * page} bytes its header gives"


def _sqlite_damage(con, name: str) -> str | None:
    """What of the rosbag2 tables of the open sqlite3 connection `con` (file `name`) does not read."""
    import sqlite3

    names = {}
    for table, query in (("topics", "SELECT id, name FROM topics"), ("message_definitions", "SELECT * FROM message_definitions")):
        try:
            rows = con.execute(query).fetchall()
        except sqlite3.OperationalError as err:
            if "no such table" in str(err):  # older bags have no message_definitions
                continue
            return f"the {table} table of {name} does not read"
        except sqlite3.DatabaseError:
            return f"the {table} table of {name} does not read"
        names = names or {row[0]: row[1] for row in rows}
    count, first, last = 0, None, None
    try:
        for topic_id, stamp in con.execute("SELECT topic_id, timestamp FROM messages"):  # in the order stored
            count, last = count + 1, (names.get(topic_id, f"topic {topic_id}"), stamp)
            first = stamp if first is None else first
    except sqlite3.DatabaseError:
        if last is None:
            return f"the messages of {name} do not read from the first"
        return (f"the messages of {name} do not read past the {_ordinal(count)} ({last[0]} at "
                f"{(last[1] - first) / 1e9:.3f} s after the first)")
    try:  # the time index, walked whole and at its ends as rosbags does for the bag's span
        for _ in con.execute("SELECT timestamp FROM messages ORDER BY timestamp"):
            pass
        con.execute("SELECT min(timestamp), max(timestamp) FROM messages").fetchone()
    except sqlite3.DatabaseError:
        return f"the time index of the messages of {name} does not read"
    return None


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _sqlite_files(bag) -> list:
    """The sqlite3 storage files of a rosbags ROS 2 reader `bag` (a folder's, or a .db3 opened on its own)."""
    storage = getattr(bag, "storage", None)
    storages = getattr(storage, "storages", None) or [storage]
    return [s.path for s in storages if type(s).__name__ == "Sqlite3Reader"]


def _unreadable_row(path, topics: list[str], after_ns: int | None, limit: int = 10_000) -> tuple[str, int] | None:
    """(topic, log time ns) of the first message of `topics` at or after `after_ns` in the sqlite3 file
    `path` whose bytes sqlite cannot read, within `limit` rows; None when they all read."""
    import sqlite3

    con = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
    try:
        marks = ",".join("?" * len(topics))
        rows = con.execute(f"SELECT messages.id, name, timestamp FROM messages JOIN topics ON topic_id = topics.id "
                           f"WHERE name IN ({marks}) AND timestamp >= ? ORDER BY timestamp LIMIT ?",
                           (*topics, after_ns if after_ns is not None else -2**63, limit)).fetchall()
        for row_id, topic, stamp in rows:
            try:
                con.execute("SELECT data FROM messages WHERE id = ?", (row_id,)).fetchone()
            except sqlite3.DatabaseError:
                return topic, stamp
        return None
    except sqlite3.DatabaseError:  # not even the rows' topics and times read
        return None
    finally:
        con.close()
