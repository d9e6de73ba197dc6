"""Live localisation over Zenoh: latency, backlog, accuracy against the offline command, shutdown.

Targets (issue 10): scan arrival -> amcl_pose median <= 15 ms and p99 <= 40 ms with 2000
particles on 2 cores; a 10 Hz LiDAR replayed at 3x processed without a growing backlog; RMSE at
2x equal to offline within 0.01 m; SIGTERM ends the process within 2 s with its results.

For each rate, `orchard-localize --live` runs as its own process (min = max = 2000 particles),
`orchard-replay` feeds it the simulated bag, and SIGTERM ends it. The peer is `orchard-localize`
offline on the same bag with the same settings; printed: latency percentiles, scans processed /
dropped (and why), RMSE live / offline and their difference, the latency of the first and last
third of the run (a growing backlog shows as a rising latency), the shutdown time; and, split by
the scans the filter updated on and those posed from the odometry alone, latency and CPU time, and
what else a scan's time on the processing thread went to: waiting for a core (the machine's other
processes, or this one's other threads) and being blocked (the interpreter lock, a lock).

    .venv/bin/python benchmarks/live_latency.py [--duration 30] [--rates 1 2 3] [--source points|scan]
    .venv/bin/python benchmarks/live_latency.py --stages 10   # in-process: the slowest scans, stage by stage
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

START = "-3.0,2.0,0.0"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def offline(folder: Path, config: Path, source: str, out: Path) -> dict:
    from datasets.config import load_config
    from slam.config import LocalizeConfig
    from slam.localize_pipeline import run_localization

    cfg = load_config(LocalizeConfig, config)
    return run_localization(folder / "ground_truth_map.yaml", folder / "bag", out, cfg, initial_pose=START,
                            ground_truth=folder / "ground_truth.tum", scan_topic="/scan" if source == "scan" else None)


def live(folder: Path, config: Path, source: str, rate: float, out: Path) -> dict:
    port = free_port()
    topic = "/scan" if source == "scan" else "/points"
    localize = [sys.executable, "-c", "from slam.cli import localize_main; localize_main()", "--map",
                str(folder / "ground_truth_map.yaml"), "--live", "--listen", f"tcp/127.0.0.1:{port}", "-o", str(out),
                "--initial-pose", START, "--ground-truth", str(folder / "ground_truth.tum"), "--config", str(config),
                "--json"] + (["--scan-topic", "scan"] if source == "scan" else [])
    proc = subprocess.Popen(localize, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    replay = subprocess.run([sys.executable, "-c", "from datasets.cli import replay_main; replay_main()",
                             str(folder / "bag"), "--rate", str(rate), "--connect", f"tcp/127.0.0.1:{port}", "--wait", "60",
                             "--topics", topic, *(["--topics", "/imu"] if source != "scan" else []),   # the IMU levels sweeps
                             "--topics", "/odom", "--topics", "/tf_static", "--json"],
                            capture_output=True, text=True)
    time.sleep(0.5)
    signalled = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    stop_s = time.perf_counter() - signalled
    if proc.returncode != 0 or replay.returncode != 0:
        raise SystemExit(f"live run failed: {stderr[-2000:]} {replay.stderr[-2000:]}")
    summary = json.loads(stdout)
    summary["stop_s"] = stop_s
    summary["replay"] = json.loads(replay.stdout)
    return summary


STAGES = (("slam.localize_inputs", None, "deskewed_base_points", "deskew"), ("mapping.scan_slice", None, "slice_sweep", "slice"),
          ("slam.amcl_motion", None, "sample_motion", "motion"), ("slam.sensor_model", "LikelihoodField", "beam_sums", "likelihood"),
          ("slam.particle_filter", None, "best_cluster", "clustering"), ("slam.amcl_estimate", "EstimateTracker", "refine", "refinement"),
          ("slam.particle_filter", "ParticleFilter", "_resample", "resampling"),
          ("slam.amcl_resampling", "Resampler", "recovery_poses", "recovery"),
          ("slam.particle_filter", "ParticleFilter", "update", "update (all)"),
          ("slam.live_publish", "LivePublisher", "pose", "publish"), ("slam.live_publish", "LivePublisher", "tf", "publish"),
          ("slam.localize_outputs", "LocalizationRun", "add", "rows"),
          ("slam.live_odometry", "OdometryWindow", "track", "odometry window"),
          ("slam.live_levelling", "LiveLevelling", "rotation_at", "levelling"),
          ("slam.odometry_history", "OdometryHistory", "poses_at", "interpolation (all)"))


def stages(folder: Path, particles: int, slowest: int) -> None:
    """The live localiser in this process, fed the bag's PointCloud2, IMU and odometry as the transport
    would (decoded records, one scan processed as it comes), each stage under a CPU clock (thread
    time; the filter update includes its own parts but the resampling, which follows the pose's
    publication) and the garbage collector's passes timed: the slowest scans, stage by stage."""
    import dataclasses
    import gc
    import importlib
    from collections import defaultdict

    import numpy as np

    from datasets.bags import BagReader
    from datasets.live_buffer import RateLimitedLog, TopicStats
    from datasets.live_codec import decode, encode, message_to_record
    from datasets.live_config import LiveConfig
    from datasets.live_heap import settle_heap
    from slam.config import LocalizeConfig
    from slam.live_localize import LiveLocalizeConfig, LiveLocalizer
    from slam.localize_pipeline import load_localization_map, parse_initial_pose

    spent: dict = defaultdict(float)

    def clocked(function, label):
        def timed(*args, **kwargs):
            t0 = time.thread_time_ns()
            try:
                return function(*args, **kwargs)
            finally:
                spent[label] += (time.thread_time_ns() - t0) * 1e-6
        return timed

    for module, owner, name, label in STAGES:
        target = importlib.import_module(module)
        target = getattr(target, owner) if owner else target
        setattr(target, name, clocked(getattr(target, name), label))
    gc_start = [0]

    def on_gc(phase, info):
        if phase == "start":
            gc_start[0] = time.thread_time_ns()
        else:
            spent[f"gc{info['generation']}"] += (time.thread_time_ns() - gc_start[0]) * 1e-6
    gc.callbacks.append(on_gc)

    class Publisher:   # serialises as the transport would, sends nowhere
        def __init__(self, msgtype):
            self.msgtype, self.sent = msgtype, 0

        def put(self, message):
            self.put_bytes(encode(self.msgtype, message))

        def put_bytes(self, payload):
            self.sent += 1

    class Session:
        def __init__(self):
            self.cfg, self.stats, self.sinks, self.problems = LiveConfig(), {}, {}, RateLimitedLog()

        def subscribe(self, topic, msgtype, sink, convert=None):
            self.sinks["/" + topic] = (sink, msgtype)
            return self.stats.setdefault(topic, TopicStats(topic))

        def publisher(self, topic, msgtype, drop_when_congested=True):
            return Publisher(msgtype)

    session = Session()
    localize = LocalizeConfig()   # orchard-localize's filter settings (update every 0.1 m / 0.1 rad)
    localize = dataclasses.replace(localize, amcl=dataclasses.replace(localize.amcl, min_particles=particles,
                                                                      max_particles=particles))
    node = LiveLocalizer(load_localization_map(folder / "ground_truth_map.yaml"), session,
                         LiveLocalizeConfig(localize=localize, scan_source="points"), parse_initial_pose(START))
    settle_heap()   # as orchard-localize --live does after its warm-up
    rows, decoding = [], defaultdict(list)
    with BagReader(folder / "bag") as reader:
        for topic, _, payload in reader.raw_messages(["/points", "/imu", "/odom", "/tf_static"]):
            sink, msgtype = session.sinks[topic]
            t0 = time.thread_time_ns()
            record = message_to_record(msgtype, decode(msgtype, payload))
            decoding[topic].append((time.thread_time_ns() - t0) * 1e-6)
            sink(record, time.monotonic_ns())
            if topic == "/points":
                spent.clear()
                t0 = time.thread_time_ns()
                node.spin_once(0.0)
                rows.append(((time.thread_time_ns() - t0) * 1e-6, dict(spent)))
    cpu = np.array([r[0] for r in rows])
    # The scans the filter updated on (moved update_min_d / update_min_a) were sliced; the others
    # cost a few ms: a median over all scans mixes the two kinds.
    updated = np.array(["slice" in r[1] for r in rows])
    print(f"in-process, {len(rows)} sweeps, {particles} particles: CPU per scan p50 {np.median(cpu):.1f} ms, "
          f"p98 {np.percentile(cpu, 98):.1f}, p99 {np.percentile(cpu, 99):.1f}, max {cpu.max():.1f}; "
          f"sliced and updated ({updated.sum()}) p50 {np.median(cpu[updated]):.1f} ms, "
          f"others p50 {np.median(cpu[~updated]):.1f} ms")
    for kind, mask in (("sliced", updated), ("others", ~updated)):
        means = defaultdict(float)
        for r in np.flatnonzero(mask):
            for k, v in rows[r][1].items():
                means[k] += v / mask.sum()
        ranked = sorted(means.items(), key=lambda kv: -kv[1])
        print(f"  {kind}, mean CPU by stage: " + ", ".join(f"{k} {v:.2f}" for k, v in ranked if v >= 0.05))
    print("  decoding on the transport thread (payload -> record), CPU p50: " +
          ", ".join(f"{topic} {np.median(v):.2f} ms ({len(v)})" for topic, v in decoding.items()))
    print(f"  the {slowest} slowest:")
    for i in np.argsort(cpu)[::-1][:slowest]:
        parts = sorted(rows[i][1].items(), key=lambda kv: -kv[1])
        print(f"  scan {i:4d} {cpu[i]:6.1f} ms: " + ", ".join(f"{k} {v:.1f}" for k, v in parts if v >= 0.3))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rates", type=float, nargs="+", default=[1.0, 2.0, 3.0])
    parser.add_argument("--source", choices=("points", "scan"), default="points")
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--stages", type=int, metavar="N", default=0,
                        help="instead: the localiser in this process, the N slowest scans stage by stage (PointCloud2)")
    args = parser.parse_args()

    from datasets.sim import cached_run

    folder = cached_run("orchard-rows", args.duration, args.seed)
    if args.stages:
        stages(folder, args.particles, args.stages)
        return
    work = Path(tempfile.mkdtemp(prefix="live-latency-"))
    config = work / "config.yaml"
    config.write_text(yaml.safe_dump({"amcl": {"min_particles": args.particles, "max_particles": args.particles}}))
    peer = offline(folder, config, args.source, work / "offline")
    import os

    print(f"bag {folder.name}: {args.duration:g} s, {args.source}, {args.particles} particles; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"offline peer: RMSE {peer['position_rmse_m']:.4f} m, {peer['scans']} scans, "
          f"filter {peer['step_ms_mean']:.1f} ms/scan mean")
    header = (f"{'rate':>5} {'p50 ms':>7} {'p90 ms':>7} {'p99 ms':>7} {'max ms':>7} {'processed':>9} {'dropped':>8} "
              f"{'RMSE m':>7} {'d RMSE':>7} {'p50 1st/3rd ms':>15} {'stop s':>6}  drops")
    print(header)
    for rate in args.rates:
        out = work / f"live-{rate:g}x"
        s = live(folder, config, args.source, rate, out)
        topic = "scan" if args.source == "scan" else "points"
        m = s["messages"][topic]
        lat = s["latency_ms"]
        thirds = lat["p50_first_last_third"]
        print(f"{rate:>5g} {lat['p50']:>7.1f} {lat['p90']:>7.1f} {lat['p99']:>7.1f} {lat['max']:>7.1f} "
              f"{m['processed']:>9} {m['dropped_total']:>8} {s['position_rmse_m']:>7.4f} "
              f"{s['position_rmse_m'] - peer['position_rmse_m']:>+7.4f} {thirds[0]:>7.1f}/{thirds[1]:<7.1f} "
              f"{s['stop_s']:>6.2f}  {m['dropped']}")
        cpu = s["scan_cpu_ms"]
        print(f"{'':>5} load {os.getloadavg()[0]:.1f}; CPU per scan (load-independent): p50 {cpu['p50']:.1f} ms, p99 {cpu['p99']:.1f} ms; "
              f"slice {s.get('slice_ms_mean', 0.0):.1f} ms mean; filter update {s.get('update_ms_mean') or 0.0:.1f} ms mean (wall)")
        for kind, parts in s.get("by_update", {}).items():
            lat, cpu = parts["latency_ms"], parts["cpu_ms"]
            if lat and cpu:
                print(f"{'':>5} {kind} ({lat['count']}): latency p50 {lat['p50']:.1f} p99 {lat['p99']:.1f} ms, "
                      f"CPU p50 {cpu['p50']:.1f} p99 {cpu['p99']:.1f} ms")
        if "scan_wait_ms" in s:
            wait, blocked = s["scan_wait_ms"], s["scan_blocked_ms"]
            print(f"{'':>5} per scan on the processing thread, besides its CPU: waiting for a core "
                  f"p50 {wait['p50']:.1f} p99 {wait['p99']:.1f} ms, blocked (interpreter lock, locks) "
                  f"p50 {blocked['p50']:.1f} p99 {blocked['p99']:.1f} ms")
        if "scan_queued_ms" in s:
            queued = s["scan_queued_ms"]
            print(f"{'':>5} arrival -> start of processing (decoding, hand-over, wake-up): "
                  f"p50 {queued['p50']:.1f} p99 {queued['p99']:.1f} ms")
    print(f"targets: p50 <= 15 ms, p99 <= 40 ms; |d RMSE| <= 0.01 m at 2x; no growing backlog at 3x; stop <= 2 s")
    print(f"results in {work}")


if __name__ == "__main__":
    main()
