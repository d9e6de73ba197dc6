"""`calibrate`: a recording in, the IMU's extrinsic, clock offset and what the data supports out.

Owns the inputs, the files and the summary; the estimation is `estimate.estimate`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.config import CalibrationConfig
from calibration.estimate import Estimate, estimate, motion_amount
from calibration.inputs import Inputs, load
from datasets.transforms import to_xyz_quat_xyzw


@dataclass
class CalibrationResult:
    inputs: Inputs
    estimate: Estimate
    config: CalibrationConfig
    T_base_imu: np.ndarray | None
    summary: dict


def calibrate(source, out_dir=None, config: CalibrationConfig | None = None, lidar_topic: str | None = None,
              imu_topic: str | None = None, trajectory=None, initial_guess: str | None = None,
              base_frame: str | None = None, progress=None) -> CalibrationResult:
    """Calibrate the IMU of `source` (bag, or EuRoC folder with `trajectory`) against the LiDAR's
    odometry or the given trajectory (TUM path or Trajectory). Writes the files into `out_dir` when given."""
    config = config or CalibrationConfig()
    wall0 = time.perf_counter()
    inputs = load(source, config, lidar_topic, imu_topic, trajectory, initial_guess, base_frame, progress)
    est = estimate(inputs.poses, inputs.imu, inputs.prior.T_lidar_imu, config)
    T_base_imu = inputs.T_base_lidar @ est.T_lidar_imu if inputs.T_base_lidar is not None else None
    result = CalibrationResult(inputs, est, config, T_base_imu, {})
    result.summary = _summary(result, time.perf_counter() - wall0)
    if out_dir is not None:
        from calibration.outputs import write_files

        write_files(Path(out_dir), result)
    return result


def _summary(result: CalibrationResult, wall_s: float) -> dict:
    est, inp, obs = result.estimate, result.inputs, result.estimate.observability
    xyz, q = to_xyz_quat_xyzw(est.T_lidar_imu)
    turned, travelled = motion_amount(inp.poses)
    s = {
        "T_lidar_imu_xyz_m": xyz.tolist(), "T_lidar_imu_q_xyzw": q.tolist(),
        "time_offset_s": est.time_offset_s, "sigma": obs.sigma_yaml(),
        "unobservable": obs.reasons(), "motion_checklist": obs.checklist(),
        "prior_source": inp.prior.source, "kept_prior_for": est.kept_prior,
        "lidar_frame": inp.lidar_frame, "imu_frame": inp.imu_frame, "base_frame": inp.base_frame,
        "topics": inp.topics, "poses": int(len(inp.poses.t_s)), "duration_s": inp.poses.duration_s,
        "rotation_deg_total": turned, "path_length_m": travelled,
        "coarse_time_offset_s": est.coarse_offset_s, "coarse_correlation": est.coarse_correlation,
        "time_offset_halves_s": est.rotation_fit.half_offsets_s.tolist(),
        "time_offset_halves_sigma_s": est.rotation_fit.half_sigmas_s.tolist(),
        "gyro_bias_radps": est.gyro_bias_radps.tolist(), "accel_bias_mps2": est.accel_bias_mps2.tolist(),
        "gravity_in_pose_frame_mps2": est.gravity_mps2.tolist(),
        "hand_eye_sigma_mrad": 1e3 * est.sigma_gyro_rad, "lever_arm_sigma_mps": est.sigma_accel_mps,
        "hand_eye_inliers": est.rotation_fit.inliers, "increments": est.increments, "windows": est.windows,
        "rotation_from_accelerations": est.yaw_searched, "wall_s": wall_s,
        "lever_arm_noise": _window_noise(est),
    }
    if result.T_base_imu is not None:
        bxyz, bq = to_xyz_quat_xyzw(result.T_base_imu)
        s["T_base_imu_xyz_m"], s["T_base_imu_q_xyzw"] = bxyz.tolist(), bq.tolist()
    if inp.odometry_summary:
        s["lidar_odometry"] = inp.odometry_summary
    return s


def _window_noise(est: Estimate) -> dict | None:
    """The noise levels the lever-arm windows' residuals showed, by which they were weighted."""
    noise = est.window_noise
    if noise is None:
        return None
    return {"accelerometer_density_mps2_per_rthz": noise.accel_density, "position_jitter_m": noise.position_jitter_m,
            "own_error_mps": noise.own_sigma_mps}
