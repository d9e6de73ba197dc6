"""The peers users already run, on a simulated orchard-rows bag: ATE against the ground truth and
run time. These are the first figures our odometry must beat.

- KISS-ICP (the `kiss_icp` package in this venv): its own `kiss_icp_pipeline` command on the bag,
  deskewing with the per-point times. Poses are of the LiDAR at mid-sweep (KISS-ICP deskews to
  the normalised time 0.5), compared with ground_truth_lidar_link.tum.
- rko_lio (PyPI `rko_lio`, in its own venv ~/.cache/orchard-slam/venvs/rko_lio, created here when
  missing: it pins an older typer): its `rko_lio` command with the bag's /tf_static, estimating
  base_link, compared with ground_truth.tum.

    .venv/bin/python benchmarks/peers_on_sim.py [--duration S] [--seed 1]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path(os.environ.get("ORCHARD_CACHE", Path.home() / ".cache" / "orchard-slam"))
RKO_VENV = CACHE / "venvs" / "rko_lio"


def ensure_rko_venv() -> Path:
    exe = RKO_VENV / "bin" / "rko_lio"
    if not exe.exists():
        subprocess.run([sys.executable, "-m", "venv", str(RKO_VENV)], check=True)
        subprocess.run([str(RKO_VENV / "bin" / "pip"), "install", "-q", "rko_lio", "rosbags"], check=True)
    return exe


def read_plain_tum(path: Path, shift_ns: int = 0):
    """A TUM file without a frame line (as the peers write it) -> Trajectory, stamps shifted."""
    from datasets.records import Trajectory
    from datasets.transforms import from_xyz_quat_xyzw

    rows = np.loadtxt(path, ndmin=2)
    stamps = np.round(rows[:, 0] * 1e9).astype(np.int64) + shift_ns
    return Trajectory(stamps, from_xyz_quat_xyzw(rows[:, 1:4], rows[:, 4:8]), "odom")


def score(est, ref) -> dict:
    from datasets.metrics import ate, rpe

    out = ate(est, ref, align="se3", max_dt_ns=20_000_000)
    drift = rpe(est, ref, delta=10.0, unit="m")
    return {"ate_rmse_m": out["rmse_m"], "ate_max_m": out["max_m"], "rot_rmse_deg": out["rot_rmse_deg"],
            "rpe10m_trans_m": drift["trans_rmse_m"], "n": out["n"]}


def run_kiss(bag: Path, work: Path, lidar_period_s: float) -> tuple[dict, float, Path]:
    config = work / "kiss.yaml"
    config.write_text("data:\n  deskew: true\n  max_range: 100.0\n  min_range: 0.5\n")
    env = dict(os.environ, kiss_icp_out_dir=str(work / "kiss"))
    exe = Path(sys.executable).parent / "kiss_icp_pipeline"
    started = time.perf_counter()
    subprocess.run([str(exe), "--topic", "/points", "--config", str(config), str(bag)], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    tum = next((work / "kiss" / "latest").glob("*_poses_tum.txt"))
    return {}, wall, tum


def run_rko(bag: Path, work: Path) -> tuple[float, Path]:
    exe = ensure_rko_venv()
    started = time.perf_counter()
    subprocess.run([str(exe), str(bag), "--dataloader", "rosbag", "--base_frame", "base_link", "--imu", "/imu",
                    "--lidar", "/points", "--log", "--log_dir", str(work / "rko"), "--run_name", "orchard"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=work)
    wall = time.perf_counter() - started
    tum = next((work / "rko").rglob("*_tum.txt"))
    return wall, tum


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="seconds (default: the whole coverage)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum

    started = time.perf_counter()
    folder = cached_run("orchard-rows", args.duration, args.seed)
    print(f"orchard-rows seed {args.seed}: {folder} (ready in {time.perf_counter() - started:.1f} s)")
    gt_base = read_tum(folder / "ground_truth.tum")
    gt_lidar = read_tum(folder / "ground_truth_lidar_link.tum")
    duration_s = (gt_base.stamps_ns[-1] - gt_base.stamps_ns[0]) / 1e9
    print(f"  {duration_s:.1f} s, path {gt_base.length_m:.1f} m")
    bag = folder / "bag"
    results = {}
    with tempfile.TemporaryDirectory(prefix="peers-") as tmp:
        work = Path(tmp)
        _, wall, tum = run_kiss(bag, work, 0.1)
        # KISS-ICP writes the scan's log time (sweep start); its pose is at mid-sweep.
        results["KISS-ICP"] = (score(read_plain_tum(tum, 50_000_000), gt_lidar), wall)
        wall, tum = run_rko(bag, work)
        results["rko_lio"] = (score(read_plain_tum(tum), gt_base), wall)
    print(f"  {'peer':10s} {'ATE rmse (m)':>13s} {'ATE max (m)':>12s} {'rot rmse (deg)':>15s} {'RPE/10 m (m)':>13s} "
          f"{'run (s)':>8s} {'x real time':>12s}")
    for name, (s, wall) in results.items():
        print(f"  {name:10s} {s['ate_rmse_m']:13.3f} {s['ate_max_m']:12.3f} {s['rot_rmse_deg']:15.2f} "
              f"{s['rpe10m_trans_m']:13.3f} {wall:8.1f} {duration_s / wall:12.2f}")


if __name__ == "__main__":
    main()
