"""Our odometry against KISS-ICP and rko_lio on simulated orchard-rows bags, side by side.

For each seed (a different world and noise): `orchard-odometry` with and without wheel
odometry, KISS-ICP's own pipeline (LiDAR-only) and rko_lio (LiDAR-inertial, own venv), each as
the command a user would run, end to end (decoding included). ATE after SE(3) alignment against
the simulator's ground truth; throughput as x real time and as a ratio to KISS-ICP's wall time.
The peers are run as `benchmarks/peers_on_sim.py` runs them.

    .venv/bin/python benchmarks/odometry.py [--seeds 1 2 3] [--rows 6] [--row-length 60] [--no-peers]
        [--folders SIM_RUN ...] [--no-orchard] [--no-kitti] [--mounts | --no-mounts] [--mount-seeds 1 2 3 4 5]

Targets: ATE RMSE <= 0.10 m, <= half of KISS-ICP's and below rko_lio's; throughput >= 0.75x
KISS-ICP's and >= 5x real time.

Large motion between scans (`--no-orchard` for these alone): the shared KITTI frames (every
frame, every 3rd, every 5th: 0.8, 2.5 and 4.1 m apart), ours LiDAR-only against KISS-ICP 1.3.0's
own odometry (voxel 1.0 m, no deskew) on the same frames, and a simulated 4 m/s orchard drive
without IMU, every scan and every 5th from a moving start (`tests/test_large_motion.py`). End-point
drift in % of the distance; CPU time per scan (process time: the machine is shared) as median and
max / median (target: no scan above 3x the median; the progress lines name the scan of the max, its
CPU by the matcher's stages (the rest: coarse search, deskew, map copies), and count the scans above
3x) and as a ratio to KISS-ICP's. Targets: every 5th KITTI frame <= 2 % and <= KISS-ICP's; every
frame and every 3rd no worse than before (0.50 %, 0.43 %).

A LiDAR on its side (before the orchard worlds; `--mounts` for these alone, `--no-mounts` to
skip): 30 s orchard-rows bags of seeds `--mount-seeds` with the default mount and the LiDAR rolled
90 degrees (its rings vertical; `tests/test_sideways_mount.py`), `orchard-odometry` with the
default settings; ATE and its ratio to the default mount's on the same world. Target: within 2x.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests"))


def run_ours(bag: Path, gt: Path, work: Path, name: str, settings: dict) -> tuple[float, Path, dict]:
    import yaml

    config = work / f"{name}.yaml"
    config.write_text(yaml.safe_dump(settings))
    exe = ROOT / ".venv" / "bin" / "orchard-odometry"
    started = time.perf_counter()
    done = subprocess.run([str(exe), str(bag), "-o", str(work / name), "--config", str(config), "--json"],
                          capture_output=True, text=True)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}")
    return wall, work / name / "trajectory.tum", json.loads(done.stdout)


def _drift_pct(poses, reference) -> tuple[float, float]:
    """End-point drift (% of the reference's distance) and that distance (m); (N, 4, 4) each."""
    length_m = float(np.linalg.norm(np.diff(reference[:, :3, 3], axis=0), axis=1).sum())
    return 100.0 * float(np.linalg.norm(poses[-1, :3, 3] - reference[-1, :3, 3])) / length_m, length_m


def run_ours_on_scans(scans) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Our LiDAR-only odometry (defaults, the sensor as the body) over LidarScans: poses (N, 4, 4),
    CPU seconds per scan (N,) (a scan's map insert runs in the map's thread while the next scan is
    prepared, and is counted with it; the first scan's, the whole map, with the first scan) and each
    scan's CPU seconds by the matcher's stages (N dicts)."""
    from slam.config import OdometryConfig
    from slam.lio import LioOdometry
    from slam.stage_clock import StageClock

    odometry = LioOdometry(OdometryConfig(), np.eye(4))
    odometry.matcher.clock = clock = StageClock()
    poses, cpu, stages = [], [], []
    for scan in scans:
        before = dict(clock.cpu_s)
        t0 = time.process_time()
        poses.append(odometry.step(scan).T_world_base)
        if len(poses) == 1:
            # The first scan only fills the map, in the map's thread: counted with it, not with the
            # second scan, which would otherwise wait for it (the later inserts overlap the next scan)
            odometry.matcher._settle()
        cpu.append(time.process_time() - t0)
        stages.append({name: s - before.get(name, 0.0) for name, s in clock.cpu_s.items()})
    return np.asarray(poses), np.asarray(cpu), stages


def stage_split(total_s: float, stages: dict) -> str:
    """One scan's CPU by stage in ms; the rest (coarse search, deskew, map copies) is what the
    matcher's clock does not count."""
    parts = [f"{name} {1e3 * s:.0f}" for name, s in sorted(stages.items(), key=lambda kv: -kv[1]) if s >= 5e-4]
    return ", ".join(parts + [f"rest {1e3 * (total_s - sum(stages.values())):.0f} ms"])


def run_kiss_on_points(clouds, times=None) -> tuple[np.ndarray, np.ndarray]:
    """KISS-ICP 1.3.0's own odometry (voxel 1.0 m, max range 100 m; deskewed when `times` are
    given): poses (N, 4, 4) and CPU seconds per scan (N,)."""
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    config = KISSConfig()
    config.mapping.voxel_size, config.data.deskew, config.data.max_range = 1.0, times is not None, 100.0
    kiss = KissICP(config)
    poses, cpu = [], []
    for k, points in enumerate(clouds):
        stamps = times[k] if times is not None else np.zeros(len(points))
        t0 = time.process_time()
        kiss.register_frame(np.array(points, dtype=np.float64), stamps)
        cpu.append(time.process_time() - t0)
        poses.append(kiss.last_pose.copy())
    return np.asarray(poses), np.asarray(cpu)


def large_motion_rows() -> list[tuple]:
    """(case, method, drift %, distance m, scans, median CPU s, max/median, CPU vs KISS-ICP)."""
    from datasets.kitti import read_kitti_frames
    from tests.conftest import shared_data_dir

    rows = []

    def add(case, reference, ours, kiss):
        (p_ours, c_ours, stages), (p_kiss, c_kiss) = ours, kiss
        for name, poses, cpu in (("ours", p_ours, c_ours), ("KISS-ICP", p_kiss, c_kiss)):
            drift, length_m = _drift_pct(poses, reference)
            tail = cpu[1:]  # the first scan only fills the map
            peak = int(np.argmax(tail)) + 1
            rows.append((case, name, drift, length_m, len(poses), float(np.median(tail)),
                         float(tail.max() / np.median(tail)), float(cpu.sum() / c_kiss.sum())))
            split = f": {stage_split(cpu[peak], stages[peak])}" if name == "ours" else ""
            print(f"  {case}, {name}: {drift:.2f} % of {length_m:.1f} m, CPU/scan median {np.median(tail):.3f} s, "
                  f"max {tail.max() / np.median(tail):.1f}x median (scan {peak}, "
                  f"{np.count_nonzero(tail > 3 * np.median(tail))} above 3x{split})", flush=True)

    folder = shared_data_dir() / "kitti_frames"
    if folder.is_dir():
        frames = read_kitti_frames(folder)
        for every in (1, 3, 5):
            idx = list(range(0, len(frames), every))
            scans = [frames.scan(k) for k in idx]
            add(f"KITTI every {every}", frames.reference.poses[idx], run_ours_on_scans(scans),
                run_kiss_on_points([s.points for s in scans]))
    else:
        print(f"  KITTI frames not found at {folder}: skipped", flush=True)
    from datasets.bags import BagReader
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from datasets.transforms import invert
    from test_large_motion import FAST, START_S

    sim = cached_run("orchard-rows", 30.0, 3, **FAST)
    gt = read_tum(sim / "ground_truth.tum")
    with BagReader(sim / "bag") as reader:
        T_base_lidar = reader.static_transforms().lookup("base_link", "lidar_link")
        scans = [r for _, r in reader.records(["/points"]) if (r.stamp_ns - gt.stamps_ns[0]) * 1e-9 >= START_S]
    for every in (1, 5):
        chosen = scans[::every]
        idx = np.clip(np.searchsorted(gt.stamps_ns, [int(s.point_stamps_ns.max()) for s in chosen]), 0, len(gt) - 1)
        reference = invert(gt.poses[idx[0]] @ T_base_lidar) @ gt.poses[idx] @ T_base_lidar  # the LiDAR's track
        times = [(s.point_stamps_ns - s.point_stamps_ns.min()) / max(np.ptp(s.point_stamps_ns), 1) for s in chosen]
        add(f"sim 4 m/s every {every}", reference, run_ours_on_scans(chosen),
            run_kiss_on_points([s.points for s in chosen], [t.astype(np.float64) for t in times]))
    return rows


# (roll, pitch, yaw) of the LiDAR on the base: the default mount and one on its side
MOUNTS = {"default": (0.0, 0.0, 0.0), "rolled 90": (np.pi / 2, 0.0, 0.0)}


def mount_rows(seeds) -> list[tuple]:
    """(seed, mount, ATE m, ratio to the default mount's ATE) on 30 s orchard-rows bags."""
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from peers_on_sim import score

    rows = []
    for seed in seeds:
        ate_m = {}
        for mount, rpy in MOUNTS.items():
            folder = cached_run("orchard-rows", 30.0, seed, **({"mount": {"lidar_rpy_rad": list(rpy)}} if any(rpy) else {}))
            with tempfile.TemporaryDirectory(prefix="odometry-bench-") as tmp:
                _, tum, _ = run_ours(folder / "bag", folder / "ground_truth.tum", Path(tmp), "ours", {})
                ate_m[mount] = score(read_tum(tum), read_tum(folder / "ground_truth.tum"))["ate_rmse_m"]
            rows.append((seed, mount, ate_m[mount], ate_m[mount] / ate_m["default"]))
            print(f"  seed {seed}, {mount}: ATE {ate_m[mount]:.4f} m ({rows[-1][3]:.2f}x the default mount's)", flush=True)
    return rows


def print_mounts(seeds) -> None:
    print("a LiDAR on its side (30 s orchard-rows bags, ATE):", flush=True)
    rows = mount_rows(seeds)
    for mount in MOUNTS:
        mine = [r for r in rows if r[1] == mount]
        print(f"{mount:10s} ATE mean {np.mean([r[2] for r in mine]):.4f} m, "
              f"{np.mean([r[3] for r in mine]):.2f}x the default mount's (seeds {seeds})", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--rows", type=int, default=6)
    parser.add_argument("--row-length", type=float, default=60.0)
    parser.add_argument("--duration", type=float, default=None, help="seconds (default: the whole coverage)")
    parser.add_argument("--no-peers", action="store_true", help="only our runs")
    parser.add_argument("--folders", type=Path, nargs="+", default=None,
                        help="simulated run folders to use instead of generating them (one per seed)")
    parser.add_argument("--no-orchard", action="store_true", help="only the large-motion cases")
    parser.add_argument("--no-kitti", action="store_true", help="skip the large-motion cases")
    parser.add_argument("--mounts", action="store_true", help="only the LiDAR-on-its-side cases")
    parser.add_argument("--no-mounts", action="store_true", help="skip the LiDAR-on-its-side cases")
    parser.add_argument("--mount-seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    args = parser.parse_args()

    if args.mounts:
        print_mounts(args.mount_seeds)
        return

    if not args.no_kitti:
        print("large motion between scans (LiDAR-only, CPU time per scan):", flush=True)
        large = large_motion_rows()
        print(f"\n{'case':22s} {'method':9s} {'drift %':>8s} {'dist m':>7s} {'scans':>6s} {'CPU/scan s':>11s} "
              f"{'max/median':>11s} {'CPU x KISS':>11s}")
        for case, name, drift, length_m, n, median_s, peak, ratio in large:
            print(f"{case:22s} {name:9s} {drift:8.2f} {length_m:7.1f} {n:6d} {median_s:11.3f} {peak:11.1f} {ratio:11.2f}")
        if args.no_orchard:
            return

    if not args.no_mounts:
        print_mounts(args.mount_seeds)
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from peers_on_sim import read_plain_tum, run_kiss, run_rko, score

    table = []
    folders = args.folders or [None] * len(args.seeds)
    for seed, folder in zip(args.seeds, folders):
        if folder is None:
            folder = cached_run("orchard-rows", args.duration, seed, world={"rows": args.rows, "row_length_m": args.row_length})
        gt_base = read_tum(folder / "ground_truth.tum")
        gt_lidar = read_tum(folder / "ground_truth_lidar_link.tum")
        duration_s = (gt_base.stamps_ns[-1] - gt_base.stamps_ns[0]) / 1e9
        print(f"seed {seed}: {folder.name}, {duration_s:.0f} s, {gt_base.length_m:.0f} m, load {os.getloadavg()[0]:.1f}",
              flush=True)
        bag = folder / "bag"
        with tempfile.TemporaryDirectory(prefix="odometry-bench-") as tmp:
            work = Path(tmp)
            rows = {}
            for name, settings in (("ours", {}), ("ours, no wheels", {"use_wheel_odometry": False})):
                try:
                    wall, tum, summary = run_ours(bag, folder / "ground_truth.tum", work, name.replace(", ", "_").replace(" ", "_"), settings)
                except RuntimeError as exc:
                    print(f"  {name} failed: {exc}", flush=True)
                    continue
                rows[name] = (score(read_tum(tum), gt_base), wall, summary)
                print(f"  {name}: {rows[name][0]['ate_rmse_m']:.3f} m in {wall:.0f} s", flush=True)
            if not args.no_peers:
                _, wall, tum = run_kiss(bag, work, 0.1)
                # KISS-ICP writes the sweep start stamp; its pose is at mid-sweep.
                rows["KISS-ICP"] = (score(read_plain_tum(tum, 50_000_000), gt_lidar), wall, {})
                print(f"  KISS-ICP: {rows['KISS-ICP'][0]['ate_rmse_m']:.3f} m in {wall:.0f} s", flush=True)
                try:
                    wall, tum = run_rko(bag, work)
                    rows["rko_lio"] = (score(read_plain_tum(tum), gt_base), wall, {})
                    print(f"  rko_lio: {rows['rko_lio'][0]['ate_rmse_m']:.3f} m in {wall:.0f} s", flush=True)
                except (subprocess.CalledProcessError, StopIteration, OSError) as exc:
                    print(f"  rko_lio failed: {exc}", flush=True)
        table.append((seed, duration_s, gt_base.length_m, rows))

    print(f"\n{'seed':>4s} {'method':16s} {'ATE rmse m':>11s} {'ATE max m':>10s} {'RPE/10m m':>10s} {'wall s':>7s} "
          f"{'x real':>7s} {'x KISS':>7s} {'ATE/KISS':>9s}")
    for seed, duration_s, length_m, rows in table:
        kiss = rows.get("KISS-ICP")
        for name, (s, wall, _) in rows.items():
            speed = f"{kiss[1] / wall:7.2f}" if kiss else "      -"
            ratio = f"{s['ate_rmse_m'] / kiss[0]['ate_rmse_m']:9.3f}" if kiss else "        -"
            print(f"{seed:4d} {name:16s} {s['ate_rmse_m']:11.3f} {s['ate_max_m']:10.3f} {s['rpe10m_trans_m']:10.3f} "
                  f"{wall:7.1f} {duration_s / wall:7.2f} {speed} {ratio}")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end)")


if __name__ == "__main__":
    main()
