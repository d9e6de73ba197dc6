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

import locale
import re
from pathlib import Path

import numpy as np

from datasets.atomic_write import written_atomically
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


TUM_LAYOUT = "timestamp tx ty tz qx qy qz qw"
_TUM_BLOCK_BYTES = 1 << 18  # ~2.4k lines a block: the parse holds about 5 MB whatever the file's length
_POSE_BLOCK_ROWS = 16384  # poses converted / formatted per block
_KITTI_BLOCK_ROWS = 2048  # 12 strings a row: ~2 KB a row while formatted


def _text_blocks(path: Path, what: str):
    """Yield (first line number, lines) per ~1 MB block of a text file, cut after a newline (lines as
    `str.splitlines` gives them, numbered from 1)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{what} file not found: {path}")
    encoding = locale.getpreferredencoding(False)
    first_line, offset, carry = 1, 0, b""
    with path.open("rb") as f:
        while True:
            chunk = f.read(_TUM_BLOCK_BYTES)
            data = carry + chunk
            cut = len(data) if not chunk else data.rfind(b"\n") + 1
            if cut == 0 and chunk:
                carry = data
                continue
            block, carry = data[:cut], data[cut:]
            try:
                lines = block.decode(encoding).splitlines()
            except UnicodeDecodeError as exc:
                raise DatasetError(f"{path}: not a text {what} file ({exc.reason} at byte {offset + exc.start})") from None
            if lines:
                yield first_line, lines
            first_line += len(lines)
            offset += len(block)
            if not chunk:
                return


_MAX_STAMP_S = np.iinfo(np.int64).max // 1_000_000_000  # 2262-04-11, the last second int64 ns hold


def _stamp_unit_guess(stamp: float) -> str:
    """The unit a too-large stamp of this century is in: 1.7e18 ns, 1.7e15 us, 1.7e12 ms."""
    return "nanoseconds" if abs(stamp) >= 1e17 else "microseconds" if abs(stamp) >= 1e14 else "milliseconds"


def _tum_block(path: Path, first_line: int, lines: list[str]):
    """One block's data lines -> ((numbers (n,), finite (n,) bool, stamps (n,) int64 ns, values (n, 7)
    float64), None), or (None, (kind, message)) for its first error, kind 0 = field count, 1 = not a
    number. Stamps of non-finite lines are left 0 (the caller reports those lines)."""
    numbers, texts = _data_rows(lines)
    if not texts:
        return None, None
    numbers = numbers + (first_line - 1)
    try:
        fields = _split_fields(path, numbers, texts, 8, TUM_LAYOUT)
    except DatasetError as exc:
        return None, (0, str(exc))
    try:
        values = _to_float(path, numbers, fields, texts)
    except DatasetError as exc:
        return None, (1, str(exc))
    finite = np.isfinite(values).all(axis=1)
    huge = np.flatnonzero(finite & (np.abs(values[:, 0]) >= _MAX_STAMP_S))
    if huge.size:  # would overflow int64 ns without a word
        k = huge[0]
        return None, (1, f"{path}:{numbers[k]}: timestamp {fields[k, 0]} is not in seconds (past the year 2262): "
                         f"{_stamp_unit_guess(values[k, 0])}? TUM stamps are seconds")
    stamps_ns = np.zeros(len(texts), np.int64)
    stamps_ns[finite] = seconds_text_to_ns(fields[finite, 0])
    return (numbers, finite, stamps_ns, values[:, 1:]), None


def read_tum(path, default_frame: str = "odom", default_body: str = "base_link") -> Trajectory:
    """A TUM file -> Trajectory of the body named by its `# frame:` first line in the frame named by
    its `# parent:` line (else `default_body`, `default_frame`). Checks as `read_tum_table`."""
    stamps_ns, values, frame, body = read_tum_table(path, default_frame, default_body)
    poses = tum_poses(values)
    del values  # Trajectory copies the poses: free the rest first
    return Trajectory(stamps_ns, poses, frame, body)


def tum_poses(values: np.ndarray) -> np.ndarray:
    """(N, 7) tx ty tz qx qy qz qw (unit quaternions) -> (N, 4, 4), in blocks (no (N, 3, 3) temporaries)."""
    poses = np.empty((values.shape[0], 4, 4))
    for start in range(0, values.shape[0], _POSE_BLOCK_ROWS):
        block = slice(start, start + _POSE_BLOCK_ROWS)
        poses[block] = from_xyz_quat_xyzw(values[block, :3], values[block, 3:])
    return poses


def _line_capacity(path: Path) -> int:
    """At least the number of '\n'-ended lines of a file (a cheap pass over its bytes), so its rows
    can be filled into arrays sized once."""
    count = 1
    with Path(path).open("rb") as f:
        while chunk := f.read(_TUM_BLOCK_BYTES):
            count += chunk.count(b"\n")
    return count


class _TumRows:
    """A TUM file's stamps and values filled block by block into arrays sized for its line count
    (no per-block arrays to join: at 200 Hz an hour is 46 MB, the blocks and their join were twice
    that and left the heap fragmented), and the first line of each kind a whole-file check reports:
    non-finite, a stamp not after the one before, a zero quaternion. Quaternions are normalised
    as their block comes in."""

    def __init__(self, capacity: int):
        self.stamps_ns = np.empty(capacity, np.int64)
        self.values = np.empty((capacity, 7))
        self.n = 0
        self.non_finite = self.unordered = self.zero_quaternion = None  # line numbers

    def add(self, numbers: np.ndarray, finite: np.ndarray, stamps_ns: np.ndarray, values: np.ndarray) -> None:
        at, count = self.n, len(numbers)
        if at + count > len(self.stamps_ns):  # lines ended by '\r' or other separators than '\n'
            self._grow(at + count)
        self.stamps_ns[at:at + count] = stamps_ns
        self.values[at:at + count] = values
        quat = self.values[at:at + count, 3:]
        norms = np.linalg.norm(quat, axis=1)
        usable = finite & (norms >= 1e-9)
        np.divide(quat, norms[:, None], out=quat, where=usable[:, None])
        self.n += count
        previous = self.stamps_ns[at - 1] if at else None
        self.non_finite = self.non_finite or _first_line(numbers, ~finite)
        self.unordered = self.unordered or _first_line(numbers, _not_after(previous, stamps_ns))
        self.zero_quaternion = self.zero_quaternion or _first_line(numbers, finite & (norms < 1e-9))

    def _grow(self, needed: int) -> None:
        capacity = max(2 * len(self.stamps_ns), needed)
        for name in ("stamps_ns", "values"):
            old = getattr(self, name)
            new = np.empty((capacity,) + old.shape[1:], old.dtype)
            new[:self.n] = old[:self.n]
            setattr(self, name, new)

    def first_error(self, path: Path) -> str | None:
        """The message a whole-file check gives first, or None."""
        for line, what in ((self.non_finite, "non-finite value"),
                           (self.unordered, "timestamp not after the previous line's (stamps must increase)"),
                           (self.zero_quaternion, "zero quaternion")):
            if line is not None:
                return f"{path}:{line}: {what}"
        return None


def _not_after(previous: int | None, stamps_ns: np.ndarray) -> np.ndarray:
    """(n,) bool: each stamp not after the one before it (the first against `previous`, if any)."""
    bad = np.zeros(len(stamps_ns), bool)
    bad[1:] = np.diff(stamps_ns) <= 0
    if previous is not None and len(stamps_ns):
        bad[0] = stamps_ns[0] <= previous
    return bad


def _first_line(numbers: np.ndarray, bad: np.ndarray) -> int | None:
    """The line number of the first True in `bad`, or None."""
    index = np.flatnonzero(bad)
    return int(numbers[index[0]]) if index.size else None


def read_tum_table(path, default_frame: str = "odom", default_body: str = "base_link"):
    """A TUM file -> (N,) int64 stamps_ns, (N, 7) float64 tx ty tz qx qy qz qw (quaternions
    normalised), frame, body: half the memory of (N, 4, 4) poses, for a reader that needs few of them.

    Parsed block by block into arrays sized once (the returned arrays may be views of slightly
    longer ones); the error reported for a bad file is the one a whole-file parse would report
    first (field count, then not a number, then non-finite, order of stamps, zero quaternion; the
    earliest line of that kind).
    """
    path = Path(path)
    head: list[str] = []
    rows, first_error = _TumRows(_line_capacity(path) if path.is_file() else 0), [None, None]
    for first_line, lines in _text_blocks(path, "TUM"):
        if len(head) < 3:
            head += lines[:3 - len(head)]
        if first_error[0] is not None:
            continue  # a field-count error outranks anything later blocks could raise
        part, error = _tum_block(path, first_line, lines)
        if error is not None and first_error[error[0]] is None:
            first_error[error[0]] = error[1]
        if part is not None and first_error[1] is None:
            rows.add(*part)
    match = _FRAME_LINE.match(head[0].strip()) if head else None
    body = match.group(1) if match else default_body
    parents = [m.group(1) for m in map(_PARENT_LINE.match, (line.strip() for line in head)) if m]
    frame = parents[0] if parents else default_frame
    for message in first_error + [rows.first_error(path)]:
        if message is not None:
            raise DatasetError(message)
    if not rows.n:
        raise DatasetError(f"{path}: no poses in TUM file")
    return rows.stamps_ns[:rows.n], rows.values[:rows.n], frame, body


_TUM_ROW = "%s%d.%09d" + " %.9f" * 7  # the text ns_to_seconds_text and np.char.mod("%.9f") give


def write_tum(path, traj: Trajectory) -> None:
    """Write `traj` as TUM with first lines `# frame: <traj.body>`, `# parent: <traj.frame>`;
    stamps exact to the ns. Formatted in blocks of rows, so memory stays bounded; the file is whole
    or not written (a full disk keeps the earlier one and raises 'cannot write PATH: ...')."""
    stamps_ns = np.asarray(traj.stamps_ns, dtype=np.int64)
    blocks = ((stamps_ns[s:s + _POSE_BLOCK_ROWS], traj.poses[s:s + _POSE_BLOCK_ROWS])
              for s in range(0, stamps_ns.shape[0], _POSE_BLOCK_ROWS))
    write_tum_blocks(path, blocks, traj.frame, traj.body)


def write_tum_blocks(path, blocks, frame: str = "odom", body: str = "base_link") -> None:
    """`write_tum` of the poses `blocks` yields, (stamps_ns (n,), poses (n, 4, 4)) in order: the same
    text wherever the blocks are cut, without the whole trajectory in memory at once."""
    header = [f"# frame: {body}", f"# parent: {frame}", "# timestamp tx ty tz qx qy qz qw"]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with written_atomically(path) as tmp, open(tmp, "w") as f:
        f.write("\n".join(header) + "\n")
        for stamps_ns, poses in blocks:
            f.write(_tum_text(np.asarray(stamps_ns, dtype=np.int64), poses))


def _tum_text(stamps_ns: np.ndarray, poses: np.ndarray) -> str:
    """The TUM lines of (n,) stamps and (n, 4, 4) poses, each formatted on its own."""
    magnitude = np.abs(stamps_ns)
    sign = np.where(stamps_ns < 0, "-", "").tolist()
    columns = [sign, (magnitude // 1_000_000_000).tolist(), (magnitude % 1_000_000_000).tolist()]
    xyz, quat_xyzw = to_xyz_quat_xyzw(poses)
    columns += np.column_stack([xyz, quat_xyzw]).T.tolist()
    return "".join([_TUM_ROW % row + "\n" for row in zip(*columns)])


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
    """Write the top 3x4 of each pose, row-major, one pose a line (stamps are not stored).
    Formatted in blocks of rows, so memory stays bounded; whole or not written, as `write_tum`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with written_atomically(path) as tmp, open(tmp, "w") as f:
        for start in range(0, len(traj), _KITTI_BLOCK_ROWS):
            rows = np.char.mod("%.12e", traj.poses[start:start + _KITTI_BLOCK_ROWS, :3, :].reshape(-1, 12))
            f.write("".join(" ".join(row) + "\n" for row in rows.tolist()))
        if not len(traj):
            f.write("\n")  # what the whole-file writer gave for no poses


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
