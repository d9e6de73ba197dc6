"""Where a sweep's header stamp lies: at the sweep's start or at its end.

Point times that are offsets from the header say where it lies only by their sign: offsets up to 0
(Velodyne stamped at the end) or absolute stamps (RoboSense, Hesai) are right as read. Offsets that
count up from 0 (Ouster's `t`, Livox's `offset_time`) are read from a header at the sweep's start,
as ouster-ros and the Livox drivers stamp it; some recordings stamp an Ouster sweep at its end (the
last point's time) with `t` still counted from its start, and read so every point lands one sweep
late. A bag recorded live tells the two apart: no message is logged before its last point was
measured, so a sweep logged within its own span after its header was stamped at its end. Where the
log times are the header stamps (converted or rewritten bags) nothing tells; the setting
(`--lidar-header-stamp`, config `lidar_header_stamp`) settles it, and a run on Ouster offsets says so in one line.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from datasets.errors import DatasetError
from datasets.pointcloud import TimeField
from datasets.records import LidarScan

POSITIONS = ("auto", "start", "end")
SAMPLE_SWEEPS = 10           # sweeps whose log times decide
_SAME_CLOCK_NS = 30 * 10**9  # a log time this far from its header: another clock, it tells nothing
_MARGIN_NS = 1_000_000       # logged this much before the last point: stamped at the end

_configured = "auto"


@contextmanager
def header_stamps_at(position: str):
    """Where header stamps lie for every reader opened inside (forked workers included): 'auto'
    (the log times decide, else the start), 'start' or 'end'."""
    global _configured
    if position not in POSITIONS:
        raise DatasetError(f"lidar_header_stamp must be one of {', '.join(POSITIONS)}, got '{position}'")
    outer, _configured = _configured, position
    try:
        yield
    finally:
        _configured = outer


def configured() -> str:
    return _configured


class SweepTimes(NamedTuple):
    """What decides where one sweep's header lies: its log time, header stamp, first and last point
    time (ns, absolute, as read from a header at the start) and its time field."""

    log_ns: int
    header_ns: int
    first_ns: int
    last_ns: int
    field: TimeField | None

    @classmethod
    def of(cls, log_ns: int, scan: LidarScan, field: TimeField | None) -> "SweepTimes | None":
        if not len(scan):
            return None
        stamps = scan.point_stamps_ns
        return cls(int(log_ns), int(scan.stamp_ns), int(stamps.min()), int(stamps.max()), field)

    @property
    def counts_up(self) -> bool:
        """Whether the point times are offsets counting up from the header (none before it)."""
        return bool(self.field is not None and self.field.relative and self.first_ns >= self.header_ns)


def header_position(topic: str, sweeps: list[SweepTimes], setting: str | None = None,
                    live: bool = False) -> tuple[str, str | None]:
    """('start' or 'end', a warning line or None) for a topic from its first sweeps; 'start' where
    the points' times need no change. setting : auto, start or end (default: `header_stamps_at`'s).
    live : the sweeps' `log_ns` are their arrival at a live node (the line says so)."""
    setting = _configured if setting is None else setting
    if not sweeps or not all(s.counts_up for s in sweeps):
        return "start", None
    if setting != "auto":
        return setting, None
    lag_ns = np.array([s.log_ns - s.header_ns for s in sweeps], dtype=np.int64)
    span_ns = np.array([s.last_ns - s.header_ns for s in sweeps], dtype=np.int64)
    told = np.any(lag_ns != 0) and np.all((lag_ns >= 0) & (lag_ns < _SAME_CLOCK_NS))
    if told and np.median(lag_ns) < np.median(span_ns) - _MARGIN_NS:
        return "end", (f"{topic}: header stamps lie at the sweep's end (sweeps {'arrive' if live else 'logged'} "
                       f"{np.median(lag_ns) / 1e6:.1f} ms "
                       f"after their stamp, before their last point at +{np.median(span_ns) / 1e6:.1f} ms): "
                       f"point times counted back from it (--lidar-header-stamp start reads them from the start)")
    if told or sweeps[0].field.name != "t":
        return "start", None
    untold = ("their arrival cannot tell (the stamps are of another clock than this machine's)" if live else
              "the log times cannot tell (they are the header stamps)")
    return "start", (f"{topic}: Ouster point times 't' read from a header stamp at the sweep's start; {untold}: a "
                     f"driver that stamps the sweep's end needs --lidar-header-stamp end")


def stamped_at_end(scan: LidarScan) -> LidarScan:
    """The scan with its point times moved so that the last one is its header stamp."""
    if not len(scan):
        return scan
    shift = np.int64(int(scan.point_stamps_ns.max()) - scan.stamp_ns)
    return replace(scan, point_stamps_ns=scan.point_stamps_ns - shift)
