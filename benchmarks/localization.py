"""AMCL localisation on recorded data: ours (`orchard-localize`'s library call) against the PyPI
`amcl` package (a port of Nav2's AMCL), fed the same scans and odometry, in the same script.

Targets (issue 18):
- simulated orchard bags (16-beam LiDAR sliced, wheel odometry with scale error), >= 3 worlds,
  initial pose 0.3 m / 5 deg off: position RMSE <= 0.05 m, yaw RMSE <= 1 deg, max <= 0.25 m, and
  at most half the peer's RMSE;
- global localisation (no initial pose): within 0.25 m to stay within 30 s of driving, RMSE
  <= 0.08 m afterwards; how often it converges to the wrong row over 10 seeds;
- kidnapped robot: a >= 20 m span cut out of a bag, odometry continuous across the cut: back
  within 0.25 m within 20 s;
- real logs (Intel, FR079): map from the corrected poses (`orchard-map LOG --poses CORRECTED`),
  the raw log localised (scans + odometry): RMSE <= 0.05 m against the corrected poses with an
  initial pose, and global localisation converges.

Maps: for the simulated bags the simulator's ground-truth map (frame "map", as the ground truth);
for the real logs the `orchard-map` of the log with its corrected poses (frame "map").
The peer runs in its own environment (GPL, never a dependency of the project):

    python3 -m venv .benchmarks-venv-amcl && .benchmarks-venv-amcl/bin/pip install amcl numpy
    .venv/bin/python benchmarks/localization.py [--parts tracking global kidnap real] [--seeds 0 1 2] [--no-peer]

Global localisation on the real logs runs over --real-global-seeds filter seeds (look-alike
corridors make it depend on where the first random particles fall).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
PEER_PYTHON = ROOT / ".benchmarks-venv-amcl" / "bin" / "python"
DATA = ROOT.parent / "shared" / "data"
ROW_SPACING_M = 4.0
PEER_ENABLED = True


# --- inputs ---------------------------------------------------------------------------------
def sim_folder(seed: int, duration_s: float | None):
    from datasets.sim import cached_run

    return cached_run("orchard-rows", duration_s, seed)


def offset_start(folder: Path) -> np.ndarray:
    """The true start of a simulated run, 0.3 m and 5 deg off."""
    world = yaml.safe_load((folder / "world.yaml").read_text())
    x, y = world["start"]["xy_m"]
    off = 0.3 / np.sqrt(2.0)
    return np.array([x + off, y - off, world["start"]["yaw_rad"] + np.radians(5.0)])


class ListedRecording:
    """Observations held in memory (what a Recording yields), so that several runs share one pass."""

    def __init__(self, observations, path, description, carmen_log=None, odometry=None):
        self._observations = list(observations)
        self.path = path
        self.description = description
        self.odometry = odometry   # the odometry track (its span_ns checks a reference's clock)
        self.skipped = {}
        self.carmen_log = carmen_log
        self.scan_count = len(self._observations)

    def observations(self, progress=None):
        return iter(self._observations)


def read_once(source: Path, cfg=None, start_s=None, end_s=None) -> ListedRecording:
    """The observations of SOURCE read once, sliced with cfg's settings (levelling included)."""
    from slam.localize_inputs import open_recording

    recording = open_recording(source, "wheel", config=cfg, start_s=start_s, end_s=end_s)
    listed = ListedRecording(recording.observations(), recording.path, recording.description, recording.carmen_log,
                             recording.odometry)
    listed.skipped = dict(recording.skipped)
    return listed


# --- the peer -------------------------------------------------------------------------------
def run_peer(grid, recording: ListedRecording, initial, cfg=None) -> tuple[np.ndarray, np.ndarray]:
    """NaN poses when the peer is switched off (--no-peer); otherwise Poses (N, 3) and ms per update of the PyPI amcl package on the same scans and odometry, with
    Nav2's defaults (those of AmclConfig: 500..2000 particles, alphas 0.2, likelihood field
    z_hit 0.5 / z_rand 0.5 / sigma 0.2, 60 beams, updates every 0.25 m / 0.2 rad)."""
    from slam.config import AmclConfig
    from slam.localize_outputs import planar

    obs = recording._observations
    if not PEER_ENABLED:
        return np.full((len(obs), 3), np.nan), np.full(1, np.nan)
    n_beams = max(o.scan.ranges_m.shape[0] for o in obs)
    ranges = np.full((len(obs), n_beams), np.inf)
    angles = np.zeros((len(obs), n_beams))
    for k, o in enumerate(obs):  # one row copy per scan
        r = o.scan.ranges_m.copy()
        r[~o.scan.valid_mask()] = np.inf
        ranges[k, :r.size], angles[k, :r.size] = r, o.scan.angles_rad
    a = AmclConfig()
    with tempfile.TemporaryDirectory() as tmp:
        inputs, outputs = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(inputs, grid=grid.data, resolution_m=grid.resolution_m, origin_xy=np.array(grid.origin_xy),
                 laser_pose=planar(obs[0].T_base_sensor), stamps_ns=np.array([o.stamp_ns for o in obs]),
                 odom=np.array([planar(o.T_odom_base) for o in obs]), ranges=ranges, angles=angles,
                 range_max_m=float(obs[0].scan.range_max_m),
                 initial=np.zeros(0) if initial is None else np.asarray(initial, float),
                 initial_cov=np.array([a.initial_cov_xx, a.initial_cov_yy, a.initial_cov_aa]),
                 params=np.array([a.min_particles, a.max_particles, a.alpha1, a.alpha2, a.alpha3, a.alpha4, a.alpha5,
                                  a.z_hit, a.z_rand, a.sigma_hit, a.max_beams, a.update_min_d, a.update_min_a], float))
        subprocess.run([str(PEER_PYTHON), str(ROOT / "benchmarks" / "amcl_peer.py"), str(inputs), str(outputs)],
                       check=True)
        out = np.load(outputs)
        return out["poses"], out["update_ms"][out["updated"]]


# --- scoring --------------------------------------------------------------------------------
def errors(stamps_ns, poses, reference, max_gap_ns=10_000_000):
    """Per-scan position (m) and yaw (rad) errors against a reference trajectory; NaN where unmatched."""
    from slam.odometry_history import OdometryHistory
    from slam.localize_outputs import planar, wrap_rad

    track = OdometryHistory.of(reference, "reference", max_gap_ns)
    ok = track.covers(stamps_ns)
    pos, yaw = np.full(len(stamps_ns), np.nan), np.full(len(stamps_ns), np.nan)
    ref = planar(track.poses_at(np.asarray(stamps_ns)[ok]))
    pos[ok] = np.hypot(*(poses[ok, :2] - ref[:, :2]).T)
    yaw[ok] = wrap_rad(poses[ok, 2] - ref[:, 2])
    return pos, yaw


def figures(pos, yaw, first=0) -> dict:
    p, y = pos[first:], np.degrees(np.abs(yaw[first:]))
    keep = np.isfinite(p)
    p, y = p[keep], y[keep]
    if p.size == 0:
        return {"rmse_m": float("nan"), "max_m": float("nan"), "yaw_rmse_deg": float("nan")}
    return {"rmse_m": float(np.sqrt(np.mean(p ** 2))), "max_m": float(p.max()),
            "yaw_rmse_deg": float(np.sqrt(np.mean(y ** 2)))}


def settled_index(pos, bound_m=0.25) -> int | None:
    """The first scan from which the error stays below `bound_m` to the end (None: never)."""
    bad = np.flatnonzero(~(pos < bound_m))
    first = 0 if bad.size == 0 else int(bad[-1]) + 1
    return first if first < pos.size else None


def ours(grid_path, recording, out: Path, cfg, initial, reference_path=None):
    from datasets.trajectory_io import read_tum
    from slam.localize_outputs import planar
    from slam.localize_pipeline import run_localization

    summary = run_localization(grid_path, None, out, cfg, initial_pose=initial, ground_truth=reference_path,
                               recording=recording)
    est = read_tum(out / "trajectory.tum")
    return est.stamps_ns, planar(est.poses), summary


def line(name, *cells):
    print(f"{name:<34}" + "".join(f"{c:>14}" for c in cells))


def fmt(v, digits=3):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}f}"


# --- the parts ------------------------------------------------------------------------------
def tracking(args, cfg, results):
    from datasets.trajectory_io import read_tum
    from slam.localize_pipeline import load_localization_map

    print("\n== tracking from 0.3 m / 5 deg off (simulated orchard, sliced 16-beam LiDAR, wheel odometry)")
    line("world", "ours RMSE m", "peer RMSE m", "ratio", "ours max m", "peer max m", "ours yaw deg",
         "peer yaw deg", "ours ms/upd", "peer ms/upd")
    for seed in args.seeds:
        folder = sim_folder(seed, args.duration)
        grid = load_localization_map(folder / "ground_truth_map.yaml")
        gt = read_tum(folder / "ground_truth.tum")
        rec = read_once(folder / "bag", cfg)
        start = offset_start(folder)
        with tempfile.TemporaryDirectory() as tmp:
            t, p, summary = ours(folder / "ground_truth_map.yaml", rec, Path(tmp), cfg, start)
        mine = figures(*errors(t, p, gt))
        peer_poses, peer_ms = run_peer(grid, rec, start, cfg)
        peer = figures(*errors(t, peer_poses, gt))
        results[f"tracking_seed{seed}"] = {"ours": mine, "peer": peer, "ours_update_ms": summary["update_ms_mean"],
                                           "peer_update_ms": float(peer_ms.mean())}
        line(f"orchard-rows seed {seed} ({summary['duration_s']:.0f} s)", fmt(mine["rmse_m"]), fmt(peer["rmse_m"]),
             fmt(mine["rmse_m"] / peer["rmse_m"], 2), fmt(mine["max_m"]), fmt(peer["max_m"]),
             fmt(mine["yaw_rmse_deg"], 2), fmt(peer["yaw_rmse_deg"], 2), fmt(summary["update_ms_mean"], 1),
             fmt(float(peer_ms.mean()), 1))
    print("targets: RMSE <= 0.05 m, yaw RMSE <= 1 deg, max <= 0.25 m, ratio <= 0.5")


def global_runs(args, cfg, results):
    import dataclasses

    from datasets.trajectory_io import read_tum

    print(f"\n== global localisation (no initial pose), {len(args.global_seeds)} filter seeds per world")
    line("world / seed", "settled s", "driving s", "RMSE after m", "verdict")
    for seed in args.seeds[:args.global_worlds]:
        folder = sim_folder(seed, args.duration)
        gt = read_tum(folder / "ground_truth.tum")
        rec = read_once(folder / "bag", cfg, end_s=args.global_window)
        verdicts = []
        for filter_seed in args.global_seeds:
            run_cfg = dataclasses.replace(cfg, amcl=dataclasses.replace(cfg.amcl, seed=filter_seed))
            with tempfile.TemporaryDirectory() as tmp:
                t, p, summary = ours(folder / "ground_truth_map.yaml", rec, Path(tmp), run_cfg, None,
                                     folder / "ground_truth.tum")
            pos, yaw = errors(t, p, gt)
            first = settled_index(pos)
            ref_y = np.interp(t, gt.stamps_ns, gt.poses[:, 1, 3])
            wrong_row = bool(np.abs(p[-1, 1] - ref_y[-1]) > ROW_SPACING_M / 2)
            driving = summary.get("within_bound_after_driving_s")
            if first is not None and driving is not None and driving <= 30.0:
                verdict = "converged"
            elif wrong_row:
                verdict = "wrong row"
            else:
                verdict = "not converged"
            verdicts.append(verdict)
            after = figures(pos, yaw, first) if first is not None else {"rmse_m": float("nan")}
            results[f"global_seed{seed}_filter{filter_seed}"] = {"verdict": verdict, "driving_s": driving,
                                                                 "rmse_after_m": after["rmse_m"]}
            line(f"seed {seed} / filter {filter_seed}", fmt(summary.get("within_bound_after_s"), 1), fmt(driving, 1),
                 fmt(after["rmse_m"]), verdict)
        print(f"world seed {seed}: converged {verdicts.count('converged')}/{len(verdicts)}, "
              f"wrong row {verdicts.count('wrong row')}/{len(verdicts)}")
    print("targets: within 0.25 m to stay within 30 s of driving, RMSE <= 0.08 m afterwards")


def cut_recording(rec: ListedRecording, gt, cut_from_s: float, min_carry_m: float):
    """The recording with a span removed over which the robot ends up >= min_carry_m (straight
    line) from where the span began: odometry made continuous across the cut (the robot is
    carried: odometry sees nothing), stamps kept (the carry takes the time it took).
    -> recording, reference Trajectory, stamp where it resumes, carry (m)."""
    from datasets.records import Trajectory
    from datasets.transforms import invert
    from slam.localize_inputs import Observation

    obs = rec._observations
    t0 = obs[0].stamp_ns
    stamps = np.array([o.stamp_ns for o in obs])
    a = int(np.searchsorted(stamps, t0 + int(cut_from_s * 1e9)))
    xy = np.column_stack([np.interp(stamps, gt.stamps_ns, gt.poses[:, 0, 3]),
                          np.interp(stamps, gt.stamps_ns, gt.poses[:, 1, 3])])  # where it truly is
    far = np.flatnonzero(np.hypot(*(xy[a:] - xy[a]).T) >= min_carry_m)
    if far.size == 0 or a + far[0] >= len(obs) - 50:
        raise SystemExit("kidnap: the bag is too short for the cut; use a longer --duration")
    b = a + int(far[0])
    # After the cut odometry continues from where it stopped: T' = T_a T_b^-1 T.
    fix = obs[a].T_odom_base @ invert(obs[b].T_odom_base)
    kept = obs[:a] + [Observation(o.stamp_ns, o.scan, o.T_base_sensor, fix @ o.T_odom_base) for o in obs[b:]]
    listed = ListedRecording(kept, rec.path, rec.description, odometry=rec.odometry)
    truth = gt
    carry = float(np.hypot(*(gt.poses[np.searchsorted(gt.stamps_ns, stamps[b]), :2, 3]
                             - gt.poses[np.searchsorted(gt.stamps_ns, stamps[a]), :2, 3])))
    return listed, Trajectory(truth.stamps_ns, truth.poses, truth.frame, truth.body), int(stamps[b]), carry


def kidnap(args, cfg, results):
    from datasets.trajectory_io import read_tum

    print("\n== kidnapped robot: a span of >= 20 m cut out, odometry continuous across it")
    line("world", "carried m", "back after s", "RMSE after m", "peer back s")
    for seed in args.seeds:
        folder = sim_folder(seed, args.duration)
        gt = read_tum(folder / "ground_truth.tum")
        rec = read_once(folder / "bag", cfg)
        cut, reference, resume_ns, carry = cut_recording(rec, gt, args.kidnap_at, 20.0)
        start = offset_start(folder)
        with tempfile.TemporaryDirectory() as tmp:
            t, p, _ = ours(folder / "ground_truth_map.yaml", cut, Path(tmp), cfg, start)
        pos, yaw = errors(t, p, reference)
        after = t >= resume_ns
        first = settled_index(pos[after])
        back_s = None if first is None else float((t[after][first] - resume_ns) * 1e-9)
        from slam.localize_pipeline import load_localization_map

        peer_poses, _ = run_peer(load_localization_map(folder / "ground_truth_map.yaml"), cut, start, cfg)
        peer_pos, _ = errors(t, peer_poses, reference)
        peer_first = settled_index(peer_pos[after])
        peer_back = None if peer_first is None else float((t[after][peer_first] - resume_ns) * 1e-9)
        rmse = figures(pos[after], yaw[after], first)["rmse_m"] if first is not None else float("nan")
        results[f"kidnap_seed{seed}"] = {"carried_m": carry, "back_after_s": back_s, "rmse_after_m": rmse,
                                         "peer_back_after_s": peer_back}
        line(f"orchard-rows seed {seed}", fmt(carry, 1), fmt(back_s, 1), fmt(rmse), fmt(peer_back, 1))
    print("target: back within 0.25 m within 20 s")


def real_logs(args, cfg, results):
    import dataclasses

    from datasets.carmen import read_carmen
    from datasets.carmen_reference import reference_for_scans
    from slam.localize_outputs import planar
    from slam.localize_pipeline import load_localization_map
    from slam.map_pipeline import build_map

    print("\n== real logs: raw log localised in the map of its corrected poses")
    line("log", "start", "ours RMSE m", "ours max m", "ours yaw deg", "peer RMSE m", "ratio", "settled s",
         "RMSE after m")
    cache = Path(tempfile.gettempdir()) / "orchard-localization-benchmark"
    for name, raw, corrected in (("intel", "intel.clf.bz2", "intel-corrected.log.gz"),
                                 ("fr079", "fr079.clf.bz2", "freiburg-079-corrected.log.gz")):
        if name not in args.real_logs:
            continue
        raw_path, corrected_path = args.data / "carmen" / raw, args.data / "carmen" / corrected
        if not raw_path.is_file() or not corrected_path.is_file():
            print(f"{name}: data not found under {args.data}, skipped")
            continue
        map_dir = cache / f"{name}-map"
        if not (map_dir / "map.yaml").is_file():
            build_map(raw_path, map_dir, poses=corrected_path)
        log = read_carmen(raw_path)
        idx, reference = reference_for_scans(log, corrected_path, body="base")
        first_s = (log.scan_stamps_ns[idx[0]] - log.scan_stamps_ns[0]) * 1e-9
        rec = read_once(raw_path, cfg, start_s=first_s - 1e-6)
        start = planar(reference.poses[0])
        grid = load_localization_map(map_dir / "map.yaml")
        runs = [("initial pose", start, cfg)] + [
            (f"global {s}", None, dataclasses.replace(cfg, amcl=dataclasses.replace(cfg.amcl, seed=s)))
            for s in args.real_global_seeds]
        for mode, initial, run_cfg in runs:
            with tempfile.TemporaryDirectory() as tmp:
                t, p, summary = ours(map_dir / "map.yaml", rec, Path(tmp), run_cfg, initial, corrected_path)
            pos, yaw = errors(t, p, reference, max_gap_ns=0)
            matched = np.isfinite(pos)
            first = settled_index(pos[matched])
            # With an initial pose every scan counts; a global start counts from where it settled.
            mine = figures(pos[matched], yaw[matched], 0 if initial is not None else (first or 0))
            tail = figures(pos[matched], yaw[matched], first) if first is not None else {"rmse_m": float("nan")}
            peer = {"rmse_m": float("nan")}
            if initial is not None:
                peer_poses, _ = run_peer(grid, rec, initial, cfg)
                ppos, pyaw = errors(t, peer_poses, reference, max_gap_ns=0)
                peer = figures(ppos[matched], pyaw[matched])
            settled = None if first is None else float((t[matched][first] - t[0]) * 1e-9)
            results[f"{name}_{mode}"] = {"ours": mine, "peer": peer, "settled_s": settled, "after_settled": tail,
                                         "converged_after_s": summary.get("converged_after_s")}
            line(name, mode, fmt(mine["rmse_m"]), fmt(mine["max_m"]), fmt(mine["yaw_rmse_deg"], 2),
                 fmt(peer["rmse_m"]), fmt(mine["rmse_m"] / peer["rmse_m"], 2) if initial is not None else "-",
                 fmt(settled, 1), fmt(tail["rmse_m"]))
    print("RMSE with an initial pose over every matched scan; global (filter seed N) from where it settled for "
          "good (within 0.25 m to the end); last column: RMSE from there")
    print("targets: RMSE <= 0.05 m with an initial pose; global localisation converges")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", default=["tracking", "global", "kidnap", "real"],
                        choices=["tracking", "global", "kidnap", "real"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="simulated worlds")
    parser.add_argument("--duration", type=float, default=None, help="seconds of each simulated run (None: full)")
    parser.add_argument("--global-worlds", type=int, default=1, help="worlds of the global runs")
    parser.add_argument("--global-seeds", type=int, nargs="+", default=list(range(10)))
    parser.add_argument("--global-window", type=float, default=70.0, help="seconds of each global run")
    parser.add_argument("--kidnap-at", type=float, default=6.0, help="seconds into the run where the carry starts "
                        "(early in the first alley: 20 m further it is still in it)")
    parser.add_argument("--config", type=Path, default=None, help="LocalizeConfig YAML for ours (the peer keeps "
                        "Nav2's defaults)")
    parser.add_argument("--real-global-seeds", type=int, nargs="+", default=list(range(5)),
                        help="filter seeds of the global runs on the real logs")
    parser.add_argument("--real-logs", nargs="+", default=["intel", "fr079"], choices=["intel", "fr079"])
    parser.add_argument("--no-peer", action="store_true", help="ours only (no peer environment needed)")
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()

    from datasets.config import load_config
    from slam.config import LocalizeConfig

    global PEER_ENABLED
    PEER_ENABLED = not args.no_peer
    if PEER_ENABLED and not PEER_PYTHON.is_file():
        raise SystemExit(f"peer environment missing: {PEER_PYTHON} (see this script's docstring)")
    cfg = load_config(LocalizeConfig, args.config)
    results: dict = {}
    wall0 = time.perf_counter()
    parts = {"tracking": tracking, "global": global_runs, "kidnap": kidnap, "real": real_logs}
    for part in args.parts:
        parts[part](args, cfg, results)
    print(f"\nwall {time.perf_counter() - wall0:.0f} s")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2, default=float) + "\n")


if __name__ == "__main__":
    sys.exit(main())
