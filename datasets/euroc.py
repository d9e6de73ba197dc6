"""EuRoC MAV (ASL csv) sequences: IMU samples, ground truth with velocities and biases, IMU noise.

Files under a sequence's `mav0/`:
- `imu0/data.csv`: `timestamp [ns], w_RS_S_x..z [rad/s], a_RS_S_x..z [m/s^2]` (gyro first).
- ground truth `state_groundtruth_estimate0/data.csv` (or `gt0/data.csv`): `timestamp, p_RS_R_xyz,
  q_RS_w, q_RS_x, q_RS_y, q_RS_z, v_RS_R_xyz, b_w_RS_S_xyz, b_a_RS_S_xyz`. The quaternion is
  **w, x, y, z** in the csv (converted here; the code keeps rotation matrices).
  The pose is T_R_S, the IMU (body) in the Vicon/Leica world frame R; velocity in R, biases in S.
- `imu0/sensor.yaml`: noise densities and random walks (continuous time), rate, T_BS. The files
  start with OpenCV's `%YAML:1.0` line, which is skipped.
Stamps are integer nanoseconds, parsed exactly (a float64 would round 1.4e18 ns to 256 ns).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datasets.errors import DatasetError
from datasets.records import ImuSample, Trajectory
from datasets.transforms import from_xyz_quat_xyzw

GROUND_TRUTH_FILES = ("state_groundtruth_estimate0/data.csv", "gt0/data.csv")


@dataclass(frozen=True)
class ImuNoise:
    """Continuous-time IMU noise of sensor.yaml: densities per sqrt(Hz), random walks per sqrt(Hz)."""

    gyro_noise_density: float     # rad / s / sqrt(Hz)
    gyro_random_walk: float       # rad / s^2 / sqrt(Hz)
    accel_noise_density: float    # m / s^2 / sqrt(Hz)
    accel_random_walk: float      # m / s^3 / sqrt(Hz)
    rate_hz: float
    T_body_sensor: np.ndarray     # (4, 4)


@dataclass(frozen=True)
class GroundTruth:
    """EuRoC ground truth. trajectory : T_world_imu (frame "world").  velocities_mps : (N, 3) in the
    world frame.  gyro_bias_radps, accel_bias_mps2 : (N, 3) in the IMU frame."""

    trajectory: Trajectory
    velocities_mps: np.ndarray
    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray


@dataclass(frozen=True)
class ImuSeries:
    """All IMU samples as arrays: stamps_ns (N,) int64, gyro_radps (N, 3), accel_mps2 (N, 3)."""

    stamps_ns: np.ndarray
    gyro_radps: np.ndarray
    accel_mps2: np.ndarray
    frame: str = "imu0"

    def samples(self) -> list[ImuSample]:
        """The series as ImuSample records."""
        return [ImuSample(int(t), g, a, self.frame) for t, g, a in zip(self.stamps_ns, self.gyro_radps, self.accel_mps2)]

    @property
    def rate_hz(self) -> float:
        """Median sample rate."""
        return float(1e9 / np.median(np.diff(self.stamps_ns))) if self.stamps_ns.size > 1 else 0.0


def _read_csv(path: Path, columns: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(stamps_ns (N,) int64 exact, values (N, columns - 1) float64) of an ASL csv."""
    if not path.is_file():
        raise DatasetError(f"EuRoC {what} file not found: {path}")
    dtype = [("t", "i8")] + [(f"v{i}", "f8") for i in range(columns - 1)]
    try:
        table = np.loadtxt(path, delimiter=",", comments="#", dtype=dtype, ndmin=1)
    except ValueError as exc:
        raise DatasetError(f"{path}: not an EuRoC {what} csv with {columns} columns ({str(exc).splitlines()[0]})") from None
    if table.size == 0:
        raise DatasetError(f"{path}: no rows in EuRoC {what} csv")
    values = np.column_stack([table[f"v{i}"] for i in range(columns - 1)])
    stamps = table["t"].astype(np.int64)
    bad = np.flatnonzero(np.diff(stamps) <= 0)
    if bad.size:
        raise DatasetError(f"{path}: timestamps do not increase at data row {bad[0] + 2}")
    return stamps, values


def read_imu(path, frame: str = "imu0") -> ImuSeries:
    """`imu0/data.csv` (or a sequence folder holding `mav0/imu0/data.csv`) -> ImuSeries."""
    path = Path(path)
    if path.is_dir():
        path = _in_sequence(path, ("imu0/data.csv",), "IMU")
    stamps, values = _read_csv(path, 7, "IMU")
    return ImuSeries(stamps, values[:, :3], values[:, 3:6], frame)


def read_ground_truth(path) -> GroundTruth:
    """A ground-truth csv (or a sequence folder) -> GroundTruth (quaternion read as w, x, y, z)."""
    path = Path(path)
    if path.is_dir():
        path = _in_sequence(path, GROUND_TRUTH_FILES, "ground truth")
    stamps, values = _read_csv(path, 17, "ground truth")
    quat_wxyz = values[:, 3:7]
    norms = np.linalg.norm(quat_wxyz, axis=1)
    if not np.all(np.abs(norms - 1.0) < 1e-2):
        row = int(np.flatnonzero(np.abs(norms - 1.0) >= 1e-2)[0])
        raise DatasetError(f"{path}: quaternion of data row {row + 1} has norm {norms[row]:.4f}, not 1")
    quat_xyzw = quat_wxyz[:, [1, 2, 3, 0]] / norms[:, None]
    poses = from_xyz_quat_xyzw(values[:, :3], quat_xyzw)
    return GroundTruth(Trajectory(stamps, poses, "world", "imu0"), values[:, 7:10], values[:, 10:13], values[:, 13:16])


def _in_sequence(root: Path, candidates: tuple[str, ...], what: str) -> Path:
    for base in (root / "mav0", root):
        for name in candidates:
            if (base / name).is_file():
                return base / name
    raise DatasetError(f"{root}: no EuRoC {what} file (looked for mav0/{', mav0/'.join(candidates)})")


def read_imu_noise(path) -> ImuNoise:
    """`imu0/sensor.yaml` (OpenCV-flavoured YAML) -> ImuNoise."""
    import yaml

    path = Path(path)
    if path.is_dir():
        path = _in_sequence(path, ("imu0/sensor.yaml",), "IMU sensor.yaml")
    if not path.is_file():
        raise DatasetError(f"EuRoC sensor.yaml not found: {path}")
    text = "\n".join(line for line in path.read_text().splitlines() if not line.startswith("%"))
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise DatasetError(f"{path}: not YAML ({str(exc).splitlines()[0]})") from None
    keys = ("gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
            "accelerometer_random_walk")
    missing = [k for k in keys if k not in data]
    if missing:
        raise DatasetError(f"{path}: missing {', '.join(missing)}")
    T = np.eye(4)
    if "T_BS" in data:
        try:
            T = np.asarray(data["T_BS"]["data"], dtype=np.float64).reshape(4, 4)
        except (KeyError, TypeError, ValueError):
            raise DatasetError(f"{path}: T_BS must hold 16 numbers in 'data'") from None
    try:
        return ImuNoise(*(float(data[k]) for k in keys), float(data.get("rate_hz", 0.0)), T)
    except (TypeError, ValueError):
        raise DatasetError(f"{path}: noise parameters must be numbers") from None


@dataclass(frozen=True)
class EurocSequence:
    """One sequence: IMU series, ground truth (None when absent) and IMU noise (None when absent)."""

    path: Path
    imu: ImuSeries
    ground_truth: GroundTruth | None
    noise: ImuNoise | None


def is_euroc_folder(path) -> bool:
    """A sequence folder: `mav0/imu0/data.csv` (or `imu0/data.csv`) inside it."""
    return Path(path).is_dir() and any((Path(path) / sub / "imu0" / "data.csv").is_file() for sub in ("mav0", "."))


def read_euroc(root) -> EurocSequence:
    """A sequence folder (holding `mav0/`) -> its IMU, ground truth and noise parameters."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"EuRoC sequence folder not found: {root}")
    imu = read_imu(root)
    ground_truth = _unless_absent(read_ground_truth, root, "ground truth")
    noise = _unless_absent(read_imu_noise, root, "IMU sensor.yaml")
    return EurocSequence(root, imu, ground_truth, noise)


def _unless_absent(read, root: Path, what: str):
    """read(root), or None when the sequence has no `what` file (a file that is there but bad still raises)."""
    try:
        return read(root)
    except DatasetError as exc:
        if f"no EuRoC {what} file" not in str(exc):
            raise
        return None
