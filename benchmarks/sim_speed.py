"""How fast `orchard-sim` generates data, per sensor, as a ratio to real time (target: >= 10x, bar 8x).

Each sensor set runs the real command end to end (start-up included) in a child process on the
orchard-rows scenario: LiDAR + IMU + odometry (the target), all default sensors, and each of
LiDAR, IMU and odometry alone. Reported per run: wall time, CPU time of the child (user + sys,
all its threads, from getrusage) and the ratios of simulated seconds to each. On a shared
machine wall time measures the load, not the simulator, so the CPU ratio is the figure to read:
it is what one idle core would take. The "idle 2-core" column estimates the wall time on two idle
cores from the child's per-thread CPU times (sampled from /proc every 50 ms): the serial start
(until a second thread gets busy) plus the rest spread over two cores, but no less than its
busiest thread; it assumes perfect overlap, so it is a lower bound on that wall time (an upper
bound on the ratio).

`--baseline REV` runs the same sets with the simulator of another commit (its `datasets/` from
`git archive`, nothing checked out) alternately with this one, and prints the CPU ratio old/new.
`--stages` prints where the time goes inside one run (CPU seconds per stage, in-process).

    .venv/bin/python benchmarks/sim_speed.py [--duration 60] [--seed 11] [--baseline REV] [--stages]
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
cpu, start = {}, {}
def sample():
    for name in os.listdir("/proc/self/task"):
        tid = int(name)
        if tid == sampler_tid:
            continue
        try:
            fields = open(f"/proc/self/task/{tid}/stat").read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        cpu[tid] = (int(fields[11]) + int(fields[12])) / tick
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
from datasets.cli import sim_main
try:
    sim_main()
except SystemExit as exit:
    code = exit.code
else:
    code = 0
sample()
own = open(f"/proc/self/task/{sampler_tid}/stat").read().rsplit(")", 1)[1].split()
json.dump({"threads_cpu_s": cpu, "main_tid": main_tid, "parallel_start": start,
           "sampler_cpu_s": (int(own[11]) + int(own[12])) / tick}, open(os.environ["SIM_THREADS_JSON"], "w"))
sys.exit(code)
"""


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
    return {"wall_s": wall, "cpu_s": cpu, "summary": summary, "idle_2core_s": idle_two_core_s(threads)}


def baseline_tree(rev: str, work: Path) -> Path:
    """The `datasets/` package of commit `rev`, unpacked into `work` (git archive: read-only on the repo)."""
    target = work / f"baseline-{rev}"
    target.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "datasets"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(target)], input=archive.stdout, check=True)
    return target


def _line(name: str, duration_s: float, r: dict) -> str:
    return (f"  {name:24s} {r['wall_s']:6.2f} s wall {duration_s / r['wall_s']:5.1f}x | {r['cpu_s']:6.2f} s CPU "
            f"{duration_s / r['cpu_s']:5.1f}x | idle 2-core {r['idle_2core_s']:5.2f} s {duration_s / r['idle_2core_s']:5.1f}x")


def stages(duration_s: float, seed: int) -> dict:
    """CPU seconds per stage of one in-process run (the stages `simulate` chains), measured alone."""
    started = time.process_time()
    out: dict[str, float] = {}

    def clock(name, fn, cpu=time.process_time):
        t0 = cpu()
        value = fn()
        out[name] = out.get(name, 0.0) + cpu() - t0
        return value

    def imports():
        import open3d  # noqa: F401

        from datasets.bag_writer import BagWriter  # noqa: F401
        from datasets.sim import scenario_config  # noqa: F401
        from datasets.trajectory_io import write_tum  # noqa: F401
    clock("start-up imports (in this process)", imports)
    import numpy as np

    from datasets.bag_writer import BagWriter
    from datasets.records import ImuSample, Trajectory
    from datasets.sim import scenario_config, scenarios
    from datasets.sim.gt_map import ground_truth_map
    from datasets.sim.imu import ImuModel
    from datasets.sim.lidar import LidarModel
    from datasets.sim.mounting import extrinsics
    from datasets.sim.robot import SkidSteerPlant
    from datasets.sim.sensors import odometry_poses, odometry_records, scan2d_from_sweep
    from datasets.sim.trajectories import drive, motion_from_log
    from datasets.sim.world import World
    from datasets.trajectory_io import write_tum

    cfg = scenario_config("orchard-rows", duration_s=duration_s, seed=seed)
    world = clock("world (meshes)", lambda: World(cfg.world, cfg.seed))
    start_xy, start_yaw, controller = scenarios.plan(cfg, world)
    plant = SkidSteerPlant(cfg.robot, world.ground, start_xy, start_yaw, seed=cfg.seed)
    log = clock("drive (plant) + motion splines", lambda: drive(plant, controller, cfg.duration_s))
    motion = clock("drive (plant) + motion splines", lambda: motion_from_log(log, plant))
    scene = clock("ray-casting scene (Embree BVH)", world.scene)
    mounts = extrinsics(cfg.mount)
    lidar, imu = LidarModel(cfg.lidar, seed), ImuModel(cfg.imu, mounts["imu_link"], seed)
    starts = np.arange(int(duration_s * cfg.lidar.rate_hz)) / cfg.lidar.rate_hz
    casts = clock("LiDAR ray casting", lambda: [lidar.cast_moving(scene, motion, mounts["lidar_link"], s) for s in starts])
    scans = clock("LiDAR sensor model", lambda: [lidar.measure_moving(t, c) for t, c in casts])
    del casts
    flat = clock("2D scan from the sweeps", lambda: [scan2d_from_sweep(s, mounts["lidar_link"], cfg.scan2d) for s in scans])

    def imu_records():
        t = np.arange(int(duration_s * cfg.imu.rate_hz)) / cfg.imu.rate_hz
        s = imu.samples(motion, t)
        return [ImuSample(int(st), g, a) for st, g, a in zip(s["stamps_ns"], s["gyro"], s["accel"])]
    imus = clock("IMU samples + records", imu_records)

    def odom_records():
        rng = np.random.default_rng([seed, 7])
        ox, oy, oyaw, ov, ow = odometry_poses(log.t_s, log.wheel_v_mps, log.wheel_omega_radps, cfg.odometry, rng,
                                             cfg.robot.turn_slip)
        i = np.arange(0, log.t_s.size, 2)
        return odometry_records(np.arange(i.size), ox[i], oy[i], oyaw[i], ov[i], ow[i])
    odoms = clock("odometry records", odom_records)
    work = Path(tempfile.mkdtemp(prefix="sim-stages-"))
    try:
        with BagWriter(work / "bag") as writer:
            for topic, records in (("/points", scans), ("/imu", imus), ("/odom", odoms), ("/scan", flat)):
                clock(f"bag: {topic} (build, serialise, sqlite)", lambda: [writer.write(topic, r) for r in records])
        grid = clock("ground truth: occupancy map", lambda: ground_truth_map(world, cfg.gt_map))
        t_gt = np.arange(int(duration_s * cfg.ground_truth_rate_hz) + 1) / cfg.ground_truth_rate_hz

        def tum():
            T = motion.pose(t_gt)
            for frame in ("base_link", "lidar_link", "imu_link"):
                write_tum(work / f"{frame}.tum", Trajectory(np.arange(t_gt.size), T @ mounts.get(frame, np.eye(4)),
                                                            "map", frame))
        clock("ground truth: trajectories (TUM)", tum)

        def pictures():
            from datasets.map_io import save_map
            from datasets.pictures import draw_top_view

            save_map(grid, work / "map.yaml")
            draw_top_view(work / "overview.png", {"ground truth": motion.pose(t_gt)[:, :2, 3]}, grid=grid)
        clock("ground truth: map file + overview", pictures)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    out["total"] = time.process_time() - started
    out["_sweeps"] = len(scans)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--baseline", help="a git revision whose simulator runs alternately as the peer")
    parser.add_argument("--sets", default="all", help="comma-separated set names' first words (e.g. LiDAR,all)")
    parser.add_argument("--stages", action="store_true", help="also print the CPU seconds per stage")
    args = parser.parse_args()
    sets = {k: v for k, v in SETS.items() if args.sets == "all" or k.split()[0] in args.sets.split(",")}
    work = Path(tempfile.mkdtemp(prefix="sim-speed-"))
    try:
        peer = baseline_tree(args.baseline, work) if args.baseline else None
        print(f"orchard-rows, {args.duration:g} s simulated, seed {args.seed}, {len(os.sched_getaffinity(0))} cores, "
              f"load average {os.getloadavg()[0]:.1f} at the start")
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
            result = stages(args.duration, args.seed)
            sweeps = result.pop("_sweeps")
            print(f"stages (CPU s, in-process, each alone; {sweeps} sweeps):")
            for name, seconds in result.items():
                per = f"  ({seconds / sweeps * 1e3:.2f} ms/sweep)" if name.startswith("LiDAR") else ""
                print(f"  {name:44s} {seconds:6.2f}{per}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
