"""Whether a bag's IMU and LiDAR stamps run on clocks apart, told by the recorder's log times.

A recorder logs each message a transport delay after it was measured: a few milliseconds for an
IMU sample, the delay after its last point for a sweep. Their stamps on one clock therefore sit
the same few milliseconds before their log times; an IMU whose stamps sit half a second away from
where the sweeps' do runs on another clock (a driver stamping by its own counter, a mis-set offset)
and would be fused half a second off. Converted or rewritten bags, whose log times are their
stamps, tell nothing.
"""

from __future__ import annotations

import numpy as np

from datasets.header import stamp_ns

IMU_SAMPLES = 50          # IMU messages whose log times decide
MAX_APART_S = 0.2         # transport delays differ by less; beyond, the clocks are said to be apart


def imu_log_lags_ns(reader, imu: str) -> np.ndarray:
    """(K,) log time minus header stamp (ns) of the topic's first IMU messages."""
    return np.array([log_ns - stamp_ns(m.header) for log_ns, m in reader.first_messages(imu, IMU_SAMPLES)], np.int64)


def clocks_apart_note(reader, lidar: str, imu: str | None) -> str | None:
    """One warning line where the IMU's stamps sit MAX_APART_S or more from the LiDAR's against the
    log times, else None."""
    sweeps = reader.sweep_times(lidar)
    if imu is None or not sweeps:
        return None
    at_end = reader.header_stamp_at(lidar) == "end"
    sweep_lag = np.array([s.log_ns - (s.header_ns if at_end else s.last_ns) for s in sweeps], np.int64)
    imu_lag = imu_log_lags_ns(reader, imu)
    if not imu_lag.size or not (np.any(imu_lag != 0) and np.any(sweep_lag != 0)):
        return None
    apart_s = (np.median(sweep_lag) - np.median(imu_lag)) / 1e9  # > 0: the IMU's stamps are late
    if abs(apart_s) < MAX_APART_S:
        return None
    search_s = np.ceil((abs(apart_s) + 0.1) * 10) / 10
    return (f"{imu}'s stamps run {abs(apart_s):.2f} s {'late' if apart_s > 0 else 'early'} against {lidar}'s by the "
            f"bag's log times (IMU samples logged {np.median(imu_lag) / 1e6:+.0f} ms from their stamps, sweeps "
            f"{np.median(sweep_lag) / 1e6:+.0f} ms from their last point): they are fused that far apart; orchard-calibrate "
            f"measures the offset (max_time_offset_s: {search_s:g} in its --config), --calibration applies it")
