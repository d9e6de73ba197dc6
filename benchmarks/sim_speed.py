"""How fast `orchard-sim` generates data, per sensor, as a ratio to real time (target: >= 10x, bar 8x).

Each sensor set runs the real command end to end (start-up included) in a child process on the
orchard-rows scenario: LiDAR + IMU + odometry (the target), all default sensors, and each of
LiDAR, IMU and odometry alone. Reported per run: wall time, CPU time of the child (user + sys,
all its threads and its ray-casting processes, from getrusage) and the ratios of simulated seconds
to each. On a shared machine wall time measures the load, not the simulator, so the CPU ratio is
the figure to read: it is what one idle core would take. The "idle 2-core" column estimates the
wall time on two idle cores from the per-thread CPU times of the child and of its casting
processes (sampled from /proc every 50 ms): the serial start (until a second thread gets busy)
plus the rest spread over two cores, but no less than its busiest thread; it assumes perfect
overlap, so it is a lower bound on that wall time (an upper bound on the ratio). Each run's line
ends with the CPU s of each process from the same samples: the command's ("parent"), the measuring
process it starts and the casters that one forks.

`--baseline REV` runs the same sets with the simulator of another commit (its `datasets/` from
`git archive`, nothing checked out) alternately with this one, and prints the CPU ratio old/new.
`--stages` prints where the time goes inside one real run of the LiDAR + IMU + odometry set: CPU
seconds per stage and thread (the stage functions wrapped with per-thread clocks, in a child
process so that the imports count).
`--startup N` prints the start-up's parts (CPU s, one fresh process per round: the command's
imports, open3d, the world, the drive, the motion splines, the ray-casting scene, opening the bag and
writing /tf_static; open3d and the scene are the casting processes' share since they exist), N
rounds, alternating with `--baseline` when given.

    .venv/bin/python benchmarks/sim_speed.py [--duration 60] [--seed 11] [--baseline REV] [--stages] [--startup N]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OFF = {"lidar": {"enabled": False}, "imu": {"enabled": False}, "odometry": {"enabled": False},
       "gnss": {"enabled": False}, "scan2d": {"enabled": False}}
SETS = {  # name -> the sensors switched on (None: the scenario's defaults)
    "LiDAR + IMU + odometry": ("lidar", "imu", "odometry"),
    "all default sensors": None,
    "LiDAR alone": ("lidar",),
    "IMU alone": ("imu",),
    "odometry alone": ("odometry",),
}

# The child: orchard-sim's entry point with a sampler of per-thread CPU times beside it.
CHILD = r"""
import json, os, sys, threading, time
tick, main_tid = os.sysconf("SC_CLK_TCK"), os.getpid()
cpu, start, process_of = {}, {}, {}
def tasks(pid, depth=0):
    # this process's threads, then those of its child processes and theirs (the casting processes)
    try:
        tids = [int(name) for name in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return []
    found = [(pid, tid, depth) for tid in tids]
    for tid in tids:
        try:
            children = open(f"/proc/{pid}/task/{tid}/children").read().split()
        except OSError:
            continue
        for child in children:
            found += tasks(int(child), depth + 1)
    return found
def sample():
    for pid, tid, depth in tasks(main_tid):
        if tid == sampler_tid:
            continue
        try:
            fields = open(f"/proc/{pid}/task/{tid}/stat").read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        cpu[tid] = (int(fields[11]) + int(fields[12])) / tick
        process_of[tid] = (pid, depth)
    others = sum(v for k, v in cpu.items() if k != main_tid)
    if not start and others > 0.05:
        start.update(main=cpu[main_tid], total=sum(cpu.values()))
def loop():
    while True:
        sample()
        time.sleep(0.05)
sampler = threading.Thread(target=loop, daemon=True)
sampler_tid = None
sampler.start()
sampler_tid = sampler.native_id
def finish(code, exit=sys.exit):
    sample()
    own = open(f"/proc/self/task/{sampler_tid}/stat").read().rsplit(")", 1)[1].split()
    json.dump({"threads_cpu_s": cpu, "process_of": process_of, "main_tid": main_tid, "parallel_start": start,
               "sampler_cpu_s": (int(own[11]) + int(own[12])) / tick}, open(os.environ["SIM_THREADS_JSON"], "w"))
    exit(code)
# sim_main may end the process itself (os._exit, no teardown): the figures are written first
real_exit = os._exit
os._exit = lambda code: finish(code, real_exit)
from datasets.cli import sim_main
try:
    sim_main()
except SystemExit as exit:
    finish(exit.code)
finish(0)
"""


PROCESS_ROLES = ("parent", "measuring", "casters")  # by depth under the command: its process, the one it starts, that one's forks


def process_cpu_s(threads: dict) -> dict:
    """CPU s per process as sampled (every 50 ms: a process's last 50 ms before it ends may be missed),
    by role: {"parent": s, "measuring": s, "casters": [s, ...]}."""
    per_pid: dict = {}
    for tid, seconds in threads["threads_cpu_s"].items():
        pid, depth = threads["process_of"][tid]
        role = PROCESS_ROLES[min(depth, len(PROCESS_ROLES) - 1)]
        per_pid.setdefault((role, pid), 0.0)
        per_pid[(role, pid)] += seconds
    roles: dict = {}
    for (role, _), seconds in sorted(per_pid.items(), key=lambda item: item[0][1]):
        roles.setdefault(role, []).append(seconds)
    return {role: values if role == "casters" else sum(values) for role, values in roles.items()}


def idle_two_core_s(threads: dict) -> float | None:
    """Estimated wall s on two idle cores: serial start + the rest over two cores, at least its busiest thread."""
    cpu = {int(k): v for k, v in threads["threads_cpu_s"].items()}
    start = threads["parallel_start"]
    if not start:
        return sum(cpu.values())
    main = threads["main_tid"]
    rest = sum(cpu.values()) - start["total"]
    busiest = max([cpu[main] - start["main"]] + [v for k, v in cpu.items() if k != main])
    return start["total"] + max(rest / 2, busiest)


def _config(on) -> str:
    import yaml

    if on is None:
        return ""
    return yaml.safe_dump({k: v for k, v in OFF.items() if k not in on})


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_command(duration_s: float, seed: int, on, work: Path, pythonpath: Path | None = None) -> dict:
    """One `orchard-sim` run in a child process: wall s, CPU s (child, all threads) and its summary."""
    cfg = work / "sensors.yaml"
    cfg.write_text(_config(on))
    out = work / "run"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-c", CHILD, "--scenario", "orchard-rows", "--duration", str(duration_s), "--seed", str(seed),
           "--json", "-o", str(out)] + (["--config", str(cfg)] if on is not None else [])
    env = dict(os.environ, SIM_THREADS_JSON=str(work / "threads.json"))
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    cpu0, wall0 = _children_cpu_s(), time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=pythonpath or ROOT)
    wall, cpu = time.perf_counter() - wall0, _children_cpu_s() - cpu0
    if done.returncode != 0:
        raise SystemExit(f"orchard-sim failed: {done.stderr.strip().splitlines()[-1:]}")
    summary = json.loads((out / "summary.json").read_text())
    shutil.rmtree(out, ignore_errors=True)
    threads = json.loads((work / "threads.json").read_text())
    cpu -= threads["sampler_cpu_s"]  # the sampler is ours, not the simulator's
    return {"wall_s": wall, "cpu_s": cpu, "summary": summary, "idle_2core_s": idle_two_core_s(threads),
            "processes": process_cpu_s(threads)}


def baseline_tree(rev: str, work: Path) -> Path:
    """The `datasets/` package of commit `rev`, unpacked into `work` (git archive: read-only on the repo)."""
    target = work / f"baseline-{rev}"
    target.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "datasets"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(target)], input=archive.stdout, check=True)
    return target


def _line(name: str, duration_s: float, r: dict) -> str:
    processes = ", ".join(f"{role} " + ("+".join(f"{v:.2f}" for v in value) if isinstance(value, list) else f"{value:.2f}")
                          for role, value in r["processes"].items())
    return (f"  {name:24s} {r['wall_s']:6.2f} s wall {duration_s / r['wall_s']:5.1f}x | {r['cpu_s']:6.2f} s CPU "
            f"{duration_s / r['cpu_s']:5.1f}x | idle 2-core {r['idle_2core_s']:5.2f} s {duration_s / r['idle_2core_s']:5.1f}x"
            f" | CPU s per process: {processes}")


# Stages of the real command: (module, attribute, label); a class attribute is wrapped on the class.
# Inner stages are listed apart from the stage that contains them (labels say "of which"). The
# casting processes' work (ray-casting scenes, Embree casts, the LiDAR sensor model and 2D scans
# in the measuring process, the ground-truth map) is not wrapped: `--stages` prints their CPU time
# as one line.
STAGES = (
    ("datasets.sim.run", "CastingProcesses", "start: casting processes (started; their work apart)"),
    ("datasets.sim.run", "World", "start: world (meshes)"),
    ("datasets.sim.trajectories", "drive", "start: drive (plant, controller)"),
    ("datasets.sim.trajectories", "motion_from_log", "start: motion splines"),
    ("datasets.sim.lidar.LidarModel", "firing_poses", "LiDAR firing poses (sent to the casting processes)"),
    ("datasets.sim.cast_process.Caster", "next_returns", "LiDAR scans from the measuring process (incl. waiting)"),
    ("datasets.sim.imu.ImuModel", "samples", "IMU samples"),
    ("datasets.sim.sensors", "odometry_poses", "odometry dead reckoning"),
    ("datasets.sim.sensors", "odometry_records", "odometry records"),
    ("datasets.bag_writer.BagWriter", "write", "bag: records to CDR + storage"),
    ("rosbags.rosbag2.storage_sqlite3.Sqlite3Writer", "write", "  of which sqlite inserts"),
    ("datasets.record_messages", "cloud_array", "  of which PointCloud2 point packing"),
    ("datasets.bag_writer.BagWriter", "close", "bag: close (commit)"),
    ("datasets.sim.run", "_write_ground_truth", "ground truth files (TUM, map, world, overview)"),
)

PROFILE_CHILD = r"""
import collections, importlib, json, sys, threading, time
t0 = time.process_time()
from datasets.sim import scenario_config, simulate
import datasets.bag_writer, datasets.record_messages, datasets.sim.run, rosbags.rosbag2.storage_sqlite3
imports = time.process_time() - t0
cpu, calls = collections.defaultdict(float), collections.defaultdict(int)
def owner_of(path):
    parts = path.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for name in parts[cut:]:
            obj = getattr(obj, name)
        return obj
def wrap(owner, name, label):
    fn = getattr(owner, name)
    def timed(*a, **k):
        c0 = time.thread_time()
        try:
            return fn(*a, **k)
        finally:
            key = label + "|" + threading.current_thread().name.rsplit("_", 1)[0]
            cpu[key] += time.thread_time() - c0
            calls[key] += 1
    setattr(owner, name, timed)
for path, name, label in json.loads(sys.argv[1]):
    wrap(owner_of(path), name, label)
totals = {}
run = threading.Thread.run
def counted(self):
    try:
        run(self)
    finally:
        totals[self.name.rsplit("_", 1)[0]] = totals.get(self.name.rsplit("_", 1)[0], 0.0) + time.thread_time()
threading.Thread.run = counted
cfg = scenario_config("orchard-rows", sys.argv[4], duration_s=float(sys.argv[2]), seed=int(sys.argv[3]))
c0, w0 = time.process_time(), time.perf_counter()
summary = simulate(cfg, sys.argv[5])
totals["MainThread (simulate)"] = time.thread_time() - imports
json.dump({"imports_s": imports, "simulate_cpu_s": time.process_time() - c0, "simulate_wall_s": time.perf_counter() - w0,
           "casting_cpu_s": summary["generation_cpu_s"] - (time.process_time() - c0),
           "threads": totals, "cpu": cpu, "calls": calls, "sweeps": summary["lidar_scans"]}, sys.stdout)
"""


STARTUP_CHILD = r"""
import json, os, sys, time
clock = time.process_time
parts, c = {}, clock()
def done(name):
    global c
    now = clock()
    parts[name] = now - c
    c = now
import datasets.cli
from datasets.sim import scenario_config, scenarios
from datasets.sim.world import World
from datasets.sim.robot import SkidSteerPlant
from datasets.sim.trajectories import drive, motion_from_log
from datasets.sim.mounting import extrinsics, static_transforms
from datasets.bag_writer import BagWriter
done("imports (command, simulator, bag writer)")
from datasets.sim.open3d_core import open3d
open3d()
done("open3d (casting processes)")
cfg = scenario_config("orchard-rows", sys.argv[1], duration_s=float(sys.argv[2]), seed=int(sys.argv[3]))
world = World(cfg.world, cfg.seed)
done("world (meshes)")
start_xy, start_yaw, controller = scenarios.plan(cfg, world)
plant = SkidSteerPlant(cfg.robot, world.ground, start_xy, start_yaw, seed=cfg.seed)
log = drive(plant, controller, cfg.duration_s)
done("drive (plant, controller)")
motion = motion_from_log(log, plant)
done("motion splines")
world.scene()
done("ray-casting scene (ground mesh, BVH; each casting process)")
with BagWriter(os.path.join(sys.argv[4], "bag"), lidar_layout=cfg.lidar.layout) as bag:
    bag.write_static_transforms(static_transforms(extrinsics(cfg.mount), cfg.tf_static, cfg.seed), 0)
done("bag open + /tf_static")
json.dump(parts, sys.stdout)
"""


def startup_parts(duration_s: float, seed: int, work: Path, pythonpath: Path | None = None,
                  on=SETS["LiDAR + IMU + odometry"]) -> dict:
    """CPU s of each part of the serial start-up, in a fresh child process (imports included)."""
    cfg, out = work / "startup.yaml", work / "startup"
    cfg.write_text(_config(on))
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    done = subprocess.run([sys.executable, "-c", STARTUP_CHILD, str(cfg), str(duration_s), str(seed), str(out)],
                          capture_output=True, text=True, cwd=pythonpath or ROOT,
                          env=dict(os.environ, PYTHONPATH=str(pythonpath or ROOT)))
    shutil.rmtree(out, ignore_errors=True)
    if done.returncode != 0:
        raise SystemExit(f"start-up run failed: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout)


def _startup_line(name: str, parts: dict) -> str:
    return f"  {name:10s} " + ", ".join(f"{k} {v:.2f}" for k, v in parts.items()) + f" | sum {sum(parts.values()):.2f} s CPU"


def stages(duration_s: float, seed: int, work: Path, on=SETS["LiDAR + IMU + odometry"]) -> dict:
    """CPU seconds per stage and per thread of one real `simulate` run (in a child process, so
    that its imports count), the stage functions wrapped with per-thread CPU clocks."""
    cfg, out = work / "stages.yaml", work / "stages"
    cfg.write_text(_config(on))
    shutil.rmtree(out, ignore_errors=True)
    done = subprocess.run([sys.executable, "-c", PROFILE_CHILD, json.dumps(STAGES), str(duration_s), str(seed),
                           str(cfg), str(out)], capture_output=True, text=True, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    shutil.rmtree(out, ignore_errors=True)
    if done.returncode != 0:
        raise SystemExit(f"profiled run failed: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout)


def print_stages(result: dict) -> None:
    sweeps = result["sweeps"]
    print(f"stages of one run (CPU s per thread, thread_time; {sweeps} sweeps; "
          f"run {result['simulate_cpu_s']:.2f} s CPU in this process, {result['simulate_wall_s']:.2f} s wall, after imports):")
    print(f"  {'start: imports (numpy, scipy, rosbags, ...)':56s} {'MainThread':22s} {result['imports_s']:6.2f}")
    order = {label: i for i, (_, _, label) in enumerate(STAGES)}
    for key, seconds in sorted(result["cpu"].items(), key=lambda kv: (order[kv[0].split("|")[0]], kv[0])):
        label, thread = key.split("|")
        per = f"  ({seconds / sweeps * 1e3:.2f} ms/sweep)" if sweeps and "LiDAR" in label else ""
        print(f"  {label:56s} {thread:22s} {seconds:6.2f}{per}")
    print("  threads' CPU s: " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(result["threads"].items())))
    if result["casting_cpu_s"] > 0.005:  # the stages above are this process's; the casters' are not wrapped
        print(f"  casting processes' CPU s (imports, world, scenes, ground-truth map, casts, sensor model): "
              f"{result['casting_cpu_s']:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--baseline", help="a git revision whose simulator runs alternately as the peer")
    parser.add_argument("--sets", default="all", help="comma-separated set names' first words (e.g. LiDAR,all)")
    parser.add_argument("--stages", action="store_true", help="also print the CPU seconds per stage and thread")
    parser.add_argument("--startup", type=int, default=0, metavar="N",
                        help="only print the start-up's parts, N rounds (alternating with --baseline)")
    args = parser.parse_args()
    sets = {k: v for k, v in SETS.items() if args.sets == "all" or k.split()[0] in args.sets.split(",")}
    work = Path(tempfile.mkdtemp(prefix="sim-speed-"))
    try:
        peer = baseline_tree(args.baseline, work) if args.baseline else None
        print(f"orchard-rows, {args.duration:g} s simulated, seed {args.seed}, {len(os.sched_getaffinity(0))} cores, "
              f"load average {os.getloadavg()[0]:.1f} at the start")
        if args.startup:
            print("start-up parts (CPU s, process_time, one fresh process each):")
            for _ in range(args.startup):
                print(_startup_line("this code", startup_parts(args.duration, args.seed, work)), flush=True)
                if peer is not None:
                    print(_startup_line(args.baseline, startup_parts(args.duration, args.seed, work, peer)), flush=True)
            return
        for name, on in sets.items():
            ours = run_command(args.duration, args.seed, on, work)
            print(_line(name, args.duration, ours), flush=True)
            if peer is not None:
                old = run_command(args.duration, args.seed, on, work, pythonpath=peer)
                print(_line(f"  {args.baseline}", args.duration, old) +
                      f" | CPU old/new {old['cpu_s'] / ours['cpu_s']:.2f}x", flush=True)
        if "LiDAR + IMU + odometry" in sets:
            target = run_command(args.duration, args.seed, SETS["LiDAR + IMU + odometry"], work)
            print(_line("LiDAR + IMU + odometry", args.duration, target) + " (again)")
            for label, seconds in (("per CPU second", target["cpu_s"]), ("idle 2-core estimate", target["idle_2core_s"])):
                ratio = args.duration / seconds
                verdict = "met" if ratio >= 10 else ("NOT met, the 8x bar met" if ratio >= 8 else "NOT met, nor the 8x bar")
                print(f"  LiDAR + IMU + odometry {label}: {ratio:.1f}x real time -> target 10x {verdict}")
        if args.stages:
            print_stages(stages(args.duration, args.seed, work))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
