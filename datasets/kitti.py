"""KITTI-style frame folders: one LiDAR cloud per frame (PCD or KITTI .bin) and per-frame poses.

Layout (the first that exists wins):
- clouds: `clouds/*.pcd`, `*.pcd`, `velodyne/*.bin`, `*.bin`; frames sorted by the number in
  the file name (`2.pcd` before `10.pcd`, `000060.bin` is frame 60). The numbers must be
  contiguous but may start anywhere (a segment cut out of a sequence: 60..100).
- poses: `poses/<k>.txt` (one pose each, numbered like the clouds or from 0) or one file
  `poses.txt` / `poses/poses.txt` (KITTI odometry: one pose a line). A pose is 12 numbers (3x4
  row-major, KITTI's) or 16 (4x4 homogeneous, last row 0 0 0 1). A single file with as many
  lines as the clouds holds their poses; a longer one is the whole sequence's, and the lines of
  the clouds' frame numbers are taken. KITTI poses are of the left camera, `T_cam0_camk`.
- calibration: `calib.txt` or `poses/calib.txt`, line `Tr:` = T_cam_velo (3x4). The reference of
  the LiDAR is then T_velo0_velok = Tr^-1 P_0^-1 P_k Tr; without a calibration file the poses are
  taken as the LiDAR's own. The reference starts at the identity at the first cloud.
- stamps: `times.txt` (seconds a line; one per cloud, or the whole sequence's as for poses) when
  present, else synthetic 10 Hz (`k * 100 ms` from the first cloud), the Velodyne HDL-64 rate of
  KITTI. The clouds carry no per-point time (not deskewable).
"""

from __future__ import annotations

import re
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datasets.errors import DatasetError
from datasets.pcd import read_pcd
from datasets.records import LidarScan, Trajectory
from datasets.trajectory_io import KITTI_PERIOD_NS, seconds_text_to_ns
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


def _contiguous(paths, what: str) -> list[Path]:
    """Paths sorted by frame number; DatasetError for two files of one frame or a gap."""
    paths = _numbered(paths)
    numbers = [_frame_number(p) for p in paths]
    for (a, na), (b, nb) in zip(zip(paths, numbers), zip(paths[1:], numbers[1:])):
        if na == nb:
            raise DatasetError(f"{a.parent}: two {what} files for frame {na}: {a.name} and {b.name}")
        if nb != na + 1:
            gap = f"frame {na + 1}" if nb == na + 2 else f"frames {na + 1}..{nb - 1}"
            raise DatasetError(f"{a.parent}: {what} files are not numbered contiguously: {gap} missing "
                               f"between {a.name} and {b.name}")
    return paths


def _find_clouds(root: Path) -> list[Path]:
    for pattern in ("clouds/*.pcd", "*.pcd", "velodyne/*.bin", "*.bin"):
        found = list(root.glob(pattern))
        if found:
            return _contiguous(found, "cloud")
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


def _pose_matrix(values: np.ndarray, where: str) -> np.ndarray:
    """12 numbers (3x4 row-major) or 16 (4x4) -> (4, 4)."""
    T = np.eye(4)
    if values.size == 12:
        T[:3, :] = values.reshape(3, 4)
    elif values.size == 16:
        T = values.reshape(4, 4)
        if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
            raise DatasetError(f"{where}: a 4x4 pose's last row must be 0 0 0 1, got {' '.join(f'{v:g}' for v in T[3])}")
    else:
        raise DatasetError(f"{where}: a pose is 12 numbers (3x4 row-major) or 16 (4x4), got {values.size}")
    return T


def _numbers(text: str, where: str) -> np.ndarray:
    try:
        return np.array(text.replace(",", " ").split(), dtype=np.float64)
    except ValueError:
        raise DatasetError(f"{where}: not a number in '{text.strip()[:60]}'") from None


def _read_pose_lines(path: Path) -> np.ndarray:
    """A pose file with one pose (12 or 16 numbers) a line -> (N, 4, 4)."""
    rows = [(k, line) for k, line in enumerate(path.read_text().splitlines(), 1)
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise DatasetError(f"{path}: no poses")
    return np.stack([_pose_matrix(_numbers(line, f"{path}:{k}"), f"{path}:{k}") for k, line in rows])


def _sequence_rows(values: np.ndarray, numbers: list[int], what: str, where: Path) -> np.ndarray:
    """The rows of the clouds' frames: all of them when there is one a cloud, else (a whole
    sequence's file) those at the clouds' frame numbers."""
    if len(values) == len(numbers):
        return values
    if len(values) > numbers[-1]:
        return values[numbers[0]:numbers[-1] + 1]
    raise DatasetError(f"{where}: {len(numbers)} clouds (frames {numbers[0]}..{numbers[-1]}) but {len(values)} {what}")


def _read_poses(root: Path, numbers: list[int]) -> np.ndarray | None:
    """(count, 4, 4) camera poses of the frames `numbers`, or None when the folder has none."""
    for single in (root / "poses.txt", root / "poses" / "poses.txt"):
        if single.is_file():
            return _sequence_rows(_read_pose_lines(single), numbers, "poses", single)
    files = [p for p in (root / "poses").glob("*.txt") if _NUMBER.fullmatch(p.stem)]
    if not files:
        return None
    files = _contiguous(files, "pose")
    first = _frame_number(files[0])
    if len(files) != len(numbers):
        raise DatasetError(f"{root}: {len(numbers)} clouds but {len(files)} poses")
    if first not in (numbers[0], 0):
        raise DatasetError(f"{root / 'poses'}: pose files start at frame {first}, the clouds at {numbers[0]}")
    return np.stack([_pose_matrix(_numbers(p.read_text(), str(p)), str(p)) for p in files])  # one small file per frame


def _read_stamps(root: Path, numbers: list[int], period_ns: int) -> tuple[np.ndarray, str]:
    times = root / "times.txt"
    if times.is_file():
        texts = np.array(times.read_text().split(), dtype=str)
        try:
            stamps = seconds_text_to_ns(texts)
        except ValueError:
            raise DatasetError(f"{times}: stamps are not numbers") from None
        stamps = _sequence_rows(stamps, numbers, "stamps", times)
        if (np.diff(stamps) <= 0).any():
            k = int(np.flatnonzero(np.diff(stamps) <= 0)[0])
            raise DatasetError(f"{times}: stamps must increase (frame {numbers[k + 1]} is not after frame {numbers[k]})")
        return stamps, "times.txt"
    return np.arange(len(numbers), dtype=np.int64) * int(period_ns), f"synthetic {1e9 / period_ns:g} Hz"


@dataclass(frozen=True)
class KittiFrames:
    """A frame folder: cloud files in frame order, stamps, and the LiDAR reference poses.

    reference : Trajectory of T_lidar0_lidark (frame "velodyne_0", identity at the first cloud), or
        None without poses.
    T_cam_velo : (4, 4) from the calibration file, or None.
    """

    path: Path
    cloud_paths: list[Path]
    stamps_ns: np.ndarray
    stamp_source: str
    reference: Trajectory | None
    T_cam_velo: np.ndarray | None
    first_number: int = 0        # frame number of the first cloud (a segment may start anywhere)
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
    numbers = [_frame_number(p) for p in clouds]
    stamps_ns, stamp_source = _read_stamps(root, numbers, period_ns)
    camera_poses = _read_poses(root, numbers)
    calib = next((p for p in (root / "calib.txt", root / "poses" / "calib.txt") if p.is_file()), None)
    T_cam_velo = read_calib_tr(calib) if calib is not None else None
    reference = None
    if camera_poses is not None:
        camera_poses = invert(camera_poses[0]) @ camera_poses  # a segment's poses start where it starts
        if T_cam_velo is not None:
            lidar_poses = invert(T_cam_velo) @ camera_poses @ T_cam_velo
        else:
            lidar_poses = camera_poses
        reference = Trajectory(stamps_ns, lidar_poses, "velodyne_0", "velodyne")
    return KittiFrames(root, clouds, stamps_ns, stamp_source, reference, T_cam_velo, numbers[0])


def is_frame_folder(path) -> bool:
    """A folder holding clouds in one of the layouts above, and not a ROS 2 bag."""
    root = Path(path)
    return root.is_dir() and not (root / "metadata.yaml").is_file() and any(
        next(root.glob(pattern), None) is not None for pattern in ("clouds/*.pcd", "*.pcd", "velodyne/*.bin", "*.bin"))


@contextmanager
def frames_as_bag(path, topic: str = "/points"):
    """The frame folder `path` as a temporary ROS 2 bag for the odometry (one PointCloud2 a frame, no
    per-point time): yields (bag folder, the reference Trajectory or None); removed afterwards."""
    from datasets.bag_writer import BagWriter

    frames = read_kitti_frames(path)
    with tempfile.TemporaryDirectory(prefix="orchard-frames-") as tmp:
        bag = Path(tmp) / "bag"
        with BagWriter(bag, fmt="ros2", lidar_layout="velodyne") as writer:
            for k in range(len(frames)):
                writer.write(topic, frames.scan(k))
        yield bag, frames.reference
