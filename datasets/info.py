"""What is in a recording: the report behind `orchard-info`.

`describe(path)` returns one JSON-friendly dict (topic names, message types and field names
spelled as in the input); `render(report)` turns it into indented lines for a person.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from datasets.carmen import is_carmen_log
from datasets.errors import DatasetError
from datasets.transforms import make_T, to_xyz_quat_xyzw

_GRAVITY_SAMPLES = 200  # IMU messages averaged for the gravity check


def _topic_entry(kind: str | None, msgtype: str, count: int, first_ns: int, last_ns: int) -> dict:
    """Type, kind, count, mean rate (None below two messages) and time span of one topic."""
    duration_s = (last_ns - first_ns) / 1e9
    rate = (count - 1) / duration_s if count > 1 and duration_s > 0 else None
    return {"msgtype": msgtype, "kind": kind, "count": count,
            "rate_hz": None if rate is None else round(rate, 4), "duration_s": round(duration_s, 6)}


def _first_message(bag, topic: str):
    first = bag.first_messages(topic, 1)
    return first[0][1] if first else None


def _returns(msg) -> int:
    """Points of the cloud with a return: finite and not at the origin (an organised cloud pads the
    beams without one with NaN or zeros; the reader drops them)."""
    from datasets.pointcloud import structured_points

    cloud = structured_points(msg)
    xyz = np.stack([cloud["x"], cloud["y"], cloud["z"]], axis=1).astype(np.float64)
    return int((np.isfinite(xyz).all(axis=1) & xyz.any(axis=1)).sum())


def _lidar_details(bag, topic: str) -> dict:
    from datasets.pointcloud import TIME_FIELDS, TYPE_NAMES, detect_time_field, field_names

    msg = _first_message(bag, topic)
    if msg is None:
        return {}
    field = detect_time_field(msg)
    names = field_names(msg)
    candidate = next((name for name in TIME_FIELDS if name in names), None)
    if field is not None:
        convention = field.convention
        if bag.header_stamp_at(topic) == "end":  # offsets counted from the start, the header at the end
            convention += " (counted from the sweep's start: the header stamp lies at its end, as the log times tell)"
    elif candidate is not None:
        convention = "unrecognised: values fit neither the header stamp nor offsets from it (scans cannot be deskewed)"
    else:
        convention = "none (scans cannot be deskewed)"
    return {
        "frame": msg.header.frame_id,
        "fields": names,
        "field_types": {f.name: TYPE_NAMES.get(int(f.datatype), str(f.datatype)) for f in msg.fields},
        "points_per_scan": int(msg.width) * int(msg.height),
        "rows": int(msg.height),
        "returns_per_scan": _returns(msg),
        "time_field": field.name if field else candidate,
        "time_convention": convention,
        "deskewable": field is not None,
    }


def _imu_details(bag, topic: str) -> dict:
    from datasets.messages import gravity_check, imu_to_record

    first = bag.first_messages(topic, _GRAVITY_SAMPLES)
    if not first:
        return {}
    try:
        accel = np.array([imu_to_record(m).accel for _, m in first])
    except DatasetError as exc:  # an orientation-only IMU, or one without a gyro: said, not fatal here
        return {"frame": first[0][1].header.frame_id, "samples": len(first), "gravity": str(exc)}
    check = gravity_check(accel)
    frame = first[0][1].header.frame_id
    _, quat = to_xyz_quat_xyzw(make_T(check.R_rep145_imu, np.zeros(3)))
    return {
        "frame": frame,
        "gravity_axis": check.axis,
        "gravity_mps2": round(check.magnitude_mps2, 4),
        "gravity_alignment": round(check.alignment, 4),
        "rep145": check.rep145,
        # the axis-aligned rotation that would put gravity on +z, for the user to pass explicitly
        "rotation_to_rep145_xyzw": [round(float(v), 9) for v in quat],
        "gravity": check.describe(_mount_turning_up(bag, frame, accel.mean(axis=0))),
        "samples": len(first),
    }


def _mount_turning_up(bag, frame: str, accel_mean: np.ndarray, base: str = "base_link") -> str | None:
    """'base_link -> FRAME' where the bag's static transforms hold that mount and it turns the IMU's
    mean specific force to within 30 deg of the base's +z; else None."""
    tf = bag.static_transforms()
    if frame == base or not (tf.has(frame) and tf.has(base)):
        return None
    try:
        up = tf.lookup(base, frame)[:3, :3] @ accel_mean
    except DatasetError:
        return None
    return f"{base} -> {frame}" if up[2] > np.cos(np.radians(30.0)) * np.linalg.norm(up) else None


def _frame_details(bag, topic: str) -> dict:
    msg = _first_message(bag, topic)
    if msg is None:
        return {}
    out = {"frame": msg.header.frame_id}
    if hasattr(msg, "child_frame_id"):
        out["child_frame"] = msg.child_frame_id
    if hasattr(msg, "ranges"):
        out.update(_beam_details(bag, topic, msg))
    return out


def _beam_details(bag, topic: str, msg) -> dict:
    """Beams and field of view (|angle_max - angle_min|, its sense) of the first scan with any beam
    among the first _GRAVITY_SAMPLES (a driver's first scan may be empty)."""
    first_empty = not len(msg.ranges)
    if first_empty:
        msg = next((m for _, m in bag.first_messages(topic, _GRAVITY_SAMPLES) if len(m.ranges)), msg)
    beams = len(msg.ranges)
    out = {"beams": beams, "fov_deg": round(float(np.degrees(abs(msg.angle_increment) * max(beams - 1, 0))), 3),
           "sense": "clockwise" if msg.angle_increment < 0 else "counter-clockwise"}
    if first_empty and beams:
        out["first_scan_empty"] = True
    return out


def _static_transforms(tree) -> list[dict]:
    out = []
    for tr in tree.transforms:
        xyz, quat = to_xyz_quat_xyzw(tr.T_parent_child)
        out.append({"parent": tr.parent, "child": tr.child,
                    "translation_m": [round(float(v), 9) for v in xyz],
                    "quaternion_xyzw": [round(float(v), 9) for v in quat]})
    return out


def describe_bag(path: Path) -> dict:
    """Report of a ROS 1 or ROS 2 bag."""
    from datasets.bags import BagReader

    with BagReader(path) as bag:
        if not bag.topics or not any(t.count for t in bag.topics.values()):
            raise DatasetError(f"{path}: bag holds no messages")
        usable = [name for name, info in bag.topics.items() if bag.kind_of(name) and info.count]
        if not usable:
            found = ", ".join(f"{t.name} ({t.msgtype})" for t in bag.topics.values())
            unread = "".join(f": {line}" for line in bag.unread_lidar()[:1])
            raise DatasetError(f"{path}: no usable topics (LiDAR, IMU, odometry, scans, poses, GNSS or TF); found {found}{unread}")
        spans = bag.time_spans_ns()
        topics: dict[str, Any] = {}
        for name, info in bag.topics.items():
            first_ns, last_ns = spans.get(name, (bag.start_ns, bag.start_ns))
            kind = bag.kind_of(name)
            entry = _topic_entry(kind, info.msgtype, info.count, first_ns, last_ns)
            if info.count and kind == "lidar":
                entry.update(_lidar_details(bag, name))
            elif info.count and kind == "imu":
                entry.update(_imu_details(bag, name))
            elif info.count and kind in ("odom", "scan", "pose", "fix"):
                entry.update(_frame_details(bag, name))
            topics[name] = entry
        if bag.ros1:
            fmt = "ROS 1 bag"
        else:
            fmt = "ROS 2 bag (mcap)" if _is_mcap(path) else "ROS 2 bag (sqlite3)"
        return {
            "path": str(path), "format": fmt,
            "start_ns": bag.start_ns, "end_ns": bag.end_ns, "duration_s": round(bag.duration_s, 6),
            "message_count": sum(t.count for t in bag.topics.values()),
            "topics": topics,
            "static_transforms": _static_transforms(bag.static_transforms()),
            "notes": list(bag.notes) + bag.unread_lidar() + bag.sweep_notes,
        }


def _is_mcap(path: Path) -> bool:
    return path.suffix == ".mcap" or (path.is_dir() and any(path.glob("*.mcap")))


def describe(path: str | Path) -> dict:
    """Report of any supported input: ROS 1 .bag, ROS 2 bag folder/.db3/.mcap, CARMEN log, KITTI/PCD folder,
    EuRoC sequence folder."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file or folder")
    if path.is_file() and is_carmen_log(path):
        return describe_carmen(path)
    if _is_frame_folder(path):
        return describe_frames(path)
    if _reader_module("euroc", "EuRoC sequence folders").is_euroc_folder(path):
        return describe_euroc(path)
    _refuse_other_inputs(path)
    return describe_bag(path)


POSE_GRAPH_SUFFIXES = (".g2o", ".graph", ".toro")


def _refuse_other_inputs(path: Path) -> None:
    """What is not a bag but is often given: a folder of CARMEN logs, a pose-graph file."""
    if path.is_file() and path.suffix.lower() in POSE_GRAPH_SUFFIXES:
        raise DatasetError(f"{path}: a pose graph, not a bag or log: orchard-posegraph reads it")
    if not path.is_dir() or any(path.glob("*.db3")) or any(path.glob("*.mcap")) or (path / "metadata.yaml").exists():
        return
    logs = sorted(p.name for p in path.iterdir() if p.is_file() and is_carmen_log(p))
    if logs:
        raise DatasetError(f"{path}: a folder of CARMEN logs ({', '.join(logs)}), not a bag: give orchard-info one of them")
    graphs = sorted(p.name for p in path.iterdir() if p.is_file() and p.suffix.lower() in POSE_GRAPH_SUFFIXES)
    if graphs:
        raise DatasetError(f"{path}: a folder of pose graphs ({', '.join(graphs)}), not a bag: orchard-posegraph reads "
                           "each of them")


def _fmt(value, digits: int = 4) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _points_text(entry: dict) -> str:
    """'15806 points', or for a cloud with padding '28624 points (16 rows of 1789), 15806 with a return'."""
    total, rows, returns = entry["points_per_scan"], entry.get("rows", 1), entry.get("returns_per_scan")
    text = f"{total} points" + (f" ({rows} rows of {total // rows})" if rows > 1 else "")
    return text + (f", {returns} with a return" if returns is not None and returns != total else "")


def _details(entry: dict) -> list[str]:
    """One line per detail of a topic: frame, LiDAR fields and time convention, gravity check, beams."""
    lines = []
    if entry.get("frame"):
        lines.append(f"frame {entry['frame']}" + (f", child {entry['child_frame']}" if entry.get("child_frame") else ""))
    elif entry.get("frame") == "":
        lines.append("frame none (header.frame_id is empty): /tf_static cannot place it")
    if "fields" in entry:
        lines.append(_points_text(entry) + ", fields " + " ".join(entry["fields"]))
        lines.append(f"per-point time '{entry['time_field']}': {entry['time_convention']}" if entry["time_field"]
                     else f"per-point time: {entry['time_convention']}")
    if "gravity" in entry:
        lines.append(entry["gravity"])
    if "beams" in entry:
        lines.append(_beams_text(entry))
    return lines


def _beams_text(entry: dict) -> str:
    """'681 beams over 240 deg', ', clockwise' for a negative angle_increment (an upside-down laser)."""
    text = f"{entry['beams']} beams" + (f" over {entry['fov_deg']:g} deg" if "fov_deg" in entry else "")
    if entry.get("sense") == "clockwise":
        text += ", clockwise (negative angle_increment: mounted upside down?)"
    return text + ("; the first scan has none" if entry.get("first_scan_empty") else "")


class _IndentedLines:
    """(indent, text, style) lines, wrapped at the console's width with a hanging indent, never cut."""

    def __init__(self, lines: list[tuple[int, str, str]]):
        self.lines = lines

    def __rich_console__(self, console, options):
        import textwrap

        from rich.text import Text

        for indent, text, style in self.lines:
            for line in textwrap.wrap(text, width=options.max_width, initial_indent=" " * indent,
                                      subsequent_indent=" " * (indent + 2), break_on_hyphens=False):
                yield Text(line, style=style)


def render(report: dict):
    """A rich renderable of a `describe` report: a line per topic, its details indented below it.

    Lines rather than a table, so that at 80 columns and in a pipe nothing is cut: long lines wrap.
    """
    title = f"{report['path']} — {report['format']}, {_fmt(report.get('duration_s'))} s"
    if "message_count" in report:
        title += f", {report['message_count']} messages"
    lines = [(0, title, "bold")]
    for name, entry in report["topics"].items():
        lines.append((2, f"{name}  {entry['msgtype']}", "bold"))
        count = entry["count"]
        lines.append((4, f"{count} message{'' if count == 1 else 's'}, {_fmt(entry.get('rate_hz'))} Hz, "
                         f"{_fmt(entry.get('duration_s'))} s", ""))
        lines.extend((4, line, "") for line in _details(entry))
    statics = report.get("static_transforms") or []
    lines.append((0, "static transforms (T_parent_child: translation m x y z, quaternion x y z w)" if statics
                  else "no static transforms", "bold"))
    for tr in statics:
        lines.append((2, f"{tr['parent']} -> {tr['child']}", ""))
        lines.append((4, "translation " + " ".join(f"{v:.6g}" for v in tr["translation_m"])
                      + ", quaternion " + " ".join(f"{v:.6g}" for v in tr["quaternion_xyzw"]), ""))
    lines.extend((0, f"note: {note}", "") for note in report.get("notes") or [])
    return _IndentedLines(lines)


# --- Logs and frame folders -------------------------------------------------------------------

def _is_frame_folder(path: Path) -> bool:
    if not path.is_dir() or (path / "metadata.yaml").exists():
        return False
    return any(path.glob("*.pcd")) or any(path.glob("clouds/*.pcd")) or any(path.glob("*.bin")) or any(path.glob("velodyne/*.bin"))


def _series_entry(kind: str, msgtype: str, stamps_ns: np.ndarray, extra: dict | None = None) -> dict:
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    count = int(stamps_ns.shape[0])
    first, last = (int(stamps_ns.min()), int(stamps_ns.max())) if count else (0, 0)
    entry = _topic_entry(kind, msgtype, count, first, last)
    entry.update(extra or {})
    return entry


def _series_report(path: Path, fmt: str, time_source: str, stamps_ns, topics: dict, statics: list,
                   notes: list) -> dict:
    """The report of a log or frame folder (topics from `_series_entry`, stamps_ns (N,) of every record)."""
    stamps_ns = np.asarray(stamps_ns)
    start_ns, end_ns = int(stamps_ns.min()), int(stamps_ns.max())
    return {"path": str(path), "format": fmt, "time_source": time_source,
            "start_ns": start_ns, "end_ns": end_ns, "duration_s": round((end_ns - start_ns) / 1e9, 6),
            "message_count": int(sum(e["count"] for e in topics.values())), "topics": topics,
            "static_transforms": statics, "notes": notes}


def _reader_module(name: str, what: str):
    import importlib

    try:
        return importlib.import_module(f"datasets.{name}")
    except ModuleNotFoundError:
        raise DatasetError(f"reading {what} needs datasets.{name}, which this installation lacks") from None


def describe_carmen(path: Path) -> dict:
    """Report of a CARMEN log: front and rear laser scans and wheel odometry as series."""
    carmen = _reader_module("carmen", "CARMEN logs")
    log = carmen.read_carmen(path)
    topics = {}
    for name, scans in (("front_laser", log.scans), ("rear_laser", log.rear_scans)):
        if scans:
            beams = next((s.ranges_m.shape[0] for s in scans if s.ranges_m.shape[0]), 0)  # the first with any
            extra = {"frame": scans[0].frame, "beams": int(beams)}
            if beams and not scans[0].ranges_m.shape[0]:
                extra["first_scan_empty"] = True
            topics[name] = _series_entry("scan", "LaserScan2D", [s.stamp_ns for s in scans], extra)
    if log.odometry:
        topics["odometry"] = _series_entry("odom", "WheelOdometry", [o.stamp_ns for o in log.odometry],
                                           {"frame": log.odometry[0].frame})
    if not topics:
        raise DatasetError(f"{path}: CARMEN log holds no laser or odometry records")
    stamps = np.concatenate([[r.stamp_ns for r in series] for series in (log.scans, log.rear_scans, log.odometry) if series])
    notes = [f"skipped {count} {kind} lines" for kind, count in sorted(log.skipped.items())]
    return _series_report(path, "CARMEN log", log.timestamp_source, stamps, topics, [], notes)


def describe_frames(path: Path) -> dict:
    """Report of a KITTI/PCD frame folder: the clouds (fields of the first) and the reference poses."""
    kitti = _reader_module("kitti", "KITTI/PCD frame folders")
    frames = kitti.read_kitti_frames(path)
    if len(frames) == 0:
        raise DatasetError(f"{path}: frame folder holds no clouds")
    first = frames.cloud_paths[0]
    cloud = kitti.read_kitti_bin(first) if first.suffix == ".bin" else kitti.read_pcd(first)
    names = list(cloud.dtype.names or ())
    clouds = _series_entry("lidar", "KITTI bin" if first.suffix == ".bin" else "PCD", frames.stamps_ns, {
        "frame": frames.frame, "fields": names,
        "field_types": {n: cloud.dtype[n].base.name for n in names},
        "points_per_scan": int(cloud.shape[0]), "time_field": None,
        "time_convention": "none (scans cannot be deskewed)", "deskewable": False,
    })
    topics = {"clouds": clouds}
    if frames.reference is not None:
        topics["poses"] = _series_entry("pose", "KITTI poses", frames.reference.stamps_ns,
                                        {"frame": frames.reference.frame})
    statics = []
    if frames.T_cam_velo is not None:
        from datasets.records import StaticTransform
        from datasets.tf import TfTree

        statics = _static_transforms(TfTree([StaticTransform("camera", frames.frame, frames.T_cam_velo)]))
    return _series_report(path, "KITTI/PCD frame folder", frames.stamp_source, frames.stamps_ns, topics, statics,
                          [f"frame stamps: {frames.stamp_source}"])


def describe_euroc(path: Path) -> dict:
    """Report of a EuRoC sequence folder: the IMU (with its gravity check) and the ground truth as series."""
    from datasets.messages import gravity_check

    sequence = _reader_module("euroc", "EuRoC sequence folders").read_euroc(path)
    imu = sequence.imu
    check = gravity_check(imu.accel_mps2[:_GRAVITY_SAMPLES])
    topics = {"imu0": _series_entry("imu", "EuRoC IMU csv", imu.stamps_ns, {
        "frame": imu.frame, "gravity_axis": check.axis, "gravity_mps2": round(check.magnitude_mps2, 4),
        "gravity_alignment": round(check.alignment, 4), "rep145": check.rep145, "gravity": check.describe(),
        "samples": int(min(imu.stamps_ns.size, _GRAVITY_SAMPLES))})}
    stamps = [imu.stamps_ns]
    if sequence.ground_truth is not None:
        reference = sequence.ground_truth.trajectory
        topics["ground_truth"] = _series_entry("pose", "EuRoC ground truth csv", reference.stamps_ns,
                                               {"frame": reference.frame, "child_frame": reference.body})
        stamps.append(reference.stamps_ns)
    notes = [] if sequence.noise is not None else ["no IMU sensor.yaml: noise densities unknown"]
    if sequence.noise is not None:
        n = sequence.noise
        notes.append(f"IMU noise (sensor.yaml): gyro {n.gyro_noise_density:g} rad/s/sqrt(Hz), accel "
                     f"{n.accel_noise_density:g} m/s^2/sqrt(Hz), rate {n.rate_hz:g} Hz")
    return _series_report(path, "EuRoC sequence folder", "csv stamps", np.concatenate(stamps), topics, [], notes)
