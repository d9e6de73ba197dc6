"""The timings of a live localisation run, per scan, and their percentiles for its summary; and
the warnings a localisation summary calls for when the filter was lost on every scan, never
converged or was lost at its end (offline and live); and the notice of scans passed over because
the localiser fell behind.

Kept over the last RECENT_SCANS scans, so memory stays flat on a day-long run.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

RECENT_SCANS = 100_000
UPDATE_KINDS = ("updated", "odometry_only")
BEHIND_REASONS = ("buffer_full", "superseded")   # drops of a localiser that does not keep up
WAITING_FOR = {"no_odometry": "odometry", "no_extrinsics": "their mount on tf_static",
               "no_imu": "the IMU over them"}   # what held scans lack


def waiting_ns() -> int | None:
    """Nanoseconds the calling thread has spent runnable but waiting for a core (Linux schedstat);
    None where the kernel does not say."""
    try:
        with open("/proc/thread-self/schedstat", "rb") as f:
            return int(f.read().split()[1])
    except (OSError, IndexError, ValueError):
        return None


def percentiles(values) -> dict | None:
    values = np.asarray(values, dtype=np.float64)
    if not values.size:
        return None
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(values.max()), "count": int(values.size)}


def lost_on_all_scans(figures: dict) -> str | None:
    """The warning for a run (figures: scans, updates, lost_scans) whose filter weighed scans and was
    lost on every one: no pose in the map explains them, so the map or the start is wrong; None otherwise."""
    scans = figures.get("scans")
    if not figures.get("updates") or figures.get("lost_scans") != scans:
        return None
    which = ("the one scan: no pose in the map fits it" if scans == 1 else
             f"all {scans} scans: no pose in the map fits them")
    return f"the filter was lost on {which} (is it the map of this site, at its resolution, and the start right?)"


class BehindNotice:
    """Scans passed over because newer ones came while one was processed (`BEHIND_REASONS`): said
    at the first, then at most every `interval_s` with the count since the last notice; the
    summary's per-topic counts alone left a run that localised a third of its scans silent. While
    scans wait for what they need (`WAITING_FOR`: held, or given up for it since the last notice)
    that is what the notice names, not the localiser's speed: scans waiting for an odometry that
    never came were said to "come faster than this process localises them"."""

    def __init__(self, interval_s: float = 10.0):
        self.interval_s = interval_s
        # topic -> (monotonic s, scans passed over, scans given up waiting) at the last notice
        self._told: dict[str, tuple[float, int, int]] = {}

    def check(self, topic: str, stats, final: bool = False, held=None) -> str | None:
        """The notice for `topic` (its datasets.live_buffer.TopicStats; held: its scans held now, a
        Counter by reason) when one is due (`final`: as the run stops, whatever the interval), else None."""
        counts, held = stats.as_dict(), held or {}
        behind = {reason: counts["dropped"].get(reason, 0) for reason in BEHIND_REASONS}
        given_up = {reason: counts["dropped"].get(reason, 0) for reason in WAITING_FOR}
        total, now = sum(behind.values()), time.monotonic()
        last_s, told, given_up_told = self._told.get(topic, (-np.inf, 0, 0))
        if total == told or (now - last_s < self.interval_s and not final):
            return None
        self._told[topic] = (now, total, sum(given_up.values()))
        since = "" if told == 0 else " since the last notice"
        reasons = ", ".join(f"{reason} {n}" for reason, n in behind.items() if n)
        n = total - told
        head = (f"{n} scan{'s' if n != 1 else ''} passed over{since} ({reasons} in all; {counts['processed']} of "
                f"{counts['received']} localised)")
        waiting = [f"for {what} ({held.get(reason, 0)} held now, {given_up[reason]} given up as {reason} in all)"
                   for reason, what in WAITING_FOR.items() if held.get(reason, 0) or given_up[reason]]
        if any(held.values()) or sum(given_up.values()) > given_up_told:
            return f"{head}: scans wait {' and '.join(waiting)}, the newest wins"
        return f"{head}: scans come faster than this process localises them, the newest wins"


def lost_at_end(figures: dict) -> str | None:
    """The warning for a run (figures: scans, lost_at_end_scans, lost_at_end_from_s) whose filter
    was lost on its last scans but not on all of them; None otherwise."""
    scans, count = figures.get("scans"), figures.get("lost_at_end_scans")
    if not count or count == scans:
        return None
    which, guesses = (("last", "its pose is the filter's guess") if count == 1 else
                      (f"last {count}", "their poses are its guesses"))
    return (f"the filter was lost on the {which} of the {scans} scans (from {figures['lost_at_end_from_s']:.1f} s "
            f"after the first scan on): {guesses}, not a localisation (covariance.csv's converged "
            "column is 0 there); a wrong start, a look-alike place, or a part of the site the map does not show?")


def never_converged(figures: dict) -> str | None:
    """The warning for a run (figures: scans, updates, converged_after_s, lost_at_end_scans,
    lost_at_end_from_s) whose filter weighed scans and was never judged converged, but was not lost
    on all of them: its poses are guesses, also before a lost end (a map of another site tracked
    43 s without being lost, then lost); None otherwise."""
    scans, tail = figures.get("scans"), figures.get("lost_at_end_scans")
    if not figures.get("updates") or figures.get("converged_after_s", 0.0) is not None:
        return None
    lost = (f" (lost on the last {'one' if tail == 1 else tail}, from {figures['lost_at_end_from_s']:.1f} s after "
            "the first scan on)" if tail else "")
    which, guesses = (("the one scan", "its pose is the filter's guess") if scans == 1 else
                      (f"the {scans} scans", "their poses are its guesses"))
    return (f"the filter never converged over {which}{lost}: {guesses}, not a "
            "localisation (covariance.csv's converged column is 0 throughout); the map of another site, or a "
            "wrong start?")


def localisation_warning(figures: dict) -> str | None:
    """The one warning a localisation summary calls for (lost on all scans, never converged, lost
    at the end, in that order), or None."""
    return lost_on_all_scans(figures) or never_converged(figures) or lost_at_end(figures)


def _recent() -> deque:
    return deque(maxlen=RECENT_SCANS)


class ScanClock:
    """One scan's time on the processing thread: its CPU time, the time it waited for a core
    (other processes, or this one's other threads) and the time it was blocked (the interpreter
    lock held by the transport's threads, a lock), which add up to its wall time."""

    def __init__(self):
        self._wait0, self._wall0, self._cpu0 = waiting_ns(), time.perf_counter_ns(), time.thread_time_ns()

    def stop(self) -> tuple[float, float | None, float | None]:
        """(cpu_ms, waited_ms, blocked_ms); the last two None where the kernel does not say."""
        cpu_ms = (time.thread_time_ns() - self._cpu0) * 1e-6
        wall_ms, wait1 = (time.perf_counter_ns() - self._wall0) * 1e-6, waiting_ns()
        if self._wait0 is None or wait1 is None:
            return cpu_ms, None, None
        waited_ms = (wait1 - self._wait0) * 1e-6
        return cpu_ms, waited_ms, max(wall_ms - cpu_ms - waited_ms, 0.0)


class ScanTimings:
    """Per scan: arrival -> start of processing, its time on the processing thread (`ScanClock`),
    the slice's time, and arrival -> amcl_pose. The scans the filter updated on (sliced, scored) and
    those posed from the odometry alone (the robot had not moved update_min_d / update_min_a) are
    also kept apart: a median over all scans mixes a few milliseconds with twenty."""

    def __init__(self):
        self.latency_ms, self.slice_ms, self.queued_ms = _recent(), _recent(), _recent()
        self.cpu_ms, self.wait_ms, self.blocked_ms = _recent(), _recent(), _recent()
        self.by_update = {kind: {"latency_ms": _recent(), "cpu_ms": _recent()} for kind in UPDATE_KINDS}

    def queued(self, arrival_ns: int) -> None:
        """Arrival -> start of processing: decoding on the transport thread, the hand-over, the wake-up."""
        self.queued_ms.append((time.monotonic_ns() - arrival_ns) * 1e-6)

    def processed(self, clock: ScanClock, updated: bool | None) -> None:
        """A scan's time on the processing thread; `updated` None for a scan dropped before the filter."""
        cpu_ms, waited_ms, blocked_ms = clock.stop()
        self.cpu_ms.append(cpu_ms)
        if waited_ms is not None:
            self.wait_ms.append(waited_ms)
            self.blocked_ms.append(blocked_ms)
        if updated is not None:
            self._kind(updated)["cpu_ms"].append(cpu_ms)

    def published(self, arrival_ns: int, updated: bool) -> None:
        """Scan arrival -> its amcl_pose sent."""
        latency_ms = (time.monotonic_ns() - arrival_ns) * 1e-6
        self.latency_ms.append(latency_ms)
        self._kind(updated)["latency_ms"].append(latency_ms)

    def _kind(self, updated: bool) -> dict:
        return self.by_update["updated" if updated else "odometry_only"]

    def figures(self) -> dict:
        figures = {}
        latency = np.asarray(self.latency_ms)
        if latency.size:
            p50, p90, p99 = np.percentile(latency, [50, 90, 99])
            third = max(latency.size // 3, 1)
            figures["latency_ms"] = {"p50": float(p50), "p90": float(p90), "p99": float(p99),
                                     "max": float(latency.max()), "mean": float(latency.mean()), "count": int(latency.size),
                                     # a growing backlog shows as a later median above the earlier one
                                     "p50_first_last_third": [float(np.median(latency[:third])),
                                                              float(np.median(latency[-third:]))]}
        if self.slice_ms:
            figures["slice_ms_mean"] = float(np.mean(self.slice_ms))
        if self.cpu_ms:
            cpu = np.asarray(self.cpu_ms)
            figures["scan_cpu_ms"] = {"p50": float(np.median(cpu)), "p99": float(np.percentile(cpu, 99)),
                                      "max": float(cpu.max())}
        for name, values in (("scan_wait_ms", self.wait_ms), ("scan_blocked_ms", self.blocked_ms),
                             ("scan_queued_ms", self.queued_ms)):
            if values:
                figures[name] = percentiles(values)
        figures["by_update"] = {kind: {name: percentiles(values) for name, values in parts.items()}
                                for kind, parts in self.by_update.items()}
        return figures
