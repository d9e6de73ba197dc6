"""LiDAR-IMU calibration against the simulator's truth (issue 11 targets), printed as a table.

1. `calibration` scenario (hill, spins, figure-eights), five seeds, IMU clock offsets -20..+20 ms:
   rotation <= 0.1 deg, translation <= 1 cm on the excited axes, time offset <= 1 ms; spread over seeds;
   per seed also the rotation, the offset and the lever arm from the same IMU against the true poses (the
   odometry's share is the difference), the IMU's Cramer-Rao bound of the rotation, the gyro's of the
   offset and the accelerometer's of the lever arm along the true motion, and the noise levels the
   lever-arm windows were weighted by;
   then seeds 9, 13, 21 at 100 s (the simulator's own offset): every reported sigma against the
   error, per axis (aim: within 3 sigma), and the odometry's shares.
2. Planar orchard rows, no /tf_static: IMU turned 90 deg in yaw, and mounted upside down:
   rotation <= 0.5 deg, offset <= 2 ms, the axes planar driving cannot excite reported unobservable.
3. End to end: orchard-odometry with the calibration vs with the true extrinsics, same bag: ATE within 10 %
   (calibration seed 0; --seeds for more, --odometry-processes 2,1 to compare the segments).
4. Speed: a 5-minute recording in under a minute (wall clock, 2 cores; CPU of all processes), with
   the LiDAR-only odometry's share (in time segments on the usable cores: the rest is the
   calibration's own cost), and the wall time on idle cores estimated from the CPU per process.
5. EuRoC V1_02: the IMU against the Vicon reference turned and shifted by known amounts (as
   tests/test_calibration_real.py): error and reported sigma per axis (aim: within 3 sigma), the
   recording's own offset (the untouched reference) and the offset over each half.
No ROS peer (LI-Init, lidar_align) runs here: they need a ROS installation.

    .venv/bin/python benchmarks/calibration.py [--quick] [--only PART] [--odometry-processes N[,N..]] [--seeds S[,S..]]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

# this file's folder comes first on sys.path and its name would hide the calibration package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as orchard-calibrate runs (calibration/cli.py)

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

OFFSETS_S = [-0.020, -0.011, 0.004, 0.013, 0.020]
UPSIDE_DOWN = [np.pi, 0.0, np.pi / 2]
YAW_90 = [0.0, 0.0, np.pi / 2]


def truth(folder: Path) -> tuple[np.ndarray, float]:
    world = yaml.safe_load((folder / "world.yaml").read_text())
    cfg = yaml.safe_load((folder / "config.yaml").read_text())
    ext = world["extrinsics"]
    T = np.linalg.inv(np.array(ext["T_base_lidar_link"])) @ np.array(ext["T_base_imu_link"])
    return T, -float(cfg["imu"]["time_offset_s"])  # the calibration's offset is added to IMU stamps


def errors(result, folder: Path) -> dict:
    T_true, offset_true = truth(folder)
    T = result.estimate.T_lidar_imu
    sigma = result.summary["sigma"]["translation_m"]
    excited = [i for i, s in enumerate(sigma) if s != "unobservable"]
    dp = T[:3, 3] - T_true[:3, 3]
    return {"rotation_deg": float(np.degrees(np.linalg.norm(Rotation.from_matrix(T[:3, :3].T @ T_true[:3, :3]).as_rotvec()))),
            "translation_excited_m": float(np.max(np.abs(dp[excited]))) if excited else float("nan"),
            "translation_err_m": dp.round(4).tolist(), "offset_ms": 1e3 * (result.estimate.time_offset_s - offset_true),
            "offset_sigma_ms": 1e3 * result.estimate.observability.time_offset_sigma_s,  # also when "unobservable"
            "unobservable": sorted(result.summary["unobservable"]), "sigma": result.summary["sigma"],
            "wall_s": result.summary["wall_s"], "per_axis": per_axis(result, T_true, offset_true)}


def per_axis(result, T_true: np.ndarray, offset_true: float) -> str:
    """Error / reported sigma (error in sigmas) per axis: translation (cm) and rotation (deg, LiDAR
    frame), the offset (ms); "unobs" where the calibration said unobservable."""
    T, sigma = result.estimate.T_lidar_imu, result.summary["sigma"]
    rot = np.degrees(Rotation.from_matrix(T[:3, :3] @ T_true[:3, :3].T).as_rotvec())
    parts = []
    for name, err, sig, scale in (("p", T[:3, 3] - T_true[:3, 3], sigma["translation_m"], 100.0),
                                  ("rot", rot, sigma["rotation_deg"], 1.0)):
        parts.append(name + " " + " ".join(f"{a}:{scale * e:+.2f}/" + ("unobs" if s == "unobservable" else f"{scale * s:.2f}({abs(e) / s:.1f})")
                                           for a, e, s in zip("xyz", err, sig)))
    s = sigma["time_offset_s"]
    e = result.estimate.time_offset_s - offset_true
    parts.append(f"offset {1e3 * e:+.2f}/" + ("unobs" if s == "unobservable" else f"{1e3 * s:.2f}({abs(e) / s:.1f})") + " ms")
    return " | ".join(parts)


def run_seeds(quick: bool) -> None:
    from calibration.pipeline import calibrate
    from datasets.sim import cached_run

    print("\n1. calibration scenario (145 s), five seeds")
    rows = []
    for seed, offset in enumerate(OFFSETS_S[:2] if quick else OFFSETS_S):
        folder = cached_run("calibration", None, seed, imu={"time_offset_s": offset})
        result = calibrate(folder / "bag")
        e = errors(result, folder)
        rows.append(e)
        print(f"  seed {seed} offset {offset * 1e3:+.0f} ms: rotation {e['rotation_deg']:.3f} deg, translation (excited axes) "
              f"{100 * e['translation_excited_m']:.2f} cm {e['translation_err_m']}, offset {e['offset_ms']:+.2f} ms "
              f"(sigma {e['offset_sigma_ms']:.2f} ms, error/sigma {abs(e['offset_ms']) / e['offset_sigma_ms']:.2f}), "
              f"unobservable {e['unobservable']}, {e['wall_s']:.0f} s\n    error/sigma {e['per_axis']}", flush=True)
        print("    " + odometry_share(result, folder, e), flush=True)
    for key, target in (("rotation_deg", 0.1), ("translation_excited_m", 0.01), ("offset_ms", 1.0)):
        v = np.abs([r[key] for r in rows])
        print(f"  {key}: max {v.max():.4f} mean {v.mean():.4f} spread (std over seeds) {np.std([r[key] for r in rows]):.4f} "
              f"target <= {target} -> {'met' if v.max() <= target else 'NOT met'}")
    if quick:
        return
    print("\n1b. calibration scenario, 100 s, seeds 9, 13, 21: error/sigma per axis")
    for seed in (9, 13, 21):
        folder = cached_run("calibration", 100.0, seed)
        result = calibrate(folder / "bag")
        e = errors(result, folder)
        print(f"  seed {seed}: {e['per_axis']}\n    {odometry_share(result, folder, e)}", flush=True)


def true_pose_estimate(result, folder: Path):
    """The estimation again on the same IMU against the true poses at the LiDAR poses' stamps: what
    the odometry's errors add is the difference."""
    from calibration.estimate import estimate
    from calibration.streams import PoseStream
    from scipy.spatial.transform import Slerp

    inputs = result.inputs
    gt = np.loadtxt(folder / "ground_truth_lidar_link.tum")
    t = inputs.poses.t_s + inputs.epoch_ns * 1e-9
    R = Slerp(gt[:, 0], Rotation.from_quat(gt[:, 4:8]))(t).as_matrix()
    p = np.column_stack([np.interp(t, gt[:, 0], gt[:, 1 + i]) for i in range(3)])
    return estimate(PoseStream(inputs.poses.t_s, R, p, inputs.poses.frame), inputs.imu, inputs.prior.T_lidar_imu, result.config)


def tilt_and_yaw(T: np.ndarray, T_true: np.ndarray) -> str:
    """The rotation error (LiDAR frame) split into tilt (about x and y, the axes gravity and the
    terrain's roll and pitch show) and yaw (about z, the turns' axis), deg."""
    e = np.degrees(Rotation.from_matrix(T[:3, :3] @ T_true[:3, :3].T).as_rotvec())
    return f"tilt {np.hypot(e[0], e[1]):.3f} (x {e[0]:+.3f}, y {e[1]:+.3f}), yaw {e[2]:+.3f} deg"


def odometry_share(result, folder: Path, e: dict) -> str:
    """The offset and the lever arm from the same IMU against the true poses (true_pose_estimate):
    the odometry's share is the difference; and the gyro's Cramer-Rao bound of the offset."""
    true = true_pose_estimate(result, folder)
    err_ms = 1e3 * (true.time_offset_s - truth(folder)[1])
    lever_cm = 100 * (result.estimate.T_lidar_imu[:3, 3] - true.T_lidar_imu[:3, 3])
    bound = 100 * lever_arm_bound_m(folder)
    rot_true = np.degrees(np.linalg.norm(Rotation.from_matrix(true.T_lidar_imu[:3, :3].T @ truth(folder)[0][:3, :3]).as_rotvec()))
    rot_bound = np.degrees(rotation_bound_rad(folder))
    return (f"rotation from the true poses {rot_true:.3f} deg, IMU bound (Cramer-Rao, exact motion) {np.linalg.norm(rot_bound):.3f} "
            f"(x {rot_bound[0]:.3f}, y {rot_bound[1]:.3f}, z {rot_bound[2]:.3f}); "
            f"offset from the true poses {err_ms:+.2f} ms (sigma {1e3 * true.observability.time_offset_sigma_s:.2f}), "
            f"the odometry's share {e['offset_ms'] - err_ms:+.2f} ms; gyro bound (Cramer-Rao, exact motion) "
            f"{offset_bound_ms(folder):.2f} ms; the lever arm's odometry share x {lever_cm[0]:+.2f}, y {lever_cm[1]:+.2f} cm, "
            f"accelerometer bound (Cramer-Rao, exact motion) x {bound[0]:.2f}, y {bound[1]:.2f} cm; the windows' noise: "
            f"{noise_text(result.summary['lever_arm_noise'])}")


def offset_bound_ms(folder: Path) -> float:
    """The gyro's Cramer-Rao bound of the offset along the true motion (calibration/observability.py)."""
    from calibration.observability import offset_bound_s
    from datasets.trajectory_io import read_tum

    gt = read_tum(folder / "ground_truth_imu_link.tum")
    density = yaml.safe_load((folder / "config.yaml").read_text())["imu"]["gyro_noise_density"]
    return 1e3 * offset_bound_s((gt.stamps_ns - gt.stamps_ns[0]) * 1e-9, gt.poses[:, :3, :3], density)


def rotation_bound_rad(folder: Path) -> np.ndarray:
    """The IMU's (gyro and accelerometer) Cramer-Rao bound (3,) rad of the rotation per LiDAR axis along the
    true motion (calibration/observability.py); the error's norm spreads about the root of their squares' sum."""
    from calibration.observability import rotation_bound_rad as bound
    from datasets.trajectory_io import read_tum

    gt = read_tum(folder / "ground_truth_imu_link.tum")
    imu = yaml.safe_load((folder / "config.yaml").read_text())["imu"]
    return bound((gt.stamps_ns - gt.stamps_ns[0]) * 1e-9, gt.poses[:, :3, :3], gt.poses[:, :3, 3], truth(folder)[0][:3, :3],
                 imu["gyro_noise_density"], imu["accel_noise_density"])


def lever_arm_bound_m(folder: Path) -> np.ndarray:
    """The accelerometer's Cramer-Rao bound (3,) m of the lever arm along the true motion (calibration/observability.py)."""
    from calibration.observability import lever_arm_bound_m as bound
    from datasets.trajectory_io import read_tum

    gt = read_tum(folder / "ground_truth_imu_link.tum")
    density = yaml.safe_load((folder / "config.yaml").read_text())["imu"]["accel_noise_density"]
    return bound((gt.stamps_ns - gt.stamps_ns[0]) * 1e-9, gt.poses[:, :3, :3], truth(folder)[0][:3, :3], density)


def noise_text(noise: dict | None) -> str:
    if noise is None:
        return "not measured (unweighted)"
    return (f"accelerometer {noise['accelerometer_density_mps2_per_rthz']:.4f} m/s^2/sqrt(Hz), position jitter "
            f"{1e3 * noise['position_jitter_m']:.1f} mm, own {1e3 * noise['own_error_mps']:.1f} mm/s")


def run_planar() -> None:
    from calibration.pipeline import calibrate
    from datasets.sim import cached_run

    print("\n2. planar orchard rows (175 s), no /tf_static")
    for name, rpy, offset in (("yaw90", YAW_90, 0.009), ("upside-down", UPSIDE_DOWN, -0.014)):
        folder = cached_run("orchard-rows", None, 1, tf_static={"mode": "omit"}, mount={"imu_in_lidar_rpy_rad": rpy},
                            imu={"time_offset_s": offset})
        result = calibrate(folder / "bag")
        e = errors(result, folder)
        ok = e["rotation_deg"] <= 0.5 and abs(e["offset_ms"]) <= 2.0 and "translation_z" in e["unobservable"]
        print(f"  {name}: rotation {e['rotation_deg']:.3f} deg, offset {e['offset_ms']:+.2f} ms (sigma {e['offset_sigma_ms']:.2f} ms, "
              f"error/sigma {abs(e['offset_ms']) / e['offset_sigma_ms']:.2f}), unobservable {e['unobservable']}, "
              f"translation err {e['translation_err_m']}, sigma {e['sigma']} -> {'met' if ok else 'NOT met'}", flush=True)
        T_true = truth(folder)[0]
        print(f"    error/sigma {e['per_axis']}\n    {tilt_and_yaw(result.estimate.T_lidar_imu, T_true)}; from the true "
              f"poses {tilt_and_yaw(true_pose_estimate(result, folder).T_lidar_imu, T_true)}", flush=True)


def run_end_to_end(seeds: list[int], processes: list[int | None]) -> None:
    from calibration.config import CalibrationConfig

    print(f"\n3. end to end: orchard-odometry with the calibration vs the true extrinsics (calibration seeds "
          f"{', '.join(map(str, seeds))}; the LiDAR odometry in {' / '.join(process_label(p) for p in processes)})")
    ratios = {p: [] for p in processes}
    for seed in seeds:
        ate_true, runs = end_to_end(seed, [CalibrationConfig() if p is None else CalibrationConfig(odometry_processes=p)
                                           for p in processes])
        for p, (ate_cal, e) in zip(processes, runs):
            ratios[p].append(ate_cal / ate_true)
            print(f"  seed {seed}, {process_label(p)}: ATE true extrinsics {ate_true:.4f} m, calibrated {ate_cal:.4f} m, "
                  f"ratio {ate_cal / ate_true:.3f} (target <= 1.10) -> {'met' if ate_cal <= 1.1 * ate_true else 'NOT met'}; "
                  f"calibration rotation {e['rotation_deg']:.3f} deg, offset {e['offset_ms']:+.2f} ms, translation "
                  f"(excited axes) {100 * e['translation_excited_m']:.2f} cm", flush=True)
    for p, r in ratios.items():
        print(f"  {process_label(p)}: ratio mean {np.mean(r):.3f}, max {np.max(r):.3f}, met on {sum(x <= 1.1 for x in r)} "
              f"of {len(r)} seeds", flush=True)


def process_label(processes: int | None) -> str:
    return "the default processes" if processes is None else f"{processes} process(es)" if processes else "the usable cores"


def end_to_end(seed: int, configs: list) -> tuple[float, list[tuple[float, dict]]]:
    """The odometry's ATE with the true extrinsics, and with each configuration's calibration (and its errors)."""
    from calibration.pipeline import calibrate
    from datasets.sim import cached_run
    from slam.pipeline import run_odometry

    folder = cached_run("calibration", None, seed, imu={"time_offset_s": OFFSETS_S[seed % len(OFFSETS_S)]})
    gt = folder / "ground_truth.tum"
    with tempfile.TemporaryDirectory() as tmp:
        # the true offset is applied with the true extrinsics too, so that only the estimate differs
        T_true, offset_true = truth(folder)
        true_file = Path(tmp) / "true.yaml"
        q = Rotation.from_matrix(T_true[:3, :3]).as_quat()
        true_file.write_text(yaml.safe_dump({"T_lidar_imu": {"xyz": T_true[:3, 3].tolist(), "q_xyzw": q.tolist()},
                                             "time_offset_s": offset_true}))
        ate_true = run_odometry(folder / "bag", None, ground_truth=gt, calibration=true_file).summary["ate_rmse_m"]
        runs = []
        for k, config in enumerate(configs):
            out = Path(tmp) / f"calibration{k}"
            e = errors(calibrate(folder / "bag", out, config=config), folder)
            ate = run_odometry(folder / "bag", None, ground_truth=gt, calibration=out / "calibration.yaml").summary["ate_rmse_m"]
            runs.append((ate, e))
    return ate_true, runs


def cpu_s() -> float:
    """CPU time of this process and of its ended child processes (the odometry's segments)."""
    import resource

    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def run_speed(processes: int | None = None) -> None:
    from calibration.config import CalibrationConfig
    from calibration.pipeline import calibrate
    from datasets.sim import cached_run

    print("\n4. speed: a 5-minute recording")
    folder = cached_run("calibration", 300.0, 5, trajectory={"excitation_loops": 7}, imu={"time_offset_s": 0.007})
    config = CalibrationConfig() if processes is None else CalibrationConfig(odometry_processes=processes)
    wall0, cpu0 = time.perf_counter(), cpu_s()
    result = calibrate(folder / "bag", config=config)
    wall, cpu = time.perf_counter() - wall0, cpu_s() - cpu0
    odometry = result.summary["lidar_odometry"]
    odo, odo_cpu = odometry["wall_s"], odometry["cpu_s"]
    print(f"  {result.summary['duration_s']:.0f} s recording: {wall:.1f} s wall, {cpu:.1f} s CPU (all processes); LiDAR-only "
          f"odometry in {odometry.get('processes', 1)} process(es) {odo:.1f} s wall / {odo_cpu:.1f} s CPU ({odo_cpu / cpu:.2f} of "
          f"the CPU), the rest (reading, estimation, files) {cpu - odo_cpu:.1f} s CPU; target < 60 s on 2 cores -> wall "
          f"{'met' if wall < 60 else 'NOT met'} (load {os.getloadavg()[0]:.1f})")
    # On a shared machine the wall time says little: the wall on idle cores, one process per core, is
    # the longest of this process's CPU while the spawned segments ran (its own segment, and what it
    # read meanwhile) and the spawned processes (their imports and bag opening included), plus this
    # process's CPU outside that time (before they started, and the estimation after).
    segments = odometry.get("segment_cpu_s", [odo_cpu])
    startup = (odo_cpu - sum(segments)) / max(len(segments) - 1, 1)
    main_cpu = cpu - (odo_cpu - segments[0])                 # without the spawned processes
    overlapped = odometry.get("overlapped_cpu_s", segments[0])
    longest = max([overlapped] + [s + startup for s in segments[1:]])
    estimate = longest + main_cpu - overlapped
    print(f"  on {len(segments)} idle core(s): about {estimate:.1f} s wall (segments' odometry "
          f"{', '.join(f'{s:.1f}' for s in segments)} s CPU, a spawned process's start {startup:.1f} s; this process "
          f"{overlapped:.1f} s while they ran, {main_cpu - overlapped:.1f} s outside) -> "
          f"{'met' if estimate < 60 else 'NOT met'}", flush=True)
    joins = [start + config.segment_warmup_s for start, _ in odometry.get("segments_s", [])[1:]]
    errs = increment_errors_mrad(result.inputs.poses, result.inputs.epoch_ns, folder / "ground_truth_lidar_link.tum", joins)
    print(f"  LiDAR odometry's 0.5 s rotation increments against the truth, mean error per segment (from its join): "
          f"{', '.join(f'{e:.2f}' for e in errs)} mrad", flush=True)


def increment_errors_mrad(poses, epoch_ns: int, truth_tum: Path, joins_s: list[float], span_s: float = 0.5) -> list[float]:
    """Mean rotation error (mrad) of the pose stream's `span_s` increments against the truth, for the
    poses before the first join and from each join (bag seconds, about the pose epoch's) on."""
    from scipy.spatial.transform import Slerp

    gt = np.loadtxt(truth_tum)
    G = Slerp(gt[:, 0], Rotation.from_quat(gt[:, 4:8]))(poses.t_s + epoch_ns * 1e-9).as_matrix()
    steps = max(1, round(span_s / np.median(np.diff(poses.t_s))))
    R = poses.R_world_sensor
    dR = np.einsum("kji,kjl->kil", R[:-steps], R[steps:])
    dG = np.einsum("kji,kjl->kil", G[:-steps], G[steps:])
    err = np.linalg.norm(Rotation.from_matrix(np.einsum("kji,kjl->kil", dG, dR)).as_rotvec(), axis=1)
    part = np.searchsorted(joins_s, poses.t_s[:-steps], side="right")
    return [1e3 * float(err[part == k].mean()) for k in range(len(joins_s) + 1)]


def run_euroc() -> None:
    import tempfile

    from calibration.pipeline import calibrate
    from datasets.euroc import read_ground_truth
    from datasets.records import Trajectory
    from datasets.trajectory_io import write_tum
    from datasets.transforms import from_xyz_rpy

    print("\n5. EuRoC V1_02 against its Vicon reference, turned 30 / -10 / 90 deg and shifted 12.3 ms")
    root = Path(os.environ.get("ORCHARD_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "euroc_v102"
    if not root.is_dir():
        print(f"  skipped: no {root} (set ORCHARD_DATA)")
        return
    shift_s, T_imu_mocap = 0.0123, from_xyz_rpy(0.0, 0.0, 0.0, np.radians(30.0), np.radians(-10.0), np.radians(90.0))
    gt = read_ground_truth(root).trajectory
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for shift in (shift_s, 0.0):
            write_tum(Path(tmp) / "mocap.tum", Trajectory(gt.stamps_ns + int(shift * 1e9), gt.poses @ T_imu_mocap, "world", "mocap"))
            results[shift] = calibrate(root, trajectory=Path(tmp) / "mocap.tum")
    result = results[shift_s]
    print("  error/sigma " + per_axis(result, np.linalg.inv(T_imu_mocap), shift_s), flush=True)
    halves = 1e3 * (np.asarray(result.summary["time_offset_halves_s"]) - shift_s)
    sigmas = 1e3 * np.asarray(result.summary["time_offset_halves_sigma_s"])
    print(f"  the recording's own offset (untouched reference) {1e3 * results[0.0].estimate.time_offset_s:+.2f} ms; "
          f"by half {halves[0]:+.2f} / {halves[1]:+.2f} ms (sigma {sigmas[0]:.2f} / {sigmas[1]:.2f})", flush=True)


def int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if min(values) < 0:
        raise argparse.ArgumentTypeError(f"expected integers >= 0, got {text!r}")
    return values


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two seeds, no planar/end-to-end/speed")
    parser.add_argument("--only", choices=("seeds", "planar", "e2e", "speed", "euroc"), help="run one part")
    parser.add_argument("--odometry-processes", type=int_list, default=[None], help="speed and e2e: the LiDAR "
                        "odometry's processes, comma-separated to compare (0: the usable cores; default: the calibration's)")
    parser.add_argument("--seeds", type=int_list, default=[0], help="e2e: calibration seeds, comma-separated (default 0)")
    args = parser.parse_args()
    parts = {"seeds": lambda: run_seeds(args.quick), "planar": run_planar,
             "e2e": lambda: run_end_to_end(args.seeds, args.odometry_processes),
             "speed": lambda: [run_speed(p) for p in args.odometry_processes], "euroc": run_euroc}
    for name, part in parts.items():
        if args.only in (None, name) and not (args.quick and name != "seeds"):
            part()


if __name__ == "__main__":
    main()
