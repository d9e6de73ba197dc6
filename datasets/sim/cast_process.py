"""Ray casting and the LiDAR's sensor model in processes of their own; the ground-truth map.

Open3D's `RaycastingScene.cast_rays` holds the GIL for the whole cast (about 6 ms a sweep), so
casting threads of one process run one after the other and stall its other threads (bag writing).
The processes (`CastingProcesses`) each rebuild the same world from its settings and seed and do
their jobs in order: the casters cast every `count`-th sweep (with Embree on one core: the same
numbers as casting here, same Embree, same rays) and send the hits to the measuring process, which
applies the sensor model to the sweeps in sweep order (one random sequence, as measuring here) and
answers the parent with their returns (and 2D scans), besides ground-truth maps. Open3D is then
imported only by them, and the parent's threads keep the bag writing only. The parent sends each
sweep's firing poses, so they need no splines either (no scipy: 0.3 s less start-up before the
first cast).

Wire format, all ways: frames of an 8-byte little-endian length and a payload. The parent's
frames are pickles, but for a sweep's firing poses (float32 (C, 3, 4)); a sweep's hits are their
arrays back to back (`_HIT_DTYPES`), its returns likewise (`_RETURN_DTYPES`), any other answer a
pickle.
"""

from __future__ import annotations

import fcntl
import os
import pickle
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

from datasets.sim.errors import SimError

_LENGTH = struct.Struct("<Q")
# A sweep's hits on the wire: flat ray index, true range, surface (reflectivity, penetration), |cos incidence|.
_HIT_DTYPES = (("index", np.int32, 1), ("t_hit", np.float32, 1), ("surface", np.float32, 2), ("cos", np.float32, 1))
_HIT_BYTES = sum(np.dtype(dtype).itemsize * width for _, dtype, width in _HIT_DTYPES)
_PIPE_BYTES = 1 << 20  # a few sweeps of lookahead per process (Linux's default pipe-max-size)
_F_SETPIPE_SZ = 1031


def _write_frame(stream, payload) -> None:
    _write_parts(stream, [payload])


def _write_parts(stream, parts: list) -> None:
    """One frame of `parts` (bytes or contiguous arrays) back to back, without joining them first."""
    views = [memoryview(part).cast("B") for part in parts]
    stream.write(_LENGTH.pack(sum(view.nbytes for view in views)))
    for view in views:
        stream.write(view)
    stream.flush()


def _read_exact(stream, size: int) -> bytearray:
    buffer = bytearray(size)
    view, done = memoryview(buffer), 0
    while done < size:
        got = stream.readinto(view[done:])
        if not got:
            raise EOFError
        done += got
    return buffer


def _read_frame(stream) -> bytearray:
    return _read_exact(stream, _LENGTH.unpack(_read_exact(stream, _LENGTH.size))[0])


def hits_to_parts(cast) -> list:
    """`LidarModel.cast`'s output as the parts of one frame (int32 / float32: the values are exact in
    them), written as they are: joining them into bytes first cost 0.3 ms a sweep."""
    return [np.ascontiguousarray(a, dtype) for a, (_, dtype, _) in zip(cast, _HIT_DTYPES)]


def hits_from_bytes(payload) -> tuple:
    """The inverse of `hits_to_parts` (joined), with `LidarModel.cast`'s dtypes (int64 index, float64 range)."""
    n = len(payload) // _HIT_BYTES
    arrays, offset = [], 0
    for _, dtype, width in _HIT_DTYPES:
        a = np.frombuffer(payload, dtype, n * width, offset)
        arrays.append(a.reshape(n, width) if width > 1 else a)
        offset += a.nbytes
    index, t_hit, surface, cos_incidence = arrays
    return index.astype(np.int64), t_hit.astype(np.float64), surface, cos_incidence


# A sweep's returns on the wire (`LidarModel.returns`): flat ray index, measured range, intensity.
_RETURN_DTYPES = (np.int32, np.float64, np.float32)
_RETURN_BYTES = sum(np.dtype(dtype).itemsize for dtype in _RETURN_DTYPES)


def returns_to_parts(returns: tuple) -> list:
    """`LidarModel.returns`' output as the parts of one frame (int32 index: exact in it)."""
    return [np.ascontiguousarray(a, dtype) for a, dtype in zip(returns, _RETURN_DTYPES)]


def returns_from_bytes(payload) -> tuple:
    """The inverse of `returns_to_parts` (joined)."""
    n = len(payload) // _RETURN_BYTES
    arrays, offset = [], 0
    for dtype in _RETURN_DTYPES:
        arrays.append(np.frombuffer(payload, dtype, n, offset))
        offset += arrays[-1].nbytes
    return tuple(arrays)


class Caster:
    """The parent's end of one process; its jobs are done in order.

    A caster: `sweeps(lidar_cfg, count)` queues the casts of `count` sweeps, whose firing poses
    follow, one `firing_poses(T_map_sensor)` each (the hits go to the measuring process). The
    measuring process: `gt_map(cfg)` queues a ground-truth map, `result()` returns the next pickled
    answer (the OccupancyGrid, a 2D scan); `measure(...)` queues the measurement of the casters'
    sweeps, `next_returns()` returns the next one's `LidarModel.returns` output.
    """

    def __init__(self, jobs, answers=None):
        self._jobs, self._answers = jobs, answers

    def _send(self, job) -> None:
        self._send_bytes(pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL))

    def _send_bytes(self, payload) -> None:
        try:
            _write_frame(self._jobs, payload)
        except (BrokenPipeError, ValueError):  # ValueError: closed here after an error elsewhere
            raise _ended() from None

    def _receive(self) -> bytearray:
        try:
            return _read_frame(self._answers)
        except (EOFError, ValueError):
            raise _ended() from None

    def sweeps(self, lidar_cfg, count: int) -> None:
        self._send(("sweeps", lidar_cfg, int(count)))

    def firing_poses(self, T_map_sensor: np.ndarray) -> None:
        """The next queued sweep's (C, 4, 4) poses, as the float32 the cast takes (the same numbers)."""
        self._send_bytes(np.ascontiguousarray(T_map_sensor[:, :3], dtype=np.float32).tobytes())

    def measure(self, lidar_cfg, seed: int, starts_s, epoch_ns: int, scan2d=None) -> None:
        """The sweeps starting at `starts_s`, cast by the casters in turn: their returns, each followed
        by the 2D scan of its LidarScan (stamped `epoch_ns` on) when `scan2d` is (T_base_lidar,
        Scan2DConfig)."""
        self._send(("measure", lidar_cfg, int(seed), [float(s) for s in starts_s], int(epoch_ns), scan2d))

    def next_returns(self) -> tuple:
        return returns_from_bytes(self._receive())

    def gt_map(self, gt_cfg) -> None:
        self._send(("gt_map", gt_cfg))

    def result(self):
        return pickle.loads(self._receive())

    def no_more_jobs(self) -> None:
        """The process ends after answering the jobs queued so far (its answers can still be read)."""
        try:
            self._jobs.close()
        except BrokenPipeError:  # it ended already: reading its answers says why
            pass

    def close(self) -> None:
        # Answers first: a process blocked on writing one then ends (and the casters blocked on
        # sending it hits), which frees a thread of the parent blocked on sending poses (a job
        # stream can only be closed after that).
        for stream in (self._answers, self._jobs):
            try:
                if stream is not None:
                    stream.close()
            except BrokenPipeError:
                pass


def _ended() -> SimError:
    return SimError("a ray-casting process ended early (its error above)")


class CastingProcesses:
    """The measuring process and `casters` ray-casting processes for the world of (`world_cfg`,
    `seed`). `measurer` (a Caster) talks to the first: ground-truth maps (`gt_map`), and the
    measurement of the sweeps (`measure`), whose hits the others send it; `casters[k]` gives the
    k-th caster its sweeps (their answers go to the measuring process, not here).

    One interpreter is started fresh; once it has imported the serving code and built the world
    (with the ground mesh, when there are casters), and before any casting, it forks the casters:
    no thread pool exists yet to cross a fork, and the imports and the world are paid once. The
    casters build the LiDAR's scene at once. `close()` ends them all: at once when they still have
    work (an error or an early stop)."""

    def __init__(self, world_cfg, seed: int, casters: int):
        jobs, answers = [os.pipe() for _ in range(1 + casters)], os.pipe()
        theirs = [jobs[0][0], answers[1]] + [job_read for job_read, _ in jobs[1:]]
        root = str(Path(__file__).resolve().parents[2])  # the checkout this module comes from
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
        try:
            self._process = subprocess.Popen([sys.executable, "-c", "from datasets.sim.cast_process import main; main()",
                                              *map(str, theirs)], stdin=subprocess.PIPE, pass_fds=theirs, env=env)
        finally:
            for fd in theirs:
                os.close(fd)
        try:
            self._process.stdin.write(pickle.dumps((world_cfg, seed), protocol=pickle.HIGHEST_PROTOCOL))
            self._process.stdin.close()
        except BrokenPipeError:
            pass  # it ended at once: the first answer read says so
        for fd in [answers[0]] + [job_write for _, job_write in jobs]:
            _enlarge_pipe(fd)
        self.measurer = Caster(os.fdopen(jobs[0][1], "wb"), os.fdopen(answers[0], "rb", buffering=0))
        self.casters = [Caster(os.fdopen(job_write, "wb")) for _, job_write in jobs[1:]]

    def close(self) -> None:
        # Closed pipes end every process: at its next job (end of input) or its next answer (broken
        # pipe). The measurer's answers first: its end ends the casters' (see `Caster.close`).
        for caster in [self.measurer] + self.casters:
            caster.close()
        try:
            self._process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()


def _enlarge_pipe(fd: int) -> None:
    try:
        fcntl.fcntl(fd, _F_SETPIPE_SZ, _PIPE_BYTES)
    except OSError:  # a smaller limit: the default pipe size only costs lookahead
        pass


def _serve(world, jobs, answers, hits=()) -> None:
    """A process's loop: jobs from `jobs`, answers to `answers`, until `jobs` ends; `hits`: the
    casters' streams of hits (the measuring process)."""
    from datasets.sim.gt_map import ground_truth_map
    from datasets.sim.lidar import LidarModel

    while True:
        try:
            job = pickle.loads(_read_frame(jobs))
        except EOFError:
            return
        if job[0] == "sweeps":
            _, lidar_cfg, count = job
            lidar, scene = LidarModel(lidar_cfg), world.scene()
            for _ in range(count):
                T_map_sensor = np.frombuffer(_read_frame(jobs), np.float32).reshape(lidar.columns, 3, 4)
                _write_parts(answers, hits_to_parts(lidar.cast(scene, T_map_sensor, nthreads=1)))
        elif job[0] == "measure":
            _measure_sweeps(hits, answers, *job[1:])
        elif job[0] == "gt_map":
            _write_frame(answers, pickle.dumps(ground_truth_map(world, job[1]), protocol=pickle.HIGHEST_PROTOCOL))


def _measure_sweeps(hits: list, answers, lidar_cfg, seed: int, starts_s, epoch_ns: int, scan2d) -> None:
    """The returns of the sweeps starting at `starts_s`, cast by the casters in turn, measured in
    sweep order (the noise is one random sequence); each followed by its 2D scan (pickled) when
    `scan2d` is (T_base_lidar, Scan2DConfig). Returns, not scans: 40 % of the bytes, and the points
    are made once, where they are written."""
    from datasets.sim.lidar import LidarModel
    from datasets.sim.sensors import scan2d_from_points

    lidar = LidarModel(lidar_cfg, seed)
    for k, start_s in enumerate(starts_s):
        returns = lidar.returns(hits_from_bytes(_read_frame(hits[k % len(hits)])))
        _write_parts(answers, returns_to_parts(returns))
        if scan2d is not None:
            # The points and the header stamp only: a 2D scan needs no per-point stamps, intensities or rings.
            stamp_ns = lidar.sweep_stamp_ns(start_s + lidar.firing_offsets_s(), epoch_ns)
            scan = scan2d_from_points(lidar.points(returns), stamp_ns, *scan2d)
            _write_frame(answers, pickle.dumps(scan, protocol=pickle.HIGHEST_PROTOCOL))


def _serve_one(world, jobs_fd: int, answers_fd: int, hits_fds=(), with_scene: bool = False) -> None:
    hits = [os.fdopen(fd, "rb", buffering=0) for fd in hits_fds]
    try:
        if with_scene:
            world.scene()  # the LiDAR's scene and Embree's BVH (on all cores) before the sweeps arrive
        _serve(world, os.fdopen(jobs_fd, "rb", buffering=0), os.fdopen(answers_fd, "wb"), hits)
    except (BrokenPipeError, EOFError):  # the parent stopped early (EOFError: amid a sweep's poses)
        pass
    finally:
        for stream in hits:  # a caster blocked on sending hits then ends (broken pipe)
            stream.close()


def main() -> None:
    """The processes: argv holds the measuring process's (job fd, answer fd) and each caster's job
    fd, stdin the pickled (world settings, seed); this one measures, the forked ones cast."""
    import signal

    # Ctrl-C is the parent's to handle: it closes the pipes, which ends these processes.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # What libraries print goes to stderr: the answer pipes carry answers only.
    os.dup2(2, 1)
    # The imports of the serving code, once, before forking.
    import datasets.sim.gt_map  # noqa: F401
    import datasets.sim.lidar  # noqa: F401
    import datasets.sim.sensors  # noqa: F401
    from datasets.sim.open3d_core import open3d
    from datasets.sim.world import World
    open3d()
    world_cfg, seed = pickle.load(sys.stdin.buffer)
    fds = [int(a) for a in sys.argv[1:]]
    jobs_fd, answers_fd, caster_jobs = fds[0], fds[1], fds[2:]
    world = World(world_cfg, seed)
    if caster_jobs:
        world.ground.mesh()  # numpy only: built once here, every LiDAR scene takes it
    hits = [os.pipe() for _ in caster_jobs]  # caster -> this process
    for fd in [read for read, _ in hits]:
        _enlarge_pipe(fd)
    forked = []
    for job_fd, (_, hits_write) in zip(caster_jobs, hits):
        pid = os.fork()
        if pid == 0:
            for fd in [jobs_fd, answers_fd] + [f for pair in hits for f in pair] + caster_jobs:
                if fd not in (job_fd, hits_write):
                    os.close(fd)
            _serve_and_end([], world, job_fd, hits_write, with_scene=True)
        forked.append(pid)
    for fd in caster_jobs + [write for _, write in hits]:
        os.close(fd)
    _serve_and_end(forked, world, jobs_fd, answers_fd, [read for read, _ in hits])


def _serve_and_end(forked: list, *serving, **options) -> None:
    """`_serve_one(*serving, **options)`, then waits for the forked processes and ends this one
    (without exit handlers)."""
    import traceback

    try:
        _serve_one(*serving, **options)
        code = 0
    except BaseException:
        traceback.print_exc()
        code = 1
    for pid in forked:
        os.waitpid(pid, 0)  # their CPU time then counts in this process's children
    os._exit(code)  # answers are flushed; nothing else to tidy (and forked copies must not run exit handlers)
