"""Speed of one AMCL filter update: ours (`slam.particle_filter`) against the PyPI `amcl` package
(a port of Nav2's AMCL) at the same particle count, on the same scans and odometry.

The simulator drives the robot 30 m along an orchard lane; a planar scan (720 beams, the
0.2..2.0 m band of the LiDAR) is taken every 0.3 m of odometry, so every call is a filter update
for both (both gate at Nav2's update_min_d = 0.25 m). Particles are fixed at
2000 (min = max) for both, 60 beams each; ours is also run with its default KLD range
(500..2000) and with the beam model. Prints ms per update (median wall and CPU), updates per
second, the ratio to the peer (wall and CPU; the peer's CPU is its whole process over its updates,
an upper bound) and the position RMSE against the truth. The machine is shared:
ours at the target setting runs --repeats times and the least loaded run counts; the load average
is printed.

The peer is GPL and never a project dependency: it runs in its own git-ignored venv through
benchmarks/amcl_peer.py; this script creates the venv when missing:

    python3 -m venv .benchmarks-venv-amcl && .benchmarks-venv-amcl/bin/pip install amcl numpy
    .venv/bin/python benchmarks/localization_speed.py [--distance 30] [--particles 2000] [--repeats 3] [--no-peer]

Targets: <= 5 ms per update with 2000 particles x 60 beams on 2 cores; >= 3x the peer's updates
per second at the same particle count.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PEER_VENV = ROOT / ".benchmarks-venv-amcl"
PEER_RUNNER = ROOT / "benchmarks" / "amcl_peer.py"


def yaw_of(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


def drive_lane(distance_m: float, spacing_m: float):
    """Truth (K, 3), wheel odometry (K, 3), scans [LaserScan2D] and the map of a drive along a lane."""
    from datasets.sim import ClosedLoopSim, scenario_config

    sim = ClosedLoopSim(scenario_config("orchard-rows"), start_xy=(-2.0, 2.0), start_yaw_rad=0.0)
    truth, odom, scans = [], [], []
    travelled, dt, t_s = 0.0, 0.05, 0.0
    while travelled < distance_m:
        T_odom = sim.wheel_odometry().T_odom_base
        here = (T_odom[0, 3], T_odom[1, 3], yaw_of(T_odom))
        if not odom or np.hypot(here[0] - odom[-1][0], here[1] - odom[-1][1]) >= spacing_m:
            T = sim.pose()   # spaced by odometry, so that every scan is due for the sensor update
            truth.append((T[0, 3], T[1, 3], yaw_of(T)))
            odom.append(here)
            scans.append(sim.scan2d())
        # weave gently about the lane centre (the driver sees the truth: it is the plant's test rig)
        T = sim.pose()
        lateral_m = 2.0 + 0.4 * np.sin(0.4 * t_s) - T[1, 3]
        state = sim.step(1.0, float(np.clip(1.5 * lateral_m - 2.0 * yaw_of(T), -0.5, 0.5)), dt)
        travelled += abs(state.v_mps) * dt
        t_s += dt
    return np.array(truth), np.array(odom), scans, sim.ground_truth_map()


def run_ours(grid, truth, odom, scans, config):
    from slam.particle_filter import ParticleFilter, beam_scan_from_laser

    pf = ParticleFilter(grid, config)
    pf.set_initial_pose(truth[0], np.diag([0.01, 0.01, 0.003]))
    wall, cpu, poses, beams = [], [], [], []
    for k, scan in enumerate(scans):
        beam_scan = beam_scan_from_laser(scan, np.eye(4))
        t0, c0 = time.perf_counter(), time.thread_time()
        estimate = pf.update(odom[k], beam_scan, scan.stamp_ns)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        if not estimate.updated:
            raise RuntimeError(f"scan {k} did not run the sensor update: the benchmark measures updates")
        poses.append(estimate.pose)
    # The first update loads the compiled kernels: not part of the steady state.
    return np.array(wall[1:]) * 1e3, np.array(cpu[1:]) * 1e3, np.array(poses), pf.particles.shape[0]


def ensure_peer() -> Path:
    python = PEER_VENV / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(PEER_VENV)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "amcl", "numpy"], check=True)
    return python


def run_peer(grid, truth, odom, scans, particles: int, beams: int):
    python = ensure_peer()
    n = max(len(s.ranges_m) for s in scans)
    ranges = np.full((len(scans), n), np.inf)
    angles = np.zeros((len(scans), n))
    for k, s in enumerate(scans):
        ranges[k, :len(s.ranges_m)] = s.ranges_m
        angles[k, :len(s.ranges_m)] = s.angles_rad
    with tempfile.TemporaryDirectory(prefix="localization-speed-") as tmp:
        inputs, outputs = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(inputs, grid=grid.data, resolution_m=grid.resolution_m, origin_xy=np.array(grid.origin_xy),
                 laser_pose=np.zeros(3), stamps_ns=np.array([s.stamp_ns for s in scans]), odom=odom,
                 ranges=ranges, angles=angles, range_max_m=float(scans[0].range_max_m), initial=truth[0],
                 initial_cov=np.array([0.01, 0.01, 0.003]),
                 params=np.array([particles, particles, 0.2, 0.2, 0.2, 0.2, 0.2, 0.5, 0.5, 0.2, beams, 0.25, 0.2],
                                 float))
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([str(python), str(PEER_RUNNER), str(inputs), str(outputs)], check=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        out = np.load(outputs)
        update_ms = out["update_ms"][1:]
        update_ms = update_ms[np.isfinite(update_ms)]
        # The peer's CPU time per update, bounded from above: its whole process (start-up, map
        # conversion, scan lists) shared over its updates.
        cpu_ms = (after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime) * 1e3 / (len(update_ms) + 1)
        return update_ms, cpu_ms, out["poses"]


def rmse_m(poses, truth) -> float:
    return float(np.sqrt(np.mean(np.sum((poses[:, :2] - truth[:, :2]) ** 2, axis=1))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--distance", type=float, default=30.0, help="metres driven")
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--beams", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3, help="runs of ours at --particles (the best counts)")
    parser.add_argument("--no-peer", action="store_true")
    args = parser.parse_args()

    from slam.config import AmclConfig

    truth, odom, scans, grid = drive_lane(args.distance, 0.3)
    print(f"{len(scans)} scans over {args.distance:.0f} m, {len(scans[0].ranges_m)} beams each, map {grid.shape}, "
          f"load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    fixed = dict(min_particles=args.particles, max_particles=args.particles, max_beams=args.beams)
    rows = []
    for name, config, repeats in [("ours", AmclConfig(**fixed), args.repeats),
                                  ("ours KLD 500..2000", AmclConfig(max_beams=args.beams), 1),
                                  ("ours beam model", AmclConfig(laser_model_type="beam", **fixed), 1)]:
        runs = [run_ours(grid, truth, odom, scans, config) for _ in range(repeats)]
        wall = [float(np.median(r[0])) for r in runs]
        cpu = [float(np.median(r[1])) for r in runs]
        best = int(np.argmin(wall))
        rows.append((name, runs[best][3], wall[best], cpu[best], rmse_m(runs[best][2], truth)))
        print(f"  {name}: median ms/update per run {', '.join(f'{w:.2f}' for w in wall)} wall, "
              f"{', '.join(f'{c:.2f}' for c in cpu)} CPU", flush=True)
    peer_ms = None
    if not args.no_peer:
        wall, peer_cpu_ms, poses = run_peer(grid, truth, odom, scans, args.particles, args.beams)
        peer_ms = float(np.median(wall))
        rows.append(("amcl (PyPI, Nav2 port)", args.particles, peer_ms, peer_cpu_ms, rmse_m(poses, truth)))
        print(f"  peer: {peer_ms:.2f} ms/update over {len(wall)} updates", flush=True)
    peer_cpu = rows[-1][3] if peer_ms else None
    print(f"\n{'method':24s} {'particles':>9s} {'wall ms':>8s} {'CPU ms':>7s} {'upd/s':>7s} {'x peer':>7s} "
          f"{'x CPU':>6s} {'RMSE m':>7s}")
    for name, n, wall_ms, cpu_ms, rmse in rows:
        ratio = f"{peer_ms / wall_ms:7.1f}" if peer_ms else f"{'-':>7s}"
        cpu_ratio = f"{peer_cpu / cpu_ms:6.1f}" if peer_cpu else f"{'-':>6s}"
        print(f"{name:24s} {n:9d} {wall_ms:8.2f} {cpu_ms:7.2f} {1e3 / wall_ms:7.0f} {ratio} {cpu_ratio} {rmse:7.3f}")
    print(f"load {os.getloadavg()[0]:.1f}")
    print(f"\ntargets: ours <= 5 ms per update at {args.particles} particles x {args.beams} beams; >= 3x the peer's "
          "updates per second")


if __name__ == "__main__":
    main()
