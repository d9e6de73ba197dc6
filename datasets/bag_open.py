"""Opening a bag for reading: the format from the path (ROS 1 `.bag`, ROS 2 bag folder, `.db3`,
`.mcap`), other folders and files refused with what they are, and every failure of rosbags as one
line. A ROS 1 bag whose index is damaged or missing is opened with its index rebuilt
(`datasets.ros1_recovery`)."""

from __future__ import annotations

from pathlib import Path

from datasets.bag_damage import definition_problem, mcap_open_problem, missing_from_storage, sqlite_open_problem
from datasets.errors import DatasetError
from datasets.ros1_recovery import open_ros1, starts_with_ros1_magic
from datasets.rosbags_errors import one_line, reader_errors


def open_bag(path: Path):
    """(an open AnyReader on `path`, a note on what opening it took or None)."""
    if not path.exists():
        raise DatasetError(f"{path}: no such file or folder")
    from rosbags.highlevel import AnyReader

    errors = reader_errors()
    if path.is_file() and path.suffix != ".bag" and starts_with_ros1_magic(path):
        # rosbags picks the ROS version by suffix (a recorder's leftover `x.bag.active`, say)
        raise DatasetError(f"{path}: a ROS 1 bag without the .bag suffix; rename it to end in .bag")
    if path.is_file() and path.suffix == ".bag":
        return open_ros1(path)

    if path.name == "metadata.yaml":
        path = path.parent
    if path.is_file() and path.suffix not in (".db3", ".mcap"):
        from datasets.carmen import is_carmen_log

        if is_carmen_log(path):
            raise DatasetError(f"{path}: not a bag but, by its name, a CARMEN log: orchard-map (alone), orchard-localize, "
                               "orchard-info and orchard-replay read it")
        raise DatasetError(f"{path}: not a bag (expected a ROS 1 .bag, a ROS 2 bag folder, .db3 or .mcap)")
    target = _ros2_target(path)
    try:
        reader = AnyReader([target], default_typestore=_HumbleTypes())
        reader.open()
    except errors as exc:
        raise DatasetError(f"{path}: cannot read as a ROS 2 bag: {_ros2_problem(exc, target)}") from None
    missing = missing_from_storage(reader.readers[0])
    if missing:
        reader.close()
        raise DatasetError(f"{path}: {missing}")
    return reader, None


def split_part_note(path: Path) -> str | None:
    """A line when `path` is one storage file of a bag split over several (its folder's metadata.yaml
    lists them): read alone, the other files' messages, and often the mounts, are not there."""
    metadata = path.parent / "metadata.yaml"
    if not path.is_file() or not metadata.is_file():
        return None
    import yaml

    try:
        files = yaml.safe_load(metadata.read_text())["rosbag2_bagfile_information"]["relative_file_paths"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None
    names = [Path(str(f)).name for f in files or []]
    if len(names) < 2 or path.name not in names:
        return None
    return (f"{path.name} is file {names.index(path.name) + 1} of the {len(names)} of the bag {path.parent}: "
            "give the folder to read the whole recording")


class _HumbleTypes:
    """The types AnyReader falls back on for a ROS 2 bag that stores no message definitions (before
    Iron): ROS 2 Humble's typestore, built only for such a bag (0.1-0.2 s that others never need)."""

    @property
    def fielddefs(self):
        from rosbags.typesys import Stores, get_typestore

        return get_typestore(Stores.ROS2_HUMBLE).fielddefs


def _ros2_target(path: Path) -> Path:
    """The path AnyReader should open for a ROS 2 input."""
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return path
        storage = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
        if len(storage) == 1:
            return storage[0]
        if not storage:
            _refuse_other_folder(path)
            raise DatasetError(f"{path}: not a ROS 2 bag folder (no metadata.yaml, .db3 or .mcap inside)")
        raise DatasetError(f"{path}: no metadata.yaml and several storage files ({', '.join(p.name for p in storage)})")
    return path


def _storage_damage(exc: BaseException, target: Path, text: str) -> str | None:
    """The damaged part of a ROS 2 bag's storage file, in words (datasets.bag_damage), where rosbags'
    `text` says only that a file does not read."""
    found = mcap_open_problem(exc)
    if found or "malformed" not in text:
        return found
    for path in sorted(target.glob("*.db3")) if target.is_dir() else [target]:
        found = sqlite_open_problem(path, exc)
        if found:
            return found
    return None


def _refuse_other_folder(path: Path) -> None:
    """DatasetError naming the kind of a folder other commands read (EuRoC: orchard-info and
    orchard-calibrate; KITTI/PCD frames: orchard-odometry, orchard-map and orchard-info)."""
    from datasets.euroc import is_euroc_folder
    from datasets.kitti import is_frame_folder

    if is_euroc_folder(path):
        raise DatasetError(f"{path}: an EuRoC sequence folder (IMU and ground truth, no LiDAR or laser scans), not a bag")
    if is_frame_folder(path):
        raise DatasetError(f"{path}: a KITTI/PCD frame folder, not a bag (orchard-odometry, orchard-map and orchard-info read it)")
    # a results folder of orchard-sim (bag/ or orchard.bag inside), or a folder of recordings
    inside = sorted(p for p in path.iterdir() if (p / "metadata.yaml").is_file() or p.suffix == ".bag" and p.is_file())
    if inside:
        names = ", ".join(str(p) for p in inside[:3]) + (", ..." if len(inside) > 3 else "")
        what = "a bag" if len(inside) == 1 else f"{len(inside)} bags"
        raise DatasetError(f"{path}: a folder holding {what}, not a bag itself: {names}")


def _ros2_problem(exc: BaseException, target: Path) -> str:
    from rosbags.rosbag2 import Reader

    text = definition_problem(one_line(exc), lambda: Reader(target))
    if "end magic" in text:
        return f"truncated MCAP file ({text})"
    damage = _storage_damage(exc, target, text)
    if damage:
        return damage
    if "malformed" in text:
        return f"truncated or corrupt sqlite3 database ({text})"
    if "not a database" in text or "File magic is invalid" in text:
        return f"not a bag file ({text})"
    return text
