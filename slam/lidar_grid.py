"""The grid pass of `orchard-map` over a 3D LiDAR bag, on two cores, cell for cell the grid of
one sequential pass.

Every scan is deskewed with the trajectory and projected through the height band (the bulk of
the work), then integrated into the grid, whose updates depend on their order. The bag is cut
into chunks of `CHUNK_S` of log time; the main process and one forked worker each claim the next
unclaimed chunk from a shared counter, read it with their own reader and turn its scans into
`CloudObservation`s, and the main process integrates them strictly in bag order (a chunk that is
done early waits in memory). A scan stride other than 1 counts messages over the whole bag and
runs the single pass.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
from typing import NamedTuple

import numpy as np

from datasets.cores import usable_cores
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


def _observe_chunk(job: _Job, reader, start_s: float, end_s: float) -> list[ScanResult]:
    out = []
    for _, scan in reader.records([job.lidar], start_s=start_s, end_s=end_s):
        result = _observe(job, scan)
        if result is not None:
            out.append(result)
    return out


def _claim(counter, n_chunks: int) -> int | None:
    with counter.get_lock():
        c = counter.value
        if c >= n_chunks:
            return None
        counter.value = c + 1
        return c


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


def _chunks(reader) -> list[tuple[float, float]]:
    """[start_s, end_s] (end inclusive, to the nanosecond) covering the bag without overlap."""
    span_ns = max(reader.end_ns - reader.start_ns, 0)
    step_ns = int(CHUNK_S * 1e9)
    edges = list(range(0, span_ns + 1, step_ns)) + [span_ns + 1]
    return [(a / 1e9, (b - 1) / 1e9) for a, b in zip(edges[:-1], edges[1:]) if b > a]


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
              keep_points: bool, stride: int = 1, workers: int | None = None, progress=None) -> GridPass:
    """Every `stride`-th scan of `lidar` within `max_gap_s` of a pose of `trajectory`, deskewed,
    projected and integrated into `builder` (a MapBuilder) in bag order.

    workers : processes observing scans (default: 2 where this process may use two cores, else 1;
    always 1 with a stride other than 1 or where processes cannot be forked).
    """
    from datasets.bags import BagReader

    if workers is None:
        workers = 2 if usable_cores() >= 2 else 1
    if stride != 1 or "fork" not in mp.get_all_start_methods():
        workers = 1
    job = _Job(str(source), lidar, trajectory, np.asarray(T_base_lidar, float), builder, int(max_gap_s * 1e9),
               keep_points)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    kept: list[ScanResult] = []

    def integrate(results: list[ScanResult]) -> None:
        for r in results:
            builder.add_observation(r.observation)
            kept.append(r._replace(observation=None))
        if progress is not None and (len(results) > 1 or len(kept) % 20 == 0):
            progress(len(kept), total)

    with BagReader(source) as reader:
        total, chunks = reader.topics[lidar].count, _chunks(reader)
        if workers == 1:
            for k, (_, scan) in enumerate(reader.records([lidar])):
                if k % stride == 0 and (result := _observe(job, scan)) is not None:
                    integrate([result])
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
                    integrate(pending.pop(next_chunk))
                    next_chunk += 1
        while state["worker_cpu_s"] is None:
            _drain(results, pending, state, worker, wait=True)
    except BaseException:
        worker.terminate()
        raise
    finally:
        worker.join(timeout=10.0)
    return GridPass(kept, time.perf_counter() - wall0, time.process_time() - cpu0, state["worker_cpu_s"], 2)
