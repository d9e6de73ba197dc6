"""Where a live sweep's header stamp lies, decided as offline (`datasets.sweep_stamps`): the
setting (`lidar_header_stamp`, `--lidar-header-stamp`), else the first sweeps' times of arrival.

A driver publishes a sweep once its last point is measured, so a sweep that arrives within its
own span after its header stamp was stamped at its end, as a sweep logged so in a recorded bag.
Until `SAMPLE_SWEEPS` sweeps came, each is read by those so far; then the decision is kept and
said in one line where the offline commands say one. Where the stamps are on another clock than
this machine's (a replayed bag), nothing tells: the setting decides, else the start.
"""

from __future__ import annotations

import logging
import threading
import time

from datasets.live_codec import message_to_record
from datasets.pointcloud import detect_time_field
from datasets.records import LidarScan
from datasets.sweep_stamps import SAMPLE_SWEEPS, SweepTimes, header_position, stamped_at_end

log = logging.getLogger("orchard.localize")


class LiveSweepStamps:
    """The PointCloud2 subscription's conversion: message -> LidarScan with its point times read
    from the header where it lies (`convert`, on the transport's thread)."""

    def __init__(self, topic: str, setting: str = "auto"):
        self.topic, self.setting = topic, setting
        self.position = "start"
        self.decided = False
        self._sweeps: list[SweepTimes] = []
        self._lock = threading.Lock()

    def convert(self, msgtype: str, message) -> LidarScan:
        arrival_ns = time.time_ns()  # this machine's clock, as a driver's stamps on a synchronised robot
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
            self.position, note = header_position(self.topic, self._sweeps, self.setting, live=True)
            self.decided = len(self._sweeps) >= SAMPLE_SWEEPS
        if self.decided and note:
            log.warning("warning: %s", note)
