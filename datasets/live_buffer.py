"""Bounded buffers and counters for live topics: a slow consumer never grows a queue.

`LatestBuffer` keeps at most `capacity` items; when full, the oldest is dropped and counted. The
consumer takes the newest item and the older ones still waiting are counted as superseded. Every
message a subscriber sees ends in exactly one of: processed, dropped (with a reason), malformed.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger("orchard.live")


@dataclass
class TopicStats:
    """Counts of one topic: received = processed + dropped + malformed + waiting."""

    topic: str
    received: int = 0
    processed: int = 0
    malformed: int = 0
    dropped: Counter = field(default_factory=Counter)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def count(self, name: str, n: int = 1) -> None:
        """Add `n` to received, processed or malformed (from any thread)."""
        with self._lock:
            setattr(self, name, getattr(self, name) + n)

    def drop(self, reason: str, count: int = 1) -> None:
        if count:
            with self._lock:
                self.dropped[reason] += count

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "processed": self.processed, "malformed": self.malformed,
                "dropped": dict(sorted(self.dropped.items())), "dropped_total": int(sum(self.dropped.values()))}


class RateLimitedLog:
    """Logs the first problem of each topic at once, later ones at most every `interval_s` with a count."""

    def __init__(self, interval_s: float = 10.0):
        self.interval_s = interval_s
        self._last: dict[str, float] = {}
        self._suppressed: Counter = Counter()
        self._lock = threading.Lock()

    def warning(self, topic: str, message: str) -> bool:
        """Log `message` for `topic` unless one was logged within the interval; True when logged."""
        now = time.monotonic()
        with self._lock:
            last = self._last.get(topic)
            if last is not None and now - last < self.interval_s:
                self._suppressed[topic] += 1
                return False
            self._last[topic] = now
            suppressed, self._suppressed[topic] = self._suppressed[topic], 0
        more = f" ({suppressed} more since the last report)" if suppressed else ""
        log.warning("%s: %s%s", topic, message, more)
        return True


class LatestBuffer:
    """Thread-safe bounded buffer of (arrival_ns, item); the newest item wins.

    put() from the transport's threads, take_newest() / take_all() from the consumer. Overflow
    drops the oldest ("buffer_full"); items passed over by take_newest are "superseded".
    """

    def __init__(self, stats: TopicStats, capacity: int = 2, condition: threading.Condition | None = None):
        """condition : shared with other buffers so that one consumer can wait on several."""
        if capacity < 1:
            raise ValueError("buffer capacity must be >= 1")
        self.stats = stats
        self._items: deque = deque()
        self._capacity = capacity
        self._ready = condition or threading.Condition()

    def put(self, item, arrival_ns: int) -> None:
        with self._ready:
            if len(self._items) >= self._capacity:
                self._items.popleft()
                self.stats.drop("buffer_full")
            self._items.append((arrival_ns, item))
            self._ready.notify_all()

    def wait(self, timeout_s: float) -> bool:
        """Block until an item waits or the timeout passes; True when one waits."""
        with self._ready:
            return self._ready.wait_for(lambda: bool(self._items), timeout_s)

    def take_newest(self) -> tuple[int, Any] | None:
        with self._ready:
            if not self._items:
                return None
            newest = self._items.pop()
            self.stats.drop("superseded", len(self._items))
            self._items.clear()
            return newest

    def take_all(self) -> list[tuple[int, Any]]:
        with self._ready:
            items = list(self._items)
            self._items.clear()
            return items

    def __len__(self) -> int:
        with self._ready:
            return len(self._items)
