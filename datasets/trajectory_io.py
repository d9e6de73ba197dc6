"""Trajectory files in and out (TUM, KITTI) and time association of two stamp sequences.

TUM: one pose a line, `timestamp tx ty tz qx qy qz qw` (seconds; quaternion in xyzw order). The
first line `# frame: <name>` names the body frame whose motion the file describes (base_link,
lidar_link...); a `# parent: <name>` line names the fixed frame the poses are in (odom, map...);
other `#` lines are comments.
Stamps are parsed from their decimal text straight into integer nanoseconds, so that
nanosecond stamps survive a write/read round trip exactly (a float64 of seconds since 1970 would
keep only ~0.2 us).

KITTI: one pose a line, the top 3x4 of `T_frame_body` row-major, no stamps.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from datasets.errors import DatasetError
from datasets.records import Trajectory
from datasets.transforms import from_xyz_quat_xyzw, to_xyz_quat_xyzw

KITTI_PERIOD_NS = 100_000_000  # 10 Hz, the KITTI Velodyne rate, when a pose file has no stamps
_FRAME_LINE = re.compile(r"^#\s*frame:\s*(\S+)\s*$")
_PARENT_LINE = re.compile(r"^#\s*parent:\s*(\S+)\s*$")


def _read_lines(path: Path, what: str) -> list[str]:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{what} file not found: {path}")
    try:
        return path.read_text().splitlines()
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{path}: not a text {what} file ({exc.reason} at byte {exc.start})") from None


def _data_rows(lines: list[str]) -> tuple[np.ndarray, list[str]]:
    """Line numbers (1-based) and text of the non-comment, non-empty lines."""
    numbered = [(i + 1, line) for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not numbered:
        return np.zeros(0, np.int64), []
    numbers, texts = zip(*numbered)
    return np.asarray(numbers), list(texts)


def _split_fields(path: Path, numbers: np.ndarray, texts: list[str], count: int, layout: str) -> np.ndarray:
    """(N, count) str fields; a line with another field count -> DatasetError naming the line."""
    fields = [text.replace(",", " ").split() for text in texts]
    lengths = np.fromiter((len(f) for f in fields), np.int64, len(fields))
    bad = np.flatnonzero(lengths != count)
    if bad.size:
        i = bad[0]
        raise DatasetError(f"{path}:{numbers[i]}: expected {count} numbers '{layout}', got {lengths[i]}")
    return np.asarray(fields, dtype=str).reshape(-1, count)


def _to_float(path: Path, numbers: np.ndarray, fields: np.ndarray, texts: list[str]) -> np.ndarray:
    try:
        return fields.astype(np.float64)
    except ValueError:
        pass
    for row, line_no, text in zip(fields, numbers, texts):  # only on failure: find the offending line
        try:
            row.astype(np.float64)
        except ValueError:
            raise DatasetError(f"{path}:{line_no}: not a number in '{text.strip()}'") from None
    raise DatasetError(f"{path}: not a number")


def _pose_table(path: Path, lines: list[str], what: str, count: int, layout: str):
    """Line numbers (N,), str fields (N, count) and float64 values (N, count) of a pose file's data lines."""
    numbers, texts = _data_rows(lines)
    if not texts:
        raise DatasetError(f"{path}: no poses in {what} file")
    fields = _split_fields(path, numbers, texts, count, layout)
    return numbers, fields, _to_float(path, numbers, fields, texts)


def seconds_text_to_ns(texts: np.ndarray) -> np.ndarray:
    """(N,) decimal second strings ('1317.123456789', '-0.5', '12') -> (N,) int64 ns, exactly.

    Digits beyond the ninth decimal are rounded half up. Exponent forms ('1.3e9') go through
    float64 (their precision is limited by the text anyway).
    """
    texts = np.asarray(texts, dtype=str)
    out = np.empty(texts.shape, np.int64)
    plain = np.char.count(np.char.lower(texts), "e") == 0
    if (~plain).any():
        out[~plain] = np.round(texts[~plain].astype(np.float64) * 1e9).astype(np.int64)
    t = texts[plain]
    if t.size:
        negative = np.char.startswith(t, "-")
        whole, _, frac = np.char.partition(np.char.lstrip(t, "+-"), ".").T
        whole = np.where(np.char.str_len(whole) == 0, "0", whole)
        frac10 = np.char.ljust(frac, 10, "0")
        nano = np.strings.slice(frac10, 0, 9).astype(np.int64)
        round_up = np.strings.slice(frac10, 9, 10) >= "5"
        ns = whole.astype(np.int64) * 1_000_000_000 + nano + round_up
        out[plain] = np.where(negative, -ns, ns)
    return out


def ns_to_seconds_text(stamps_ns: np.ndarray) -> np.ndarray:
    """(N,) int64 ns -> (N,) strings 'S.NNNNNNNNN' (exact)."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    magnitude = np.abs(stamps_ns)
    whole = (magnitude // 1_000_000_000).astype(str)
    frac = np.char.zfill((magnitude % 1_000_000_000).astype(str), 9)
    sign = np.where(stamps_ns < 0, "-", "")
    return np.char.add(np.char.add(np.char.add(sign, whole), "."), frac)


def _check_ascending(path: Path, numbers: np.ndarray, stamps_ns: np.ndarray) -> None:
    bad = np.flatnonzero(np.diff(stamps_ns) <= 0)
    if bad.size:
        i = bad[0] + 1
        raise DatasetError(f"{path}:{numbers[i]}: timestamp not after the previous line's (stamps must increase)")


def read_tum(path, default_frame: str = "odom", default_body: str = "base_link") -> Trajectory:
    """A TUM file -> Trajectory of the body named by its `# frame:` first line in the frame named by
    its `# parent:` line (else `default_body`, `default_frame`)."""
    path = Path(path)
    lines = _read_lines(path, "TUM")
    match = _FRAME_LINE.match(lines[0].strip()) if lines else None
    body = match.group(1) if match else default_body
    parents = [m.group(1) for m in map(_PARENT_LINE.match, (line.strip() for line in lines[:3])) if m]
    frame = parents[0] if parents else default_frame
    numbers, fields, values = _pose_table(path, lines, "TUM", 8, "timestamp tx ty tz qx qy qz qw")
    if not np.isfinite(values).all():
        i = np.flatnonzero(~np.isfinite(values).all(axis=1))[0]
        raise DatasetError(f"{path}:{numbers[i]}: non-finite value")
    values = values[:, 1:]
    stamps_ns = seconds_text_to_ns(fields[:, 0])
    _check_ascending(path, numbers, stamps_ns)
    norms = np.linalg.norm(values[:, 3:], axis=1)
    if (norms < 1e-9).any():
        i = np.flatnonzero(norms < 1e-9)[0]
        raise DatasetError(f"{path}:{numbers[i]}: zero quaternion")
    poses = from_xyz_quat_xyzw(values[:, :3], values[:, 3:] / norms[:, None])
    return Trajectory(stamps_ns, poses, frame, body)


def _write_text(path: Path, header: list[str], rows: np.ndarray) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    body = [" ".join(row) for row in rows.tolist()]
    path.write_text("\n".join(header + body) + "\n")


def write_tum(path, traj: Trajectory) -> None:
    """Write `traj` as TUM with first lines `# frame: <traj.body>`, `# parent: <traj.frame>`;
    stamps exact to the ns."""
    xyz, quat_xyzw = to_xyz_quat_xyzw(traj.poses)
    numbers = np.char.mod("%.9f", np.column_stack([xyz, quat_xyzw]))
    rows = np.column_stack([ns_to_seconds_text(traj.stamps_ns), numbers])
    _write_text(path, [f"# frame: {traj.body}", f"# parent: {traj.frame}", "# timestamp tx ty tz qx qy qz qw"], rows)


def read_kitti(path, stamps_ns: np.ndarray | None = None, frame: str = "odom",
               period_ns: int = KITTI_PERIOD_NS) -> Trajectory:
    """A KITTI pose file (3x4 row-major a line) -> Trajectory.

    stamps_ns : (N,) stamps of the poses; when None, synthetic `k * period_ns` (10 Hz by default).
    """
    path = Path(path)
    _, _, values = _pose_table(path, _read_lines(path, "KITTI"), "KITTI", 12,
                               "r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz")
    poses = np.tile(np.eye(4), (values.shape[0], 1, 1))
    poses[:, :3, :] = values.reshape(-1, 3, 4)
    if stamps_ns is None:
        stamps_ns = np.arange(values.shape[0], dtype=np.int64) * int(period_ns)
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    if stamps_ns.shape[0] != poses.shape[0]:
        raise DatasetError(f"{path}: {poses.shape[0]} poses but {stamps_ns.shape[0]} stamps given")
    return Trajectory(stamps_ns, poses, frame)


def write_kitti(path, traj: Trajectory) -> None:
    """Write the top 3x4 of each pose, row-major, one pose a line (stamps are not stored)."""
    rows = np.char.mod("%.12e", traj.poses[:, :3, :].reshape(-1, 12))
    _write_text(path, [], rows)


def associate(stamps_a_ns: np.ndarray, stamps_b_ns: np.ndarray, max_dt_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one nearest-neighbour association of two ascending stamp sequences.

    Each stamp of `a` takes its nearest stamp of `b` (the earlier one on a tie); pairs further
    apart than `max_dt_ns` are dropped; when several stamps of `a` take the same stamp of `b`,
    only the closest keeps it. Returns (idx_a (K,), idx_b (K,)) int64, ascending in both.
    """
    a = np.asarray(stamps_a_ns, dtype=np.int64).reshape(-1)
    b = np.asarray(stamps_b_ns, dtype=np.int64).reshape(-1)
    empty = np.zeros(0, np.int64)
    if a.size == 0 or b.size == 0:
        return empty, empty
    for name, s in (("stamps_a_ns", a), ("stamps_b_ns", b)):
        if (np.diff(s) < 0).any():
            raise DatasetError(f"associate: {name} must be ascending")
    upper = np.clip(np.searchsorted(b, a, side="left"), 0, b.size - 1)
    lower = np.clip(upper - 1, 0, b.size - 1)
    dt_upper = np.abs(b[upper] - a)
    dt_lower = np.abs(a - b[lower])
    idx_b = np.where(dt_lower <= dt_upper, lower, upper)
    dt = np.minimum(dt_lower, dt_upper)
    idx_a = np.flatnonzero(dt <= max_dt_ns)
    idx_b, dt = idx_b[idx_a], dt[idx_a]
    # One-to-one: per stamp of b keep the closest a (lexsort: last key is primary).
    order = np.lexsort((idx_a, dt, idx_b))
    first = np.ones(order.size, bool)
    first[1:] = idx_b[order][1:] != idx_b[order][:-1]
    keep = np.sort(order[first])
    return idx_a[keep], idx_b[keep]
