"""Ray casting in processes of their own: the LiDAR sweeps and the ground-truth map.

Open3D's `RaycastingScene.cast_rays` holds the GIL for the whole cast (about 6 ms a sweep), so
casting threads of one process run one after the other and stall its other threads (measuring,
bag writing). The casting processes (`CastingProcesses`) each rebuild the same world from its
settings and seed and answer their jobs in order through a pipe of their own: the hits of every
`count`-th sweep (cast with Embree on one core: the same numbers as casting here, same Embree,
same rays), or a ground-truth map. Open3D is then imported only by them.

Wire format, both ways: frames of an 8-byte little-endian length and a payload. The parent's
frames are pickles; a sweep's answer is its hits' arrays back to back (`_HIT_DTYPES`), any other
answer a pickle.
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
    stream.write(_LENGTH.pack(len(payload)))
    stream.write(payload)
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


def hits_to_bytes(cast) -> bytes:
    """`LidarModel.cast`'s output as one payload (int32 / float32: the values are exact in them)."""
    index, t_hit, surface, cos_incidence = cast
    return b"".join(np.ascontiguousarray(a, dtype).tobytes()
                    for a, (_, dtype, _) in zip((index, t_hit, surface, cos_incidence), _HIT_DTYPES))


def hits_from_bytes(payload) -> tuple:
    """The inverse of `hits_to_bytes`, with `LidarModel.cast`'s dtypes (int64 index, float64 range)."""
    n = len(payload) // _HIT_BYTES
    arrays, offset = [], 0
    for _, dtype, width in _HIT_DTYPES:
        a = np.frombuffer(payload, dtype, n * width, offset)
        arrays.append(a.reshape(n, width) if width > 1 else a)
        offset += a.nbytes
    index, t_hit, surface, cos_incidence = arrays
    return index.astype(np.int64), t_hit.astype(np.float64), surface, cos_incidence


class Caster:
    """The parent's end of one casting process; its jobs are answered in order.

    `sweeps(lidar_cfg, motion, T_base_sensor, starts_s)` queues the casts of the sweeps starting at
    `starts_s`, `next_hits()` returns the next one's `LidarModel.cast` output; `gt_map(cfg)`
    queues a ground-truth map, `result()` returns the next pickled answer (the OccupancyGrid).
    """

    def __init__(self, jobs, answers):
        self._jobs, self._answers = jobs, answers

    def _send(self, job) -> None:
        try:
            _write_frame(self._jobs, pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL))
        except (BrokenPipeError, ValueError):  # ValueError: closed here after an error elsewhere
            raise _ended() from None

    def _receive(self) -> bytearray:
        try:
            return _read_frame(self._answers)
        except (EOFError, ValueError):
            raise _ended() from None

    def sweeps(self, lidar_cfg, motion, T_base_sensor: np.ndarray, starts_s) -> None:
        self._send(("sweeps", lidar_cfg, motion, np.asarray(T_base_sensor, np.float64), [float(s) for s in starts_s]))

    def next_hits(self) -> tuple:
        return hits_from_bytes(self._receive())

    def gt_map(self, gt_cfg) -> None:
        self._send(("gt_map", gt_cfg))

    def result(self):
        return pickle.loads(self._receive())

    def no_more_jobs(self) -> None:
        """The process ends after answering the jobs queued so far (its answers can still be read)."""
        self._jobs.close()

    def close(self) -> None:
        for stream in (self._jobs, self._answers):
            try:
                stream.close()
            except BrokenPipeError:
                pass


def _ended() -> SimError:
    return SimError("a ray-casting process ended early (its error above)")


class CastingProcesses:
    """`count` casting processes for the world of (`world_cfg`, `seed`), `casters[k]` talking to the
    k-th; those from `scenes_from` on build the LiDAR's scene at once. One interpreter is started
    fresh; once it has imported the serving code and built the world (with the ground mesh, when
    scenes will take it), and before any casting, it forks the others: no thread pool exists yet
    to cross a fork, and the imports and the world are paid once. `close()` ends them all: at
    once when they still have work (an error or an early stop)."""

    def __init__(self, world_cfg, seed: int, count: int, scenes_from: int = 0):
        jobs, answers = [os.pipe() for _ in range(count)], [os.pipe() for _ in range(count)]
        theirs = [fd for (job_read, _), (_, answer_write) in zip(jobs, answers) for fd in (job_read, answer_write)]
        root = str(Path(__file__).resolve().parents[2])  # the checkout this module comes from
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
        try:
            self._process = subprocess.Popen([sys.executable, "-c", "from datasets.sim.cast_process import main; main()",
                                              *map(str, theirs)], stdin=subprocess.PIPE, pass_fds=theirs, env=env)
        finally:
            for fd in theirs:
                os.close(fd)
        try:
            self._process.stdin.write(pickle.dumps((world_cfg, seed, scenes_from), protocol=pickle.HIGHEST_PROTOCOL))
            self._process.stdin.close()
        except BrokenPipeError:
            pass  # it ended at once: the first answer read says so
        self.casters = []
        for (_, job_write), (answer_read, _) in zip(jobs, answers):
            try:
                fcntl.fcntl(answer_read, _F_SETPIPE_SZ, _PIPE_BYTES)
            except OSError:  # a smaller limit: the default pipe size only costs lookahead
                pass
            self.casters.append(Caster(os.fdopen(job_write, "wb"), os.fdopen(answer_read, "rb", buffering=0)))

    def close(self) -> None:
        # Closed pipes end every process: at its next job (end of input) or its next answer (broken pipe).
        for caster in self.casters:
            caster.close()
        try:
            self._process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()


def _serve(world, jobs, answers) -> None:
    """A casting process's loop: jobs from `jobs`, answers to `answers`, until `jobs` ends."""
    from datasets.sim.gt_map import ground_truth_map
    from datasets.sim.lidar import LidarModel

    while True:
        try:
            job = pickle.loads(_read_frame(jobs))
        except EOFError:
            return
        if job[0] == "sweeps":
            _, lidar_cfg, motion, T_base_sensor, starts_s = job
            lidar, scene = LidarModel(lidar_cfg), world.scene()
            for start_s in starts_s:
                _, cast = lidar.cast_moving(scene, motion, T_base_sensor, start_s, nthreads=1)
                _write_frame(answers, hits_to_bytes(cast))
        elif job[0] == "gt_map":
            _write_frame(answers, pickle.dumps(ground_truth_map(world, job[1]), protocol=pickle.HIGHEST_PROTOCOL))


def _serve_one(world, with_scene: bool, job_fd: int, answer_fd: int) -> None:
    try:
        if with_scene:
            world.scene()  # the LiDAR's scene and Embree's BVH (on all cores) before the sweeps arrive
        _serve(world, os.fdopen(job_fd, "rb", buffering=0), os.fdopen(answer_fd, "wb"))
    except BrokenPipeError:  # the parent stopped early
        pass


def main() -> None:
    """The casting processes: argv holds each one's (job fd, answer fd), stdin the pickled (world
    settings, seed, index of the first process with a LiDAR scene); this one serves the first."""
    import signal
    import traceback

    # Ctrl-C is the parent's to handle: it closes the pipes, which ends these processes.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # What libraries print goes to stderr: the answer pipes carry answers only.
    os.dup2(2, 1)
    # The imports of the serving code, once, before forking.
    import datasets.sim.gt_map  # noqa: F401
    import datasets.sim.lidar  # noqa: F401
    from datasets.sim.open3d_core import open3d
    from datasets.sim.world import World
    open3d()
    world_cfg, seed, scenes_from = pickle.load(sys.stdin.buffer)
    fds = [int(a) for a in sys.argv[1:]]
    pairs, mine, forked = list(zip(fds[::2], fds[1::2])), 0, []
    world = World(world_cfg, seed)
    if scenes_from < len(pairs):
        import datasets.sim.motion  # noqa: F401  (scipy's splines: the sweeps' jobs hold a Motion)
        world.ground.mesh()  # numpy only: built once here, every LiDAR scene takes it
    for k in range(1, len(pairs)):
        pid = os.fork()
        if pid == 0:
            mine, forked = k, []
            break
        forked.append(pid)
    for k, pair in enumerate(pairs):
        if k != mine:
            for fd in pair:
                os.close(fd)
    try:
        _serve_one(world, mine >= scenes_from, *pairs[mine])
        code = 0
    except BaseException:
        traceback.print_exc()
        code = 1
    for pid in forked:
        os.waitpid(pid, 0)  # their CPU time then counts in this process's children
    os._exit(code)  # answers are flushed; nothing else to tidy (and forked copies must not run exit handlers)
