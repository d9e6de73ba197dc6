"""The grid pass of `orchard-map` over a 3D LiDAR bag, on two cores, cell for cell the grid of
one sequential pass.

Every scan is deskewed with the trajectory and projected through the height band (the bulk of
the work), then integrated into the grid, whose updates depend on their order. The bag is cut
into chunks of `CHUNK_S` of log time; the main process and one forked worker each claim the next
unclaimed chunk from a shared counter, read it with their own reader and turn its scans into
`CloudObservation`s, and the main process integrates them strictly in bag order (a chunk that is
done early waits in memory). A scan stride other than 1 counts messages over the whole bag and
runs the single pass. A run that a damaged bag stopped maps its scans up to its last pose, the
pass ending at the damage as at the bag's end.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
from typing import NamedTuple

import numpy as np

from datasets.cores import usable_cores
from datasets.errors import DatasetError
from slam.errors import SlamError

CHUNK_S = 2.0       # bag seconds per unit of work
_POLL_S = 0.5       # how often the main process checks that its worker is alive


class ScanResult(NamedTuple):
    """One scan of the pass: its stamp, base pose (4, 4), projection, and (when the 3D map is
    written) a subsample of its world points (K, 3)."""

    stamp_ns: int
    T_world_base: np.ndarray
    observation: object
    sample_xyz: np.ndarray | None


class GridPass(NamedTuple):
    """What the pass did: its scans (ScanResult without the observation, in bag order), wall
    time, CPU time of this process and of its worker (0 without one), processes used."""

    scans: list
    wall_s: float
    main_cpu_s: float
    worker_cpu_s: float
    workers: int

    @property
    def cpu_s(self) -> float:
        return self.main_cpu_s + self.worker_cpu_s


class _Job(NamedTuple):
    """What a process needs to turn scans into observations."""

    source: str
    lidar: str
    trajectory: object
    T_base_lidar: np.ndarray
    builder: object
    max_gap_ns: int
    keep_points: bool
    to_damage: bool     # a message that does not read ends the scans (the damage a run stopped at)


def _near_a_pose(stamps_ns: np.ndarray, stamp_ns: int, max_gap_ns: int) -> bool:
    """Inside the trajectory's span and within `max_gap_ns` of one of its poses (`poses_at`'s rule)."""
    j = int(np.clip(np.searchsorted(stamps_ns, stamp_ns), 0, len(stamps_ns) - 1))
    nearest = min(abs(int(stamps_ns[j]) - stamp_ns), abs(int(stamps_ns[max(j - 1, 0)]) - stamp_ns))
    return bool(stamps_ns[0] <= stamp_ns <= stamps_ns[-1] and nearest <= max_gap_ns)


def _observe(job: _Job, scan) -> ScanResult | None:
    from slam.map_pipeline import deskewed_points

    if len(scan) == 0 or not _near_a_pose(job.trajectory.stamps_ns, int(scan.stamp_ns), job.max_gap_ns):
        return None
    points, T_world_lidar, T_world_base = deskewed_points(scan, job.trajectory, job.T_base_lidar)
    sample = points[:: max(1, len(points) // 2000)] if job.keep_points else None
    return ScanResult(scan.stamp_ns, T_world_base, job.builder.observe_cloud(points, T_world_lidar, T_world_base),
                      sample)


def _observed(job: _Job, reader, start_s: float | None, end_s: float | None, stride: int = 1):
    """The observations of every `stride`-th scan logged in [start_s, end_s], in bag order; with
    `job.to_damage`, a message that does not read ends them with a None."""
    try:
        for k, (_, scan) in enumerate(reader.records([job.lidar], start_s=start_s, end_s=end_s)):
            if k % stride == 0 and (result := _observe(job, scan)) is not None:
                yield result
    except DatasetError:
        if not job.to_damage:
            raise
        yield None


def _observe_chunk(job: _Job, reader, start_s: float, end_s: float) -> list[ScanResult | None]:
    return list(_observed(job, reader, start_s, end_s))


def _claim(counter, n_chunks: int) -> int | None:
    with counter.get_lock():
        c = counter.value
        if c >= n_chunks:
            return None
        counter.value = c + 1
        return c


def _stop(counter, chunks) -> int:
    """No chunk is claimed after the damage: the chunk count, for the integration to end."""
    with counter.get_lock():
        counter.value = len(chunks)
    return len(chunks)


def _worker(job: _Job, chunks, counter, results) -> None:
    from datasets.bags import BagReader

    try:
        with BagReader(job.source) as reader:
            while (c := _claim(counter, len(chunks))) is not None:
                results.put((c, _observe_chunk(job, reader, *chunks[c])))
        results.put(("done", time.process_time()))
    except BaseException as exc:  # handed to the main process, which raises it
        try:
            results.put(("error", exc))
        except Exception:
            results.put(("error", SlamError(f"grid worker failed: {exc}")))


def _drain(results, pending: dict, state: dict, worker, wait: bool) -> None:
    """Move the worker's finished chunks into `pending`; with `wait`, block until one message
    arrives (checking that the worker is still alive)."""
    while True:
        try:
            key, value = results.get(timeout=_POLL_S) if wait else results.get_nowait()
        except queue.Empty:
            if state["worker_cpu_s"] is not None or worker.is_alive():
                if not wait:
                    return
                continue
            try:  # it has ended: whatever it sent before is in the pipe by now
                key, value = results.get(timeout=_POLL_S)
            except queue.Empty:
                raise SlamError("the grid worker process ended without handing over its scans") from None
        if key == "error":
            raise value
        if key == "done":
            state["worker_cpu_s"] = value
        else:
            pending[key] = value
        wait = False


def _chunks(reader, lidar: str, end_s: float | None) -> list[tuple[float, float]]:
    """[start_s, end_s] (end inclusive, to the nanosecond) covering the log times of `lidar` up to
    `end_s` (None: its last) without overlap. Not the bag's whole span: a static transform logged at
    time 0 (a bag written again) made it 53 years, whose list of 2 s edges took all memory."""
    first_ns, last_ns = reader.time_spans_ns().get(lidar, (reader.start_ns, reader.end_ns))
    begin_ns, span_ns = max(first_ns - reader.start_ns, 0), max(last_ns - reader.start_ns, 0)
    if end_s is not None:
        span_ns = min(span_ns, round(end_s * 1e9))
    step_ns = int(CHUNK_S * 1e9)
    edges = list(range(begin_ns, max(span_ns, begin_ns) + 1, step_ns))
    if len(edges) > 1 and edges[-1] == span_ns:  # a last chunk of one nanosecond is no time range
        edges.pop()
    edges.append(span_ns + 1)
    return [(a / 1e9, (b - 1) / 1e9) for a, b in zip(edges[:-1], edges[1:])]


def lidar_extrinsics(source, lidar: str, base: str, odometry_cfg, poses_body: str | None = None) -> tuple[np.ndarray, str]:
    """T_base_lidar (4, 4) and where it came from (config, /tf_static or URDF), for the frame of
    the first scan of `lidar`; without any, the LiDAR is the base. `poses_body`: the frame a poses
    file names ('# frame:'); poses of the LiDAR itself need no mount, those of a frame /tf_static
    knows take the mount from it instead of from `base`."""
    from datasets.bags import BagReader
    from slam.extrinsics import resolve_lidar, same_frame

    with BagReader(source) as reader:
        tf = reader.static_transforms()
        first = next(reader.records([lidar]), None)
    if first is None:
        raise SlamError(f"no LiDAR scan on {lidar} in {source}")
    if poses_body and same_frame(poses_body, first[1].frame):
        return np.eye(4), f"none: the poses are the LiDAR's ({poses_body})"
    if poses_body and tf.has(poses_body):
        base = poses_body
    _, ext = resolve_lidar(first[1].frame, base, None, odometry_cfg.T_base_lidar, tf, odometry_cfg.urdf)
    return ext.T_base_sensor, ext.source


def grid_pass(source, lidar: str, trajectory, T_base_lidar: np.ndarray, builder, max_gap_s: float,
              keep_points: bool, stride: int = 1, workers: int | None = None, progress=None,
              end_ns: int | None = None) -> GridPass:
    """Every `stride`-th scan of `lidar` within `max_gap_s` of a pose of `trajectory`, deskewed,
    projected and integrated into `builder` (a MapBuilder) in bag order.

    workers : processes observing scans (default: 2 where this process may use two cores, else 1;
    always 1 with a stride other than 1 or where processes cannot be forked).
    end_ns : the last pose's stamp of a run that a damaged bag stopped: the scans logged up to
    `max_gap_s` after it (a driver's latency) are read, and a message that does not read ends the
    pass as the bag's end would (the damage the run stopped at). None: the whole bag, a message
    that does not read raised.
    """
    from datasets.bags import BagReader

    if workers is None:
        workers = 2 if usable_cores() >= 2 else 1
    if stride != 1 or "fork" not in mp.get_all_start_methods():
        workers = 1
    job = _Job(str(source), lidar, trajectory, np.asarray(T_base_lidar, float), builder, int(max_gap_s * 1e9),
               keep_points, end_ns is not None)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    kept: list[ScanResult] = []

    def integrate(results: list[ScanResult | None]) -> bool:
        """False once the damage is reached (its None)."""
        for r in results:
            if r is None:
                return False
            if kept and r.stamp_ns == kept[-1].stamp_ns:
                # a sweep logged on a chunk's edge, which seconds that far from the bag's start
                # cannot split (float64 holds 0.24 us at 53 years), comes in both chunks
                continue
            builder.add_observation(r.observation)
            kept.append(r._replace(observation=None))
        if progress is not None and (len(results) > 1 or len(kept) % 20 == 0):
            progress(len(kept), total)
        return True

    with BagReader(source) as reader:
        end_s = None if end_ns is None else (int(end_ns) - reader.start_ns) * 1e-9 + max_gap_s
        total, chunks = reader.topics[lidar].count, _chunks(reader, lidar, end_s)
        if workers == 1:
            for result in _observed(job, reader, None, end_s, stride):
                if not integrate([result]):
                    break
            return GridPass(kept, time.perf_counter() - wall0, time.process_time() - cpu0, 0.0, 1)
    ctx = mp.get_context("fork")  # before our reader opens: no database handle crosses the fork
    counter, results = ctx.Value("i", 0), ctx.Queue()
    worker = ctx.Process(target=_worker, args=(job, chunks, counter, results), daemon=True)
    worker.start()
    pending: dict[int, list[ScanResult]] = {}
    state = {"worker_cpu_s": None}
    next_chunk = 0
    try:
        with BagReader(source) as reader:
            while next_chunk < len(chunks):
                mine = _claim(counter, len(chunks))
                if mine is not None:
                    pending[mine] = _observe_chunk(job, reader, *chunks[mine])
                # nothing left to claim: wait for the worker's chunks
                _drain(results, pending, state, worker, wait=mine is None and next_chunk not in pending)
                while next_chunk in pending:
                    next_chunk = next_chunk + 1 if integrate(pending.pop(next_chunk)) else _stop(counter, chunks)
        while state["worker_cpu_s"] is None:
            _drain(results, pending, state, worker, wait=True)
    except BaseException:
        worker.terminate()
        raise
    finally:
        worker.join(timeout=10.0)
    return GridPass(kept, time.perf_counter() - wall0, time.process_time() - cpu0, state["worker_cpu_s"], 2)
