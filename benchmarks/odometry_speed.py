"""Throughput of `orchard-odometry` against rko_lio and KISS-ICP on the same simulated orchard bags.

Each runs as the command a user would run, end to end (start-up and decoding included), one
after the other on the same bag, `--repeats` times (the median counts). For each run: wall time,
CPU time (user + system of that process, from wait4: on a shared machine the wall time counts the
other processes' load, the CPU time does not), peak RSS and ATE against the simulator's ground
truth. Prints the throughput ratios (ours / peer, wall and CPU; above 1 means faster) and where
our CPU went per stage (`stage_cpu_s` of our summary: decode and stream, the scans' pairing with
their IMU samples and the gyro-units check, in the reader thread, the rest in the main thread and
the map's worker), and the CPU of our command over the bag's first 0.3 s alone: its fixed costs.

    .venv/bin/python benchmarks/odometry_speed.py [--duration 60] [--seeds 1] [--repeats 1]
        [--folders SIM_RUN ...] [--no-kiss] [--profile]

--profile: ours once more, in a process whose named steps (PROFILED) count their own thread's CPU
time, and the CPU of each thread at the end: where a run's CPU goes below the stages (the
registration's first linearisation, which searches every point and computes the new normals,
against the later ones; the smoother; the map's worker thread; the reader thread).

rko_lio (PyPI rko-lio 0.4.0) lives in its own venv, `.benchmarks-venv-rko/` (git-ignored), made
here when missing:  python3 -m venv .benchmarks-venv-rko && .benchmarks-venv-rko/bin/pip install rko-lio==0.4.0 rosbags

Target: throughput at least rko_lio's (ratio >= 1) with ATE within 10 % of the figure before the
speed work (README, odometry section).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
RKO_VENV = ROOT / ".benchmarks-venv-rko"


def ensure_rko() -> Path:
    exe = RKO_VENV / "bin" / "rko_lio"
    if not exe.exists():
        subprocess.run(["python3", "-m", "venv", str(RKO_VENV)], check=True)
        subprocess.run([str(RKO_VENV / "bin" / "pip"), "install", "-q", "rko-lio==0.4.0", "rosbags"], check=True)
    return exe


def timed_run(cmd: list[str], **kwargs) -> dict:
    """Run `cmd` to completion: wall_s, cpu_s (user + system of the process and what it waited
    for), rss_mb (its peak resident set), stdout."""
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, **kwargs)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise RuntimeError(f"{Path(cmd[0]).name} exited with {proc.returncode}")
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "rss_mb": usage.ru_maxrss / 1024, "stdout": out}


def run_ours(bag: Path, work: Path) -> tuple[dict, Path, dict]:
    exe = ROOT / ".venv" / "bin" / "orchard-odometry"
    run = timed_run([str(exe), str(bag), "-o", str(work / "ours"), "--json"])
    return run, work / "ours" / "trajectory.tum", json.loads(run["stdout"])


def run_ours_fixed(bag: Path, work: Path) -> dict:
    """Our command over the bag's first 0.3 s (two or three sweeps): what a run costs whatever the
    bag's length (interpreter, imports, numba's cache, opening the bag, the outputs, the exit)."""
    exe = ROOT / ".venv" / "bin" / "orchard-odometry"
    return timed_run([str(exe), str(bag), "-o", str(work / "ours-fixed"), "--json", "--end", "0.3"])


def run_kiss(bag: Path, work: Path) -> tuple[dict, Path]:
    config = work / "kiss.yaml"
    config.write_text("data:\n  deskew: true\n  max_range: 100.0\n  min_range: 0.5\n")
    exe = ROOT / ".venv" / "bin" / "kiss_icp_pipeline"
    run = timed_run([str(exe), "--topic", "/points", "--config", str(config), str(bag)],
                    env=dict(os.environ, kiss_icp_out_dir=str(work / "kiss")))
    return run, next((work / "kiss" / "latest").glob("*_poses_tum.txt"))


def run_rko(bag: Path, work: Path) -> tuple[dict, Path]:
    run = timed_run([str(ensure_rko()), str(bag), "--dataloader", "rosbag", "--base_frame", "base_link", "--imu", "/imu",
                     "--lidar", "/points", "--log", "--log_dir", str(work / "rko"), "--run_name", "orchard"], cwd=work)
    return run, next((work / "rko").rglob("*_tum.txt"))


# "module:function" or "module:Class.method": each call's CPU time (of its own thread) is summed.
PROFILED = (
    "slam.pipeline:run_odometry", "slam.pipeline:_stream", "slam.pipeline:ScanSync._release",
    "slam.lio:LioOdometry.step", "slam.lio:LioOdometry._usable_points", "slam.registration:ScanMatcher.insert_subset",
    "slam.lio_step:LioStep.run", "slam.lio_step:preintegrate", "slam.lio_step:knot_poses", "slam.lio_step:deskew",
    "slam.lio_step:LioStep._imu_rate_poses", "slam.registration:ScanMatcher.source_of",
    "slam.registration:ScanMatcher.register", "slam.registration:ScanMatcher._subsample",
    "slam.registration:ScanMatcher._gauss_newton", "slam.backend:Backend.add_scan",
    "slam.registration:ScanMatcher._update_map", "slam.map_index:MapIndex.add", "slam.map_index:MapIndex.publish",
    "slam.map_index:MapIndex.prune",
)


def profile_child(bag: Path, out: Path, report: Path) -> None:
    """Run `orchard-odometry bag -o out` in this process with PROFILED wrapped; write the figures
    (name -> [calls, CPU s], the first and later linearisations apart, and each thread's CPU) to `report`."""
    import importlib
    import threading

    figures: dict[str, list] = {}

    def wrapped(name, function):
        def run(*args, **kwargs):
            t0 = time.thread_time()
            try:
                return function(*args, **kwargs)
            finally:
                entry = figures.setdefault(name, [0, 0.0])
                entry[0] += 1
                entry[1] += time.thread_time() - t0
        return run

    for target in PROFILED:
        module_name, attribute = target.split(":")
        module = importlib.import_module(module_name)
        owner, _, name = attribute.rpartition(".")
        holder = getattr(module, owner) if owner else module
        setattr(holder, name, wrapped(target, getattr(holder, name)))
    from slam.map_index import MapIndex

    plane_system = MapIndex.plane_system

    def by_pass(self, body, T, max_dist_m, sigma, k, hint=None, clearance=None):
        first = clearance is not None and not clearance.filled
        name = "plane_system, first linearisation" if first else "plane_system, later linearisations"
        return wrapped(name, plane_system)(self, body, T, max_dist_m, sigma, k, hint, clearance)

    MapIndex.plane_system = by_pass
    threads = {}

    def finish(code):
        ticks = os.sysconf("SC_CLK_TCK")
        names = {t.native_id: t.name for t in threading.enumerate()}
        for tid in os.listdir("/proc/self/task"):
            fields = open(f"/proc/self/task/{tid}/stat").read().rsplit(")", 1)[1].split()
            threads[names.get(int(tid), tid)] = (int(fields[11]) + int(fields[12])) / ticks
        t = os.times()
        report.write_text(json.dumps({"functions": figures, "threads": threads, "process_s": t.user + t.system}))
        real_exit(code)

    real_exit = os._exit
    os._exit = finish  # the command skips the interpreter's teardown this way
    from slam.cli import odometry_main

    sys.argv = ["orchard-odometry", str(bag), "-o", str(out), "--json"]
    try:
        odometry_main()
    except SystemExit as exc:
        finish(exc.code or 0)


def print_profile(bag: Path, work: Path) -> None:
    report = work / "profile.json"
    subprocess.run([sys.executable, __file__, "--profile-child", str(bag), str(work / "ours-profiled"), str(report)],
                   check=True, stdout=subprocess.DEVNULL)
    figures = json.loads(report.read_text())
    alive = {name: s for name, s in figures["threads"].items() if s >= 0.005}
    ended = figures["process_s"] - sum(figures["threads"].values())
    print(f"  profiled run: process {figures['process_s']:.2f} s CPU; threads " +
          ", ".join(f"{name} {s:.2f}" for name, s in alive.items()) + f", ended before the end (the reader) {ended:.2f}; "
          "each named step's CPU in its own thread, what it calls included:")
    for name, (calls, cpu_s) in sorted(figures["functions"].items(), key=lambda kv: -kv[1][1]):
        print(f"  {cpu_s:7.3f} s {calls:6d} calls {cpu_s / calls * 1e3:8.3f} ms  {name}")


def main() -> None:
    if sys.argv[1:2] == ["--profile-child"]:
        profile_child(*(Path(a) for a in sys.argv[2:5]))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--folders", type=Path, nargs="+", default=None, help="simulated run folders instead of cached runs")
    parser.add_argument("--no-kiss", action="store_true", help="skip KISS-ICP (the slowest peer)")
    parser.add_argument("--profile", action="store_true", help="ours once more with the CPU of its steps and threads")
    args = parser.parse_args()

    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from peers_on_sim import read_plain_tum, score

    folders = args.folders or [cached_run("orchard-rows", args.duration, seed) for seed in args.seeds]
    rows = []
    for folder in folders:
        gt_base = read_tum(folder / "ground_truth.tum")
        gt_lidar = read_tum(folder / "ground_truth_lidar_link.tum")
        duration_s = (gt_base.stamps_ns[-1] - gt_base.stamps_ns[0]) / 1e9
        print(f"{folder.name}: {duration_s:.0f} s, {gt_base.length_m:.0f} m, load {os.getloadavg()[0]:.1f}", flush=True)
        runs: dict[str, list] = {"ours": [], "rko_lio": [], "KISS-ICP": []}
        stages, fixed = [], []
        with tempfile.TemporaryDirectory(prefix="odometry-speed-") as tmp:
            for i in range(args.repeats):
                work = Path(tmp) / str(i)
                work.mkdir()
                run, tum, summary = run_ours(folder / "bag", work)
                runs["ours"].append((run, score(read_tum(tum), gt_base)["ate_rmse_m"]))
                stages.append(summary.get("stage_cpu_s", {}))
                fixed.append(run_ours_fixed(folder / "bag", work)["cpu_s"])
                run, tum = run_rko(folder / "bag", work)
                runs["rko_lio"].append((run, score(read_plain_tum(tum), gt_base)["ate_rmse_m"]))
                if not args.no_kiss:
                    run, tum = run_kiss(folder / "bag", work)  # KISS-ICP stamps the sweep start, poses are mid-sweep
                    runs["KISS-ICP"].append((run, score(read_plain_tum(tum, 50_000_000), gt_lidar)["ate_rmse_m"]))
                print("  run " + str(i) + ": " + ", ".join(
                    f"{name} {r[-1][0]['wall_s']:.1f} s wall {r[-1][0]['cpu_s']:.1f} s CPU ATE {r[-1][1]:.3f} m"
                    for name, r in runs.items() if r), flush=True)
            if args.profile:
                print_profile(folder / "bag", Path(tmp))
        rows.append((folder.name, duration_s, {k: v for k, v in runs.items() if v}, stages, fixed))

    print(f"\n{'bag':34s} {'method':9s} {'wall s':>7s} {'CPU s':>6s} {'RSS MB':>7s} {'x real':>7s} {'ATE m':>7s} "
          f"{'wall x rko':>10s} {'CPU x rko':>9s}")
    for name, duration_s, runs, _, _ in rows:
        med = {m: {k: statistics.median(r[0][k] for r in rs) for k in ("wall_s", "cpu_s", "rss_mb")} for m, rs in runs.items()}
        rko = med["rko_lio"]
        for method, rs in runs.items():
            m = med[method]
            print(f"{name[:34]:34s} {method:9s} {m['wall_s']:7.1f} {m['cpu_s']:6.1f} {m['rss_mb']:7.0f} "
                  f"{duration_s / m['wall_s']:7.2f} {statistics.median(r[1] for r in rs):7.3f} "
                  f"{rko['wall_s'] / m['wall_s']:10.2f} {rko['cpu_s'] / m['cpu_s']:9.2f}")
    print("\nours, CPU seconds per stage (median over repeats; decode and stream run in the reader thread):")
    for name, _, runs, stages, fixed in rows:
        total = statistics.median(r[0]["cpu_s"] for r in runs["ours"])
        keys = list(stages[0])
        figures = {k: statistics.median(s.get(k, 0.0) for s in stages) for k in keys}
        start_up = total - sum(figures.values())
        print(f"  {name}: " + ", ".join(f"{k} {v:.2f}" for k, v in figures.items()) +
              f", start-up and the rest {start_up:.2f} (process {total:.2f}); "
              f"a run over the first 0.3 s alone (the fixed costs) {statistics.median(fixed):.2f}")
    print(f"(wall ratios depend on the load: average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end)")


if __name__ == "__main__":
    main()
