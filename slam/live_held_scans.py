"""Scans the live localiser cannot place yet, held until what they wait for arrives.

At start-up a sweep often arrives before what it needs: the odometry over its points (a driver
publishes the odometry while and after the sweep is measured, and a robot's odometry may lag its
LiDAR by more than a sweep) or its mount (tf_static from a bridge or a replay that joins late: the
replay republishes it every second). Offline would use the scan, so it is held, in arrival order
with the scans after it, instead of dropped: retried when the odometry or the transforms change,
and dropped with its reason ("no_odometry", "no_extrinsics") when its hold is over or when
`MAX_HELD` newer scans wait behind it. A sweep held for the IMU ("no_imu", `slam.live_levelling`)
is not dropped when its hold is over: it is levelled on the samples that came.
"""

from __future__ import annotations

import bisect
import time
from collections import Counter
from dataclasses import dataclass, field

MAX_HELD = 20   # scans held at once: a second of a 20 Hz LiDAR
HOLD_S = {"no_odometry": 0.5,     # several periods of a 10-20 Hz odometry
          "no_extrinsics": 1.5,   # past orchard-replay's one-second republishing of tf_static
          "no_imu": 0.5}          # an IMU that lags the LiDAR or starts after it (levelling)


@dataclass(order=True)
class HeldScan:
    """A scan waiting for `reason`: due again once `state()` differs from `state_then` (or, given
    `until`, has reached it), or at `deadline`; ordered by arrival, then by when it was first held."""

    arrival_ns: int
    order: int
    record: object = field(compare=False)
    stats: object = field(compare=False)     # its topic's TopicStats
    reason: str = field(compare=False)
    deadline: float = field(compare=False)
    state_then: object = field(compare=False)
    until: object = field(compare=False, default=None)


class HeldScans:
    """The held scans of one session, oldest first. state(reason) : what the scans held for
    `reason` wait to change (the newest odometry stamp, the transforms' version)."""

    def __init__(self, state):
        self._state = state
        self._held: list[HeldScan] = []
        self._retrying: HeldScan | None = None   # handed back for another try
        self._count = 0
        self.started: Counter = Counter()   # scans held, by reason (once per scan and reason)
        self.expired: Counter = Counter()   # holds that ran out, by reason

    def __len__(self) -> int:
        return len(self._held)

    def hold(self, arrival_ns: int, record, stats, reason: str, until=None) -> bool:
        """Hold a scan for `reason` (True), or False when its hold for that reason is over (the
        caller drops it). A scan handed back by `take_due` keeps its deadline for the same reason.
        until : the state it waits for (due once `state(reason)` reaches it, not at every change:
        an IMU changes it at each sample)."""
        now = time.monotonic()
        retried, self._retrying = self._retrying, None
        again = retried is not None and retried.record is record
        fresh = not (again and retried.reason == reason)
        deadline = now + HOLD_S[reason] if fresh else retried.deadline
        if now >= deadline:
            self.expired[reason] += 1
            return False
        self.started[reason] += fresh
        order = retried.order if again else self._count
        self._count += 1
        bisect.insort(self._held, HeldScan(arrival_ns, order, record, stats, reason, deadline, self._state(reason), until))
        if len(self._held) > MAX_HELD:   # the oldest waited longest: given up first
            oldest = self._held.pop(0)
            oldest.stats.drop(oldest.reason)
        return True

    def any_due(self) -> bool:
        return any(self._due(h) for h in self._held)

    def take_due(self):
        """(arrival_ns, record) of the oldest scan due another try, or None."""
        for k, held in enumerate(self._held):
            if self._due(held):
                self._retrying = self._held.pop(k)
                return held.arrival_ns, held.record
        return None

    def drop_all(self) -> None:
        """Every held scan given up (the run stops), each counted with its reason."""
        for held in self._held:
            held.stats.drop(held.reason)
        self._held.clear()

    def reasons(self, topic: str | None = None) -> Counter:
        """How many scans are held (of `topic`; None: of all), by reason."""
        return Counter(h.reason for h in self._held if topic is None or h.stats.topic == topic)

    def _due(self, held: HeldScan) -> bool:
        if time.monotonic() >= held.deadline:
            return True
        state = self._state(held.reason)
        return state != held.state_then if held.until is None else state is not None and state >= held.until
