"""KITTI-style frame folders: one LiDAR cloud per frame (PCD or KITTI .bin) and per-frame poses.

Layout (the first that exists wins):
- clouds: `clouds/*.pcd`, `*.pcd`, `velodyne/*.bin`, `*.bin`; frames sorted by the number in
  the file name (`2.pcd` before `10.pcd`).
- poses: `poses/<k>.txt` (one 3x4 row-major pose each) or one file `poses.txt` / `poses/poses.txt`
  (KITTI odometry: a 3x4 pose a line). KITTI poses are of the left camera, `T_cam0_camk`.
- calibration: `calib.txt` or `poses/calib.txt`, line `Tr:` = T_cam_velo (3x4). The reference of
  the LiDAR is then T_velo0_velok = Tr^-1 P_k Tr; without a calibration file the poses are taken
  as the LiDAR's own.
- stamps: `times.txt` (seconds a line) when present, else synthetic 10 Hz (`k * 100 ms`), the
  Velodyne HDL-64 rate of KITTI. The clouds carry no per-point time (not deskewable).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datasets.errors import DatasetError
from datasets.pcd import read_pcd
from datasets.records import LidarScan, Trajectory
from datasets.trajectory_io import KITTI_PERIOD_NS, read_kitti, seconds_text_to_ns
from datasets.transforms import invert

_NUMBER = re.compile(r"(\d+)")


def read_kitti_bin(path) -> np.ndarray:
    """A KITTI Velodyne .bin (float32 x y z reflectance) -> structured array (N,)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"KITTI scan not found: {path}")
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % 4:
        raise DatasetError(f"{path}: {raw.size} floats is not a whole number of (x, y, z, reflectance) points")
    return raw.view([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4")]).reshape(-1).copy()


def _frame_number(path: Path) -> int:
    numbers = _NUMBER.findall(path.stem)
    if not numbers:
        raise DatasetError(f"{path}: frame file name carries no frame number")
    return int(numbers[-1])


def _numbered(paths) -> list[Path]:
    return sorted(paths, key=lambda p: (_frame_number(p), p.name))


def _find_clouds(root: Path) -> list[Path]:
    for pattern in ("clouds/*.pcd", "*.pcd", "velodyne/*.bin", "*.bin"):
        found = list(root.glob(pattern))
        if found:
            return _numbered(found)
    raise DatasetError(f"{root}: no clouds (looked for clouds/*.pcd, *.pcd, velodyne/*.bin, *.bin)")


def read_calib_tr(path) -> np.ndarray:
    """The `Tr:` line of a KITTI calib.txt -> T_cam_velo (4, 4)."""
    path = Path(path)
    for line_no, line in enumerate(path.read_text().splitlines(), 1):
        key, _, values = line.partition(":")
        if key.strip() in ("Tr", "Tr_velo_cam", "Tr_velo_to_cam"):
            try:
                numbers = np.array(values.split(), dtype=np.float64)
            except ValueError:
                numbers = np.zeros(0)
            if numbers.size != 12:
                raise DatasetError(f"{path}:{line_no}: Tr needs 12 numbers (3x4 row-major), got '{values.strip()}'")
            T = np.eye(4)
            T[:3, :] = numbers.reshape(3, 4)
            return T
    raise DatasetError(f"{path}: no 'Tr:' line (velodyne -> camera transform)")


def _read_poses(root: Path, count: int) -> np.ndarray | None:
    """(count, 4, 4) camera poses, or None when the folder has none."""
    for single in (root / "poses.txt", root / "poses" / "poses.txt"):
        if single.is_file():
            poses = read_kitti(single).poses
            break
    else:
        files = [p for p in (root / "poses").glob("*.txt") if _NUMBER.fullmatch(p.stem)]
        if not files:
            return None
        files = _numbered(files)
        poses = np.stack([read_kitti(p).poses[0] for p in files])  # one small file per frame
        numbers = [_frame_number(p) for p in files]
        if numbers != list(range(len(files))):
            missing = sorted(set(range(max(numbers) + 1)) - set(numbers))
            raise DatasetError(f"{root / 'poses'}: pose files are not numbered 0..{len(files) - 1}"
                               + (f" (missing {missing[0]}.txt)" if missing else ""))
    if poses.shape[0] != count:
        raise DatasetError(f"{root}: {count} clouds but {poses.shape[0]} poses")
    return poses


def _read_stamps(root: Path, count: int, period_ns: int) -> tuple[np.ndarray, str]:
    times = root / "times.txt"
    if times.is_file():
        texts = np.array(times.read_text().split(), dtype=str)
        if texts.size != count:
            raise DatasetError(f"{times}: {texts.size} stamps for {count} clouds")
        try:
            return seconds_text_to_ns(texts), "times.txt"
        except ValueError:
            raise DatasetError(f"{times}: stamps are not numbers") from None
    return np.arange(count, dtype=np.int64) * int(period_ns), f"synthetic {1e9 / period_ns:g} Hz"


@dataclass(frozen=True)
class KittiFrames:
    """A frame folder: cloud files in frame order, stamps, and the LiDAR reference poses.

    reference : Trajectory of T_lidar0_lidark (frame "velodyne_0"), or None without poses.
    T_cam_velo : (4, 4) from the calibration file, or None.
    """

    path: Path
    cloud_paths: list[Path]
    stamps_ns: np.ndarray
    stamp_source: str
    reference: Trajectory | None
    T_cam_velo: np.ndarray | None
    frame: str = "velodyne"

    def __len__(self) -> int:
        return len(self.cloud_paths)

    def scan(self, k: int) -> LidarScan:
        """Frame k as a LidarScan (points (N, 3) float64, no per-point time)."""
        path = self.cloud_paths[k]
        cloud = read_kitti_bin(path) if path.suffix == ".bin" else read_pcd(path)
        if not all(name in (cloud.dtype.names or ()) for name in "xyz"):
            raise DatasetError(f"{path}: cloud has no x, y, z fields")
        points = np.column_stack([cloud["x"], cloud["y"], cloud["z"]]).astype(np.float64)
        keep = np.isfinite(points).all(axis=1)
        intensity = None
        for name in ("intensity", "reflectance", "i"):
            if name in cloud.dtype.names:
                intensity = cloud[name][keep]
                break
        stamps = np.full(int(keep.sum()), self.stamps_ns[k], np.int64)
        return LidarScan(int(self.stamps_ns[k]), points[keep], stamps, self.frame, deskewable=False,
                         intensity=intensity)

    def scans(self):
        """Iterator over the frames as LidarScan, one file read at a time."""
        return (self.scan(k) for k in range(len(self)))


def read_kitti_frames(path, period_ns: int = KITTI_PERIOD_NS) -> KittiFrames:
    """Open a KITTI-style frame folder (see the module docstring for the layouts)."""
    root = Path(path)
    if not root.is_dir():
        raise DatasetError(f"KITTI frame folder not found: {root}")
    clouds = _find_clouds(root)
    stamps_ns, stamp_source = _read_stamps(root, len(clouds), period_ns)
    camera_poses = _read_poses(root, len(clouds))
    calib = next((p for p in (root / "calib.txt", root / "poses" / "calib.txt") if p.is_file()), None)
    T_cam_velo = read_calib_tr(calib) if calib is not None else None
    reference = None
    if camera_poses is not None:
        if T_cam_velo is not None:
            lidar_poses = invert(T_cam_velo) @ camera_poses @ T_cam_velo
        else:
            lidar_poses = camera_poses
        reference = Trajectory(stamps_ns, lidar_poses, "velodyne_0", "velodyne")
    return KittiFrames(root, clouds, stamps_ns, stamp_source, reference, T_cam_velo)
