"""Publish a bag's messages over the live transport with their original timing, scaled by a rate.

ROS 2 bags hold CDR already: their bytes are published as they are. ROS 1 messages are converted
field by field to their ROS 2 definitions (Header.seq dropped) and encoded to CDR. The last
message of each latched topic (/tf_static) is published again every `latched_every_s`, so that a
process that joins late still learns the extrinsics, as a transient-local subscriber would; one
logged before `start_s` goes out with the first message.

`inject(topic, log_ns, payload) -> list[bytes]` lets tests and demos drop (return []), duplicate
or corrupt messages on the way out.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator

from datasets.bags import BagReader
from datasets.carmen import is_carmen_log
from datasets.live_buffer import log
from datasets.errors import DatasetError, TopicError
from datasets.wording import counted

Inject = Callable[[str, int, bytes], list]
LATCHED_TOPICS = ("tf_static",)


@dataclass(frozen=True)
class ReplayConfig:
    """rate : bag seconds per wall second (2.0 = twice real time).  topics : () = every topic.
    wait_for_subscribers_s : wait this long for a subscriber of each sensor topic before starting
    (0: start at once).  latched_every_s : republish period of latched topics."""

    rate: float = 1.0
    topics: tuple[str, ...] = ()
    wait_for_subscribers_s: float = 0.0
    latched_every_s: float = 1.0
    start_s: float | None = None
    end_s: float | None = None

    def __post_init__(self):
        if math.isinf(self.rate):  # the timing is what a replay is for: no "as fast as possible" mode
            raise DatasetError(f"replay --rate must be a finite positive number, got {self.rate:g}")
        if not self.rate > 0:
            raise DatasetError(f"replay rate must be positive, got {self.rate}")
        if any(v is not None and not math.isfinite(v) for v in (self.start_s, self.end_s, self.wait_for_subscribers_s)):
            raise DatasetError("replay --start, --end and --wait must be numbers of seconds")
        if self.wait_for_subscribers_s < 0:
            raise DatasetError(f"replay --wait must be 0 or more seconds, got {self.wait_for_subscribers_s:g}")
        for option, value in (("--start", self.start_s), ("--end", self.end_s)):
            if value is not None and value < 0:
                raise DatasetError(f"replay {option} {value:g} s is before the bag's start "
                                   "(--start and --end count from its first message)")
        if not self.latched_every_s > 0:
            raise DatasetError(f"latched_every_s must be positive, got {self.latched_every_s}")


def _latched(topic: str) -> bool:
    return topic.strip("/").split("/")[-1] in LATCHED_TOPICS


def _payloads(reader: BagReader, topics: list[str], distro: str) -> Iterable[tuple[str, int, bytes]]:
    """(topic, log_ns, CDR bytes) in log-time order."""
    if not reader.ros1:
        yield from reader.raw_messages(topics)
        return
    from datasets.live_codec import encode, ros1_to_ros2

    for topic, log_ns, message in reader.messages(topics):
        msgtype = reader.msgtype_of(topic)
        yield topic, log_ns, encode(msgtype, ros1_to_ros2(message, msgtype, distro), distro)


def _read_on(payloads: Iterable[tuple[str, int, bytes]], sent: Counter,
             bag_start_ns: int) -> Iterator[tuple[str, int, bytes]]:
    """`payloads`; damage met on the way is refused with what had been published before it (the
    subscribers have that much of the bag)."""
    last_ns = None
    try:
        for item in payloads:
            yield item
            last_ns = item[1]
    except DatasetError as exc:
        sent_n = sum(sent.values())
        upto = f" up to {(last_ns - bag_start_ns) / 1e9:.3f} s" if sent_n and last_ns is not None else ""
        raise DatasetError(f"{exc}; the replay stopped there, {counted(sent_n, 'message')}{upto} published") from None


def _with_definitions(reader: BagReader, topics: list[str], store, requested: bool) -> tuple[list[str], dict]:
    """(topics to publish, {topic: type} left out): a type without a ROS 2 definition in the typestore
    (a vendor's own message) cannot be keyed or converted; asked for by --topics it is refused, else the
    bag's other topics go out and the left-out ones are named."""
    skipped = {t: reader.msgtype_of(t) for t in topics if reader.msgtype_of(t) not in store.types}
    if skipped and requested:
        topic, msgtype = next(iter(skipped.items()))
        raise TopicError(f"topic {topic} carries {msgtype}, which has no ROS 2 definition here: it cannot be published")
    for topic, msgtype in skipped.items():
        log.warning("%s (%s) is not published: its type has no ROS 2 definition here", topic, msgtype)
    return [t for t in topics if t not in skipped], skipped


def _select_topics(reader: BagReader, requested: tuple[str, ...]) -> list[str]:
    if not requested:
        return [t for t, info in reader.topics.items() if info.count > 0]
    known = {t.strip("/"): t for t in reader.topics}
    out = []
    for name in requested:
        topic = name if name in reader.topics else known.get(name.strip("/"))
        if topic is None:
            raise TopicError(f"topic {name} not in {reader.path.name} (topics: {', '.join(reader.topics) or 'none'})")
        out.append(topic)
    return out


def _wait_for_consumer(sensors: list, publishers: list, topics: list[str], timeout_s: float,
                       stop: threading.Event) -> bool:
    """Wait up to `timeout_s` for a subscriber of a sensor topic, saying so when none is there at
    once (orchard-replay waits 60 s: a consumer started with it subscribes after its start-up, 4-26 s
    on 2 loaded cores); then the other topics' subscribers (tf_static included, whose first message
    would otherwise be lost) get a moment to match too. True when one matched (or no wait)."""
    from datasets.live import wait_for_subscribers

    if timeout_s <= 0:
        return True
    sensor_topics = ", ".join(t for t in topics if not _latched(t))
    matched = wait_for_subscribers(sensors, min(timeout_s, 0.5), stop)
    if not matched and timeout_s > 0.5 and not stop.is_set():
        log.info("waiting up to %g s for a subscriber of %s (--wait 0 starts at once)", timeout_s, sensor_topics)
        matched = wait_for_subscribers(sensors, timeout_s - 0.5, stop)
    if matched:
        wait_for_subscribers(publishers, 0.0, stop, settle_s=2.0)
    elif not stop.is_set():
        log.warning("no subscriber of %s within %g s: publishing anyway; a consumer that starts later "
                    "misses the start of the bag (start it first, or raise --wait)", sensor_topics, timeout_s)
    return matched


def _replay_range(reader: BagReader, cfg: ReplayConfig) -> tuple[int, int]:
    """The log times (ns) that `cfg`'s --start / --end pick; refused before any subscriber is waited for
    when they hold nothing."""
    first_ns = reader.start_ns + round((cfg.start_s or 0.0) * 1e9)
    last_ns = reader.end_ns if cfg.end_s is None else reader.start_ns + round(cfg.end_s * 1e9)
    if last_ns < first_ns or first_ns > reader.end_ns:
        end = "the end" if cfg.end_s is None else f"{cfg.end_s:g} s"
        raise DatasetError(f"replay range {cfg.start_s or 0.0:g} s to {end} is empty: the bag spans "
                           f"{(reader.end_ns - reader.start_ns) / 1e9:.1f} s (--start and --end count from its first message)")
    return first_ns, last_ns


def replay_bag(path: str | Path, session, cfg: ReplayConfig | None = None, stop: threading.Event | None = None,
               inject: Inject | None = None, progress: Callable[[float, float], None] | None = None) -> dict:
    """Publish the bag at `path` through `session` (a datasets.live.LiveSession); returns the summary.

    Messages leave at start + (log time - first log time) / rate of the wall clock; `stop` ends
    the replay early. The summary gives messages per topic, how late the schedule ran (p50/max).
    A CARMEN log goes out as `datasets.carmen_bag.carmen_to_bag` writes it (/scan, /odom, /tf, /tf_static).
    """
    path = Path(path)
    if not (path.is_file() and is_carmen_log(path)):
        return _replay(path, session, cfg, stop, inject, progress)
    import tempfile

    from datasets.carmen_bag import carmen_to_bag

    with tempfile.TemporaryDirectory(prefix="orchard-replay-") as folder:
        bag = Path(folder) / "bag"
        carmen_to_bag(path, bag)
        return {**_replay(bag, session, cfg, stop, inject, progress), "bag": str(path)}


def _replay(path: Path, session, cfg: ReplayConfig | None, stop: threading.Event | None, inject: Inject | None,
            progress: Callable[[float, float], None] | None) -> dict:
    from datasets.live_codec import typestore

    cfg = cfg or ReplayConfig()
    stop = stop or threading.Event()
    distro = session.cfg.distro
    with BagReader(path) as reader:
        topics = _select_topics(reader, cfg.topics)
        first_ns, last_ns = _replay_range(reader, cfg)
        store = typestore(distro)
        topics, skipped = _with_definitions(reader, topics, store, bool(cfg.topics))
        publishers = {t: session.publisher(t, reader.msgtype_of(t), drop_when_congested=False) for t in topics}
        sensors = [p for t, p in publishers.items() if not _latched(t)]
        matched = _wait_for_consumer(sensors, list(publishers.values()), topics, cfg.wait_for_subscribers_s, stop)

        sent: Counter = Counter()
        lateness_s: list[float] = []
        latched: dict[str, bytes] = {}
        total_s = (last_ns - first_ns) / 1e9 / cfg.rate
        start_wall = time.monotonic()
        next_latched = start_wall   # the latched messages logged before --start go out with the first message
        for topic, log_ns, payload in _read_on(_payloads(reader, topics, distro), sent, reader.start_ns):
            if stop.is_set() or log_ns > last_ns:
                break
            if log_ns < first_ns:
                if _latched(topic):
                    latched[topic] = payload
                continue
            due = start_wall + (log_ns - first_ns) / 1e9 / cfg.rate
            while True:
                now = time.monotonic()
                if now >= next_latched:
                    for name, raw in latched.items():
                        publishers[name].put_bytes(raw)
                    while next_latched <= now:  # on the period's grid: a late wake-up does not push the next one
                        next_latched += cfg.latched_every_s
                wait = due - now
                if wait <= 0 or stop.is_set():
                    break
                stop.wait(min(wait, max(next_latched - now, 0.0)))
            lateness_s.append(max(time.monotonic() - due, 0.0))
            if _latched(topic):
                latched[topic] = payload
            for out in (inject(topic, log_ns, payload) if inject is not None else [payload]):
                publishers[topic].put_bytes(out)
                sent[topic] += 1
            if progress is not None and sum(sent.values()) % 100 == 0:
                progress(time.monotonic() - start_wall, total_s)
        elapsed = time.monotonic() - start_wall

    import numpy as np

    late = np.asarray(lateness_s) * 1e3
    return {
        "bag": str(path), "rate": cfg.rate, "topics": {t: int(sent[t]) for t in topics},
        "messages": int(sum(sent.values())), "wall_s": elapsed, "bag_s": reader.duration_s,
        "subscribers_matched": matched, "stopped_early": stop.is_set(), "not_published": skipped,
        "lateness_p50_ms": float(np.median(late)) if late.size else 0.0,
        "lateness_max_ms": float(late.max()) if late.size else 0.0,
    }
