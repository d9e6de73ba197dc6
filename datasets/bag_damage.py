"""Damage in a bag named in words where rosbags fails without saying what is wrong, or says
nothing at all: a stored message definition that does not parse or does not give the type hash
stored with it (its topic and type, not the definition's text or the hashes), a ROS 2 topic whose
storage file disagrees with metadata.yaml (rosbags then silently reads none of its messages), and a
ROS 1 message whose record disagrees with the index."""

from __future__ import annotations

import heapq
import re
from itertools import islice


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
