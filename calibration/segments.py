"""The LiDAR-only odometry of a recording in time segments on the usable cores, joined into one trajectory.

The estimation uses motion increments only (rotation increments, rates, accelerations over a
second), never the global trajectory, so the recording can be registered in pieces at once. Every
segment but the first starts `warmup_s` early, from a zero-velocity guess and an empty map; those
seconds are dropped: the segment is put into its predecessor's frame at their first shared sweep
after the warm-up, and its own poses take over from there. There its map is rebuilt from its last
sweeps only (WarmupMap): the warm-up's first registrations, against a young map from a guess
without motion, would otherwise stay in it (the map forgets only beyond the range). A segment runs
in a spawned process that reads the bag for its window only; the first runs in this one.
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.errors import CalibrationError
from datasets.errors import OrchardError
from datasets.records import Trajectory

JOIN_MARGIN_S = 2.0  # a segment runs this far past its successor's warm-up, so that they share sweeps


@dataclass(frozen=True)
class Segment:
    """Bag seconds to run over (None: from the start / to the end of the bag)."""

    start_s: float | None
    end_s: float | None


@dataclass
class SegmentRun:
    stamps_ns: np.ndarray
    poses: np.ndarray
    frame: str
    body: str
    summary: dict
    process_cpu_s: float


def plan(lo_s: float, hi_s: float, processes: int, warmup_s: float, min_segment_s: float) -> list[Segment]:
    """Segments over the LiDAR's span [lo_s, hi_s] (bag seconds) with equal shares of sweeps to
    register, warm-ups included; one (the whole bag) where a segment would be shorter than
    `min_segment_s`: there the warm-ups and the processes' start cost more than they save."""
    duration = hi_s - lo_s
    n = max(1, min(processes, int(duration // min_segment_s)))
    if n == 1:
        return [Segment(None, None)]
    span = (duration + (n - 1) * warmup_s) / n
    starts = [lo_s + k * (span - warmup_s) for k in range(n)]
    return [Segment(None if k == 0 else starts[k], None if k == n - 1 else starts[k + 1] + warmup_s + JOIN_MARGIN_S)
            for k in range(n)]


def join(runs: list[SegmentRun], warmup_s: float) -> Trajectory:
    """One trajectory in the first segment's frame; each later segment from its first sweep after
    the warm-up that the previous one also registered."""
    stamps, poses = runs[0].stamps_ns, runs[0].poses
    for run in runs[1:]:
        if not len(run.stamps_ns):
            raise CalibrationError("the LiDAR odometry of a segment gave no poses: the recording has a gap in its sweeps")
        after = run.stamps_ns[run.stamps_ns >= run.stamps_ns[0] + round(warmup_s * 1e9)]
        shared = np.intersect1d(after, stamps)
        if not shared.size:
            raise CalibrationError(f"the LiDAR odometry's segments share no sweep after {warmup_s:g} s of warm-up "
                                   f"(from {run.stamps_ns[0] * 1e-9:.3f} s): the recording has a gap in its sweeps")
        t = shared[0]
        i, j = int(np.searchsorted(stamps, t)), int(np.searchsorted(run.stamps_ns, t))
        T_fix = poses[i] @ np.linalg.inv(run.poses[j])
        stamps = np.concatenate([stamps[:i + 1], run.stamps_ns[j + 1:]])
        poses = np.concatenate([poses[:i + 1], T_fix @ run.poses[j + 1:]])
    return Trajectory(stamps, poses, runs[0].frame, runs[0].body)


class WarmupMap:
    """After a later segment's warm-up, its map rebuilt from its last `sweeps` sweeps (0: kept)."""

    def __init__(self, warmup_s: float, sweeps: int):
        self.warmup_ns, self.sweeps = round(warmup_s * 1e9), sweeps
        self._join_ns: int | None = None
        self._restarted = False

    def __call__(self, odometry, state) -> None:
        if self._join_ns is None:
            self._join_ns = state.stamp_ns + self.warmup_ns
            odometry.matcher.remember_sweeps(self.sweeps)
        elif not self._restarted and state.stamp_ns >= self._join_ns:  # the join's sweep: segments.join
            odometry.matcher.restart_map()
            self._restarted = True


def run_segment(bag: Path, config, lidar_topic: str, segment: Segment, progress=None,
                warmup_map: WarmupMap | None = None) -> SegmentRun:
    """The segment's odometry; `warmup_map` for a later segment (its map after the warm-up)."""
    from slam.pipeline import run_odometry

    after_step = warmup_map if warmup_map is not None and warmup_map.sweeps > 0 and segment.start_s is not None else None
    result = run_odometry(bag, None, config, lidar_topic=lidar_topic, T_base_lidar=np.eye(4),
                          start_s=segment.start_s, end_s=segment.end_s, progress=progress, after_step=after_step)
    traj = result.trajectory
    return SegmentRun(np.asarray(traj.stamps_ns), np.asarray(traj.poses), traj.frame, traj.body,
                      dict(result.summary), time.process_time())


def _worker(connection, bag, config, lidar_topic, warmup_map, segment) -> None:
    """Sends ("ok", SegmentRun) or ("error", exception) back; an error must not become a traceback here."""
    from datasets.sweep_stamps import header_stamps_at

    try:
        with header_stamps_at(config.lidar_header_stamp):  # a spawned process starts from 'auto'
            message = ("ok", run_segment(bag, config, lidar_topic, segment, warmup_map=warmup_map))
    except OrchardError as exc:
        message = ("error", exc)
    except Exception as exc:  # a bug: reported by the caller as it would be in one process
        message = ("error", RuntimeError(f"{type(exc).__name__}: {exc}"))
    try:
        connection.send(message)
    except Exception as exc:  # an exception that does not pickle
        connection.send(("error", RuntimeError(f"{type(message[1]).__name__}: {message[1]}; {exc}")))
    connection.close()


class LaterSegments:
    """The processes of every segment but the first, started on entering so that they register
    while this process reads the rest of its inputs and the first segment; ended on leaving, so
    that an error here does not leave them running."""

    def __init__(self, bag: Path, config, lidar_topic: str, segments: list[Segment], warmup_map: WarmupMap | None = None):
        self._args = (bag, config, lidar_topic, warmup_map)
        self._segments = segments
        self._workers: list = []
        self.started_cpu_s = 0.0  # this process's CPU time once they were started

    def __enter__(self) -> "LaterSegments":
        # spawned: a fork would copy this process's threads' locks
        context = multiprocessing.get_context("spawn")
        try:
            for segment in self._segments:
                receive, send = context.Pipe(duplex=False)
                process = context.Process(target=_worker, args=(send, *self._args, segment), daemon=True)
                process.start()
                send.close()
                self._workers.append((process, receive, segment))
        except BaseException:
            self.__exit__()
            raise
        self.started_cpu_s = time.process_time()
        return self

    def results(self) -> list[SegmentRun]:
        """Their runs in order; an error of any segment is raised here as it was raised there, one line."""
        bag = self._args[0]
        runs = []
        for process, receive, segment in self._workers:
            try:
                status, payload = receive.recv()
            except EOFError:
                process.join()
                until = "the end" if segment.end_s is None else f"{segment.end_s:.1f} s"
                raise CalibrationError(f"the LiDAR odometry's process for {segment.start_s:.1f} s to {until} of {bag} "
                                       f"ended without a result (exit status {process.exitcode})") from None
            if status == "error":
                raise payload.with_traceback(None) from None
            runs.append(payload)
            process.join()
        return runs

    def __exit__(self, *exc) -> None:
        for process, receive, _ in self._workers:
            receive.close()
            if process.is_alive():
                process.terminate()
                process.join()
        self._workers = []


def run_segments(bag: Path, config, lidar_topic: str, segments: list[Segment], progress=None,
                 warmup_map: WarmupMap | None = None) -> list[SegmentRun]:
    """The first segment here, the others in spawned processes at the same time."""
    with LaterSegments(bag, config, lidar_topic, segments[1:], warmup_map) as later:
        first = run_segment(bag, config, lidar_topic, segments[0], progress)
        return [first] + later.results()
