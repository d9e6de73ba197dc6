"""Our odometry against KISS-ICP and rko_lio on simulated orchard-rows bags, side by side.

For each seed (a different world and noise): `orchard-odometry` with and without wheel
odometry, KISS-ICP's own pipeline (LiDAR-only) and rko_lio (LiDAR-inertial, own venv), each as
the command a user would run, end to end (decoding included). ATE after SE(3) alignment against
the simulator's ground truth; throughput as x real time and as a ratio to KISS-ICP's wall time.
The peers are run as `benchmarks/peers_on_sim.py` runs them.

    .venv/bin/python benchmarks/odometry.py [--seeds 1 2 3] [--rows 6] [--row-length 60] [--no-peers]
        [--folders SIM_RUN ...]

Targets: ATE RMSE <= 0.10 m, <= half of KISS-ICP's and below rko_lio's; throughput >= 0.75x
KISS-ICP's and >= 5x real time.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--rows", type=int, default=6)
    parser.add_argument("--row-length", type=float, default=60.0)
    parser.add_argument("--duration", type=float, default=None, help="seconds (default: the whole coverage)")
    parser.add_argument("--no-peers", action="store_true", help="only our runs")
    parser.add_argument("--folders", type=Path, nargs="+", default=None,
                        help="simulated run folders to use instead of generating them (one per seed)")
    args = parser.parse_args()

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
