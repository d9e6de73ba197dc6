"""Where a live sweep's header stamp lies, decided as offline (`datasets.sweep_stamps`): the
setting (`lidar_header_stamp`, `--lidar-header-stamp`), else the first sweeps' times of arrival.

A driver publishes a sweep once its last point is measured, so a sweep that arrives within its
own span after its header stamp was stamped at its end, as a sweep logged so in a recorded bag.
The arrival is read on the sensors' clock: the odometry's stamps against its own arrival give the
clock's offset from this machine's (and its rate, for a replay at --rate R), so a robot whose
clock runs seconds from this machine's is read as one on this machine's clock, less the
odometry's own delay (`DELAY_ALLOWANCE_NS`). Until odometry comes the arrival is read on this
machine's clock. A replayed bag (its clock days away, or at another rate) tells a sweep that
arrives after its last point, but not one that arrives before it: its sweeps may have been logged
at their header stamps (the simulator's are), so that a sweep stamped at its start is sent before
it was measured. The setting decides, else the start, said in one line on Ouster offsets. Until
`SAMPLE_SWEEPS` sweeps came, each is read by those so far; then the decision is kept and said in
one line where the offline commands say one.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

import numpy as np

from datasets.live_codec import message_to_record
from datasets.pointcloud import detect_time_field
from datasets.records import LidarScan
from datasets.sweep_stamps import SAMPLE_SWEEPS, SweepTimes, header_position, stamped_at_end

log = logging.getLogger("orchard.localize")
ODOMETRY_SAMPLES = 200          # the latest odometry stamps that give the sensors' clock
SAME_CLOCK_NS = 50_000_000      # the odometry's stamps this close to its arrival: this machine's clock
ROBOT_CLOCK_NS = 60 * 10**9    # an unsynchronised robot's clock runs seconds from this machine's; a bag's, days
_MARGIN_NS = 1_000_000          # arriving this much before the last point: stamped at the end
DELAY_ALLOWANCE_NS = 20_000_000  # read against the odometry's arrival: its delay (a few ms) is not known


class SensorClock:
    """The sensors' clock against this machine's from (stamp_ns, arrival_ns) pairs of one stream:
    arrival = offset + rate * stamp + delay; the least delayed messages set the offset."""

    def __init__(self, pairs: np.ndarray):
        self.base_stamp, self.base_arrival = int(pairs[0, 0]), int(pairs[0, 1])
        stamps = (pairs[:, 0] - self.base_stamp).astype(np.float64)
        arrivals = (pairs[:, 1] - self.base_arrival).astype(np.float64)
        spread = stamps.max() - stamps.min()
        self.rate = float(np.polyfit(stamps, arrivals, 1)[0]) if spread > 0.2e9 else 1.0
        self.offset = float(np.min(arrivals - self.rate * stamps))

    def lag_ns(self, stamp_ns: int, arrival_ns: int) -> float:
        """How long after `stamp_ns` a message arriving at `arrival_ns` came, on the sensors' clock."""
        expected = self.offset + self.rate * (stamp_ns - self.base_stamp)
        return (arrival_ns - self.base_arrival - expected) / self.rate

    def same_as_this_machine(self) -> bool:
        return abs(self.rate - 1.0) < 0.05 and abs(self.offset_s()) * 1e9 < SAME_CLOCK_NS

    def robots(self) -> bool:
        """Whether this is a robot's clock (real time, within ROBOT_CLOCK_NS of this machine's), not a
        replayed bag's, whose sweeps may have been logged at their header stamps."""
        return abs(self.rate - 1.0) < 0.05 and abs(self.offset_s()) * 1e9 <= ROBOT_CLOCK_NS

    def offset_s(self) -> float:
        """The sensors' clock minus this machine's, in seconds (at the first stamp)."""
        return (self.base_stamp - self.base_arrival - self.offset) / 1e9


def arrival_position(topic: str, sweeps: list[SweepTimes], clock: SensorClock | None,
                     setting: str) -> tuple[str, str | None]:
    """('start' or 'end', a warning line or None) from the first sweeps' arrival (`log_ns`) read on
    the sensors' `clock` (None, or the same as this machine's: as they arrived)."""
    if clock is None or clock.same_as_this_machine() or setting != "auto" \
            or not sweeps or not all(s.counts_up for s in sweeps):
        return header_position(topic, sweeps, setting, live=True)
    lag = np.array([clock.lag_ns(s.header_ns, s.log_ns) for s in sweeps])
    span = np.median([s.last_ns - s.header_ns for s in sweeps])
    if lag.min() >= span - DELAY_ALLOWANCE_NS:   # each after its last point: stamped at the start
        return "start", None
    if clock.robots() and np.median(lag) < span - DELAY_ALLOWANCE_NS:   # sent once measured: stamped at the end
        return "end", (f"{topic}: header stamps lie at the sweep's end (sweeps arrive {np.median(lag) / 1e6:.1f} ms "
                       f"after the odometry of their stamp, whose clock runs {clock.offset_s():+.3f} s from this "
                       f"machine's, before their last point at +{span / 1e6:.1f} ms): point times counted back from "
                       f"it (--lidar-header-stamp start reads them from the start)")
    if sweeps[0].field.name != "t":
        return "start", None
    why = ("a replayed bag, whose sweeps may have been logged at their header stamps" if not clock.robots() else
           "some before their last point, some after it")
    return "start", (f"{topic}: Ouster point times 't' read from a header stamp at the sweep's start; their arrival "
                     f"cannot tell (on the odometry's clock, which runs {clock.offset_s():+.3f} s from this machine's, "
                     f"they arrive {lag.min() / 1e6:+.1f} to {lag.max() / 1e6:+.1f} ms after their stamp, their last "
                     f"point at +{span / 1e6:.1f} ms: {why}): a driver that stamps the sweep's end needs "
                     f"--lidar-header-stamp end")


class LiveSweepStamps:
    """The PointCloud2 subscription's conversion: message -> LidarScan with its point times read
    from the header where it lies (`convert`, on the transport's thread); `odometry_came` takes
    the odometry's stamps as they arrive. clock : this machine's clock, ns."""

    def __init__(self, topic: str, setting: str = "auto", clock=time.time_ns):
        self.topic, self.setting, self.clock = topic, setting, clock
        self.position = "start"
        self.decided = False
        self._sweeps: list[SweepTimes] = []
        self._odometry: deque[tuple[int, int]] = deque(maxlen=ODOMETRY_SAMPLES)
        self._lock = threading.Lock()

    def odometry_came(self, stamp_ns: int) -> None:
        if not self.decided:
            with self._lock:
                self._odometry.append((int(stamp_ns), self.clock()))

    def convert(self, msgtype: str, message) -> LidarScan:
        arrival_ns = self.clock()  # this machine's clock, as a driver's stamps on a synchronised robot
        record = message_to_record(msgtype, message)
        if not self.decided:
            self._sample(arrival_ns, record, message)
        return stamped_at_end(record) if self.position == "end" else record

    def _sample(self, arrival_ns: int, record: LidarScan, message) -> None:
        """One more of the first sweeps: the position by those so far, kept (and said) at the last."""
        sweep = SweepTimes.of(arrival_ns, record, detect_time_field(message))
        if sweep is None:
            return
        with self._lock:
            self._sweeps.append(sweep)
            clock = SensorClock(np.array(self._odometry, dtype=np.int64)) if self._odometry else None
            self.position, note = arrival_position(self.topic, self._sweeps, clock, self.setting)
            self.decided = len(self._sweeps) >= SAMPLE_SWEEPS
        if self.decided and note:
            log.warning("warning: %s", note)
