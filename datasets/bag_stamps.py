"""Header stamps of a bag's records: a stamp of 0 (a driver that never set it) replaced by the log
time, each topic's records kept in rising stamp order (a message recorded twice, or one out of
order, dropped), IMU and wheel odometry samples that are not finite dropped, and the warnings
that say so."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace
from pathlib import Path

from datasets.errors import DatasetError
from datasets.records import ImuSample, LidarScan, WheelOdometry

# A step back longer than this is a clock jump, refused.
MAX_STAMP_STEP_BACK_NS = 1_000_000_000
# A header stamp of 0 is one a driver never set only where it was logged later than this: a
# recording whose clock starts at 0 (frames converted from KITTI's times.txt, a simulation)
# stamps its first message 0 on purpose.
UNSET_STAMP_LOG_NS = 1_000_000_000


def finite_values(record) -> bool:
    """Whether an IMU sample's rates and accelerations, or wheel odometry's pose and twist, are all
    finite (other records: True). A driver's NaN sample would turn the whole preintegration, the
    wheel factors or a live filter's motion to NaN; the bag readers and the live decoder drop it."""
    kind = type(record)
    if kind is ImuSample:
        total = sum(record.gyro.tolist()) + sum(record.accel.tolist())
    elif kind is WheelOdometry:
        total = float(record.T_odom_base.sum()) + sum(record.linear_mps.tolist()) + sum(record.angular_radps.tolist())
    else:
        return True
    return math.isfinite(total)


class StampLog:
    """What the passes of a reader did to stamps, for its warnings.

    dropped : (topic, 'repeated' or 'earlier') -> records dropped.
    unstamped : topic -> records of header stamp 0 stamped by log time (the most of any pass).
    """

    def __init__(self):
        self.dropped: Counter = Counter()
        self.unstamped: Counter = Counter()

    def notes(self) -> list[str]:
        """One line per topic whose records were stamped by log time (header stamp 0), then per topic
        of which some were dropped (stamp not after the previous one's)."""
        notes = [f"{count} message{'s' * (count > 1)} on {topic} with header stamp 0 (never set by the driver): "
                 f"stamped with the bag's log time, transport delay included" for topic, count in sorted(self.unstamped.items())]
        for topic in sorted({t for t, _ in self.dropped}):
            repeated, earlier = self.dropped[topic, "repeated"], self.dropped[topic, "earlier"]
            if repeated + earlier:
                notes.append(f"{repeated + earlier} message{'s' * (repeated + earlier > 1)} on {topic} dropped: "
                             f"{repeated} with the previous one's header stamp, {earlier} stamped before it")
            if self.dropped[topic, "non-finite"]:
                count = self.dropped[topic, "non-finite"]
                notes.append(f"{count} message{'s' * (count > 1)} on {topic} dropped: a value not finite (NaN or "
                             "inf)")
        return notes


class StampPass:
    """The stamps of one pass over a bag (bag `path`, first log time `bag_start_ns`), noted in `log`."""

    def __init__(self, log: StampLog, path: Path, bag_start_ns: int):
        self.log = log
        self.path = path
        self.bag_start_ns = bag_start_ns
        self._last_ns: dict[str, int] = {}
        self._unstamped: Counter = Counter()  # this pass's: a bag read twice counts its messages once

    def by_log_time(self, topic: str, record, log_ns: int):
        """A record whose header stamp is 0 stamped with its log time (the recorder's clock,
        transport delay included)."""
        self._unstamped[topic] += 1
        self.log.unstamped[topic] = max(self.log.unstamped[topic], self._unstamped[topic])
        if isinstance(record, LidarScan):  # point times were relative to the unset stamp
            return replace(record, stamp_ns=log_ns, point_stamps_ns=record.point_stamps_ns + log_ns)
        return replace(record, stamp_ns=log_ns)

    def finite(self, topic: str, record) -> bool:
        """Whether `record` passes `finite_values`; else it is counted in the log's `dropped`."""
        if finite_values(record):
            return True
        self.log.dropped[topic, "non-finite"] += 1
        return False

    def in_order(self, topic: str, log_ns: int, stamp_ns: int | None) -> bool:
        """Whether a record stamped `stamp_ns` comes after its topic's previous one; else it is
        counted in the log's `dropped`. A step back of over a second is refused."""
        previous = self._last_ns.get(topic)
        if stamp_ns is None or previous is None or stamp_ns > previous:
            self._last_ns[topic] = stamp_ns
            return True
        if previous - stamp_ns > MAX_STAMP_STEP_BACK_NS:
            raise DatasetError(f"{self.path}: the header stamps of {topic} go back {(previous - stamp_ns) / 1e9:.3f} s at "
                               f"{(log_ns - self.bag_start_ns) / 1e9:.3f} s into the bag (a clock jump?): split the "
                               f"recording there")
        self.log.dropped[topic, "repeated" if stamp_ns == previous else "earlier"] += 1
        return False
