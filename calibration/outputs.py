"""The files of a calibration (DESIGN.md): calibration.yaml, urdf_joint.xml, static_transform.txt,
alignment.png (summary.json and config.yaml are written by the command)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from calibration.time_offset import mean_gyro
from datasets.transforms import to_xyz_quat_xyzw


def pose_yaml(T: np.ndarray) -> dict:
    xyz, q = to_xyz_quat_xyzw(T)
    return {"xyz": [round(float(v), 6) for v in xyz], "q_xyzw": [round(float(v), 8) for v in q]}


def calibration_document(result) -> dict:
    """The calibration.yaml mapping: T_lidar_imu, time_offset_s, sigma, excitation, and more."""
    est, obs = result.estimate, result.estimate.observability
    doc = {
        "T_lidar_imu": pose_yaml(est.T_lidar_imu),
        "time_offset_s": round(float(est.time_offset_s), 6),
        "sigma": obs.sigma_yaml(),
        "excitation": obs.excitation(result.config),
    }
    if result.T_base_imu is not None:
        doc["T_base_imu"] = pose_yaml(result.T_base_imu)
    doc["frames"] = {"lidar": result.inputs.lidar_frame, "imu": result.inputs.imu_frame, "base": result.inputs.base_frame}
    doc["prior"] = {"source": result.inputs.prior.source, "kept_for": est.kept_prior}
    doc["unobservable"] = obs.reasons()
    doc["motion_checklist"] = obs.checklist()
    doc["gyro_bias_radps"] = [round(float(v), 7) for v in est.gyro_bias_radps]
    doc["accel_bias_mps2"] = [round(float(v), 6) for v in est.accel_bias_mps2]
    doc["conventions"] = ("T_lidar_imu maps IMU-frame points into the LiDAR frame (the IMU's pose in the LiDAR frame); "
                          "time_offset_s is added to IMU stamps to put them on the LiDAR's clock; sigma axes are LiDAR-frame axes")
    return doc


def urdf_joint(T: np.ndarray, parent: str, child: str) -> str:
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")  # URDF rpy: fixed-axis roll, pitch, yaw
    xyz = " ".join(f"{v:.6f}" for v in T[:3, 3])
    return (f'<joint name="{parent}_to_{child}" type="fixed">\n  <parent link="{parent}"/>\n  <child link="{child}"/>\n'
            f'  <origin xyz="{xyz}" rpy="{" ".join(f"{v:.8f}" for v in rpy)}"/>\n</joint>\n')


def static_transform_line(T: np.ndarray, parent: str, child: str) -> str:
    xyz, q = to_xyz_quat_xyzw(T)
    args = " ".join(f"--{k} {v:.8f}" for k, v in zip(("x", "y", "z", "qx", "qy", "qz", "qw"), np.r_[xyz, q]))
    return f"ros2 run tf2_ros static_transform_publisher {args} --frame-id {parent} --child-frame-id {child}\n"


def alignment_picture(path: Path, result) -> None:
    """Angular rates of both sensors before (prior rotation, no offset, no bias) and after, and the residuals."""
    from datasets.pictures import plot_series, side_by_side

    inp, est = result.inputs, result.estimate
    poses, imu = inp.poses, inp.imu
    t0, t1 = poses.t_s[:-1], poses.t_s[1:]
    rotvec, dt = poses.rate_increments()
    rate_L = rotvec / dt[:, None]
    covered = imu.covers(t0 - 0.2, t1 + 0.2)
    t0, t1, rate_L = t0[covered], t1[covered], rate_L[covered]
    before = mean_gyro(imu, t0, t1) @ inp.prior.T_lidar_imu[:3, :3].T
    after = (mean_gyro(imu, t0 - est.time_offset_s, t1 - est.time_offset_s) - est.gyro_bias_radps) @ est.T_lidar_imu[:3, :3].T
    t = 0.5 * (t0 + t1) - poses.t_s[0]
    axis = int(np.argmax(np.abs(rate_L).sum(axis=0)))
    name = "xyz"[axis]
    with tempfile.TemporaryDirectory() as tmp:
        a = plot_series(Path(tmp) / "a.png", {f"{inp.lidar_frame} {name}": (t, rate_L[:, axis]),
                                              f"IMU (prior rotation, no offset) {name}": (t, before[:, axis])},
                        "time (s)", "rad/s", "angular rate before")
        b = plot_series(Path(tmp) / "b.png", {f"{inp.lidar_frame} {name}": (t, rate_L[:, axis]),
                                              f"IMU (calibrated) {name}": (t, after[:, axis])},
                        "time (s)", "rad/s", "angular rate after")
        res = est.rotation_fit.residuals_rad
        tr = est.increment_t_s - poses.t_s[0]
        c = plot_series(Path(tmp) / "c.png", {f"{k}": (tr, 1e3 * res[:, i]) for i, k in enumerate(("x", "y", "z"))},
                        "time (s)", "mrad", "hand-eye residuals per increment")
    side_by_side(path, [a, b, c], ["before", "after", "residuals"])


def write_files(out: Path, result) -> None:
    """calibration.yaml, urdf_joint.xml, static_transform.txt and alignment.png, each whole or not at all."""
    from datasets.cli_common import write_text_whole

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_whole(out / "calibration.yaml", yaml.safe_dump(calibration_document(result), sort_keys=False))
    lidar, imu = result.inputs.lidar_frame, result.inputs.imu_frame
    write_text_whole(out / "urdf_joint.xml", urdf_joint(result.estimate.T_lidar_imu, lidar, imu))
    write_text_whole(out / "static_transform.txt", static_transform_line(result.estimate.T_lidar_imu, lidar, imu))
    alignment_picture(out / "alignment.png", result)
