"""Throughput of `orchard-odometry` against KISS-ICP's pipeline on one simulated orchard-rows bag.

Both run as the command a user would run, end to end (start-up and decoding included), one after
the other, `--repeats` times each (the median counts). Prints per-scan step time, x real time,
the ratio to KISS-ICP's wall time and both ATEs.

    .venv/bin/python benchmarks/odometry_speed.py [--duration 60] [--seed 1] [--repeats 2] [--folder SIM_RUN]

Targets: >= 5x real time and >= 0.75x KISS-ICP's throughput.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--folder", type=Path, default=None, help="simulated run folder instead of the cached run")
    args = parser.parse_args()

    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from odometry import run_ours
    from peers_on_sim import read_plain_tum, run_kiss, score

    folder = args.folder or cached_run("orchard-rows", args.duration, args.seed)
    gt_base = read_tum(folder / "ground_truth.tum")
    gt_lidar = read_tum(folder / "ground_truth_lidar_link.tum")
    duration_s = (gt_base.stamps_ns[-1] - gt_base.stamps_ns[0]) / 1e9
    print(f"{folder.name}: {duration_s:.0f} s, {gt_base.length_m:.0f} m, load {os.getloadavg()[0]:.1f}", flush=True)
    ours, kiss = [], []
    with tempfile.TemporaryDirectory(prefix="odometry-speed-") as tmp:
        for i in range(args.repeats):
            work = Path(tmp) / str(i)
            work.mkdir()
            wall, tum, summary = run_ours(folder / "bag", folder / "ground_truth.tum", work, "ours", {})
            ours.append((wall, summary["step_ms_mean"], score(read_tum(tum), gt_base)["ate_rmse_m"]))
            _, wall_k, tum_k = run_kiss(folder / "bag", work, 0.1)
            kiss.append((wall_k, score(read_plain_tum(tum_k, 50_000_000), gt_lidar)["ate_rmse_m"]))
            print(f"  run {i}: ours {wall:.1f} s ({summary['step_ms_mean']:.1f} ms/scan, ATE {ours[-1][2]:.3f} m), "
                  f"KISS-ICP {wall_k:.1f} s (ATE {kiss[-1][1]:.3f} m)", flush=True)
    wall = statistics.median(w for w, _, _ in ours)
    wall_k = statistics.median(w for w, _ in kiss)
    print(f"\n{'method':10s} {'wall s':>7s} {'ms/scan':>8s} {'x real':>7s} {'x KISS':>7s} {'ATE m':>7s}")
    print(f"{'ours':10s} {wall:7.1f} {statistics.median(m for _, m, _ in ours):8.1f} {duration_s / wall:7.2f} "
          f"{wall_k / wall:7.2f} {ours[0][2]:7.3f}")
    print(f"{'KISS-ICP':10s} {wall_k:7.1f} {'-':>8s} {duration_s / wall_k:7.2f} {1.0:7.2f} {kiss[0][1]:7.3f}")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end)")


if __name__ == "__main__":
    main()
