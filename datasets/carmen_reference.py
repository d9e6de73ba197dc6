"""The SLAM-corrected poses of a corrected CARMEN log as the reference of a raw log's scans.

A corrected log (`intel-corrected.log`, `freiburg-079-corrected.log`) is the raw log with each
front-laser line's laser pose replaced by the SLAM estimate; its scans keep the raw readings. The
two are paired by logger time, with the ranges breaking the ties of the corrected log's
6-significant-digit stamps.
"""

from __future__ import annotations

import numpy as np

from datasets.carmen import CarmenLog, mapped_laser, read_carmen
from datasets.errors import DatasetError
from datasets.records import LaserScan2D, Trajectory
from datasets.trajectory_io import associate
from datasets.transforms import invert

# Corrected logs print stamps with 6 significant digits (10 ms steps past 1000 s).
DEFAULT_MATCH_DT_NS = 20_000_000


def read_corrected_poses(path, body: str = "laser") -> Trajectory:
    """The SLAM-corrected poses of a corrected CARMEN log as a reference Trajectory (frame "map").

    The corrected pose is the laser pose of each front-scan line (T_map_laser); body="base" gives
    T_map_base through the log's laser mounting.
    """
    if body not in ("laser", "base"):
        raise DatasetError(f"corrected poses: body must be 'laser' or 'base', got '{body}'")
    log = mapped_laser(read_carmen(path))[0]
    if not log.scans:
        raise DatasetError(f"{path}: no laser lines with corrected poses")
    poses = log.scan_laser_poses.poses
    if body == "base":
        poses = poses @ invert(log.T_base_laser)
    return Trajectory(log.scan_laser_poses.stamps_ns, poses, "map", "base_link" if body == "base" else "laser")


def _ranges_matrix(scans: list[LaserScan2D], beams: int) -> np.ndarray:
    """(N, beams) ranges, -1 where a scan has no such beam or a non-finite reading."""
    out = np.full((len(scans), beams), -1.0)
    for k, scan in enumerate(scans):  # one row copy per scan
        n = min(beams, scan.ranges_m.shape[0])
        out[k, :n] = scan.ranges_m[:n]
    out[~np.isfinite(out)] = -1.0
    return out


def match_reference(log: CarmenLog, reference: Trajectory, max_dt_ns: int = DEFAULT_MATCH_DT_NS,
                    reference_scans: list[LaserScan2D] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Indices (scan_idx (K,), ref_idx (K,)) pairing the log's front scans with reference poses.

    By logger time, one-to-one, within `max_dt_ns`. Loggers write bursts of scans a millisecond
    apart while corrected logs print stamps with 6 significant digits, so time alone can be
    ambiguous: given `reference_scans` (the corrected log's scans, one per reference pose), each
    reference pose takes, among the scans within `max_dt_ns`, the one whose ranges agree with its
    own (to 1 cm), the nearest in time on a tie.
    """
    if reference_scans is None:
        return associate(log.scan_stamps_ns, reference.stamps_ns, max_dt_ns)
    if len(reference_scans) != len(reference):
        raise DatasetError(f"match: {len(reference)} reference poses but {len(reference_scans)} reference scans")
    raw, ref = log.scan_stamps_ns, reference.stamps_ns
    empty = np.zeros(0, np.int64)
    if raw.size == 0 or ref.size == 0:
        return empty, empty
    lo = np.searchsorted(raw, ref - max_dt_ns, side="left")
    hi = np.searchsorted(raw, ref + max_dt_ns, side="right")
    beams = max(s.ranges_m.shape[0] for s in (*log.scans, *reference_scans))
    raw_ranges, ref_ranges = _ranges_matrix(log.scans, beams), _ranges_matrix(reference_scans, beams)
    best_cost = np.full(ref.size, np.inf)
    best_idx = np.full(ref.size, -1, np.int64)
    for offset in range(int((hi - lo).max(initial=0))):  # the few candidates around each stamp
        cand = lo + offset
        valid = cand < hi
        cand = np.minimum(cand, raw.size - 1)
        mismatch_cm = np.ceil(np.abs(raw_ranges[cand] - ref_ranges).max(axis=1) * 100.0 - 1e-6)
        cost = np.maximum(mismatch_cm, 1.0) * 1e12 + np.abs(raw[cand] - ref)  # ranges first, then time
        better = valid & (cost < best_cost)
        best_cost[better], best_idx[better] = cost[better], cand[better]
    ref_idx = np.flatnonzero(best_idx >= 0)
    scan_idx, cost = best_idx[ref_idx], best_cost[ref_idx]
    order = np.lexsort((cost, scan_idx))  # one-to-one: per scan, the best reference pose
    first = np.ones(order.size, bool)
    first[1:] = scan_idx[order][1:] != scan_idx[order][:-1]
    keep = np.sort(order[first])
    return scan_idx[keep], ref_idx[keep]


def _same_readings(scans: list[LaserScan2D], reference_scans: list[LaserScan2D], scan_idx: np.ndarray,
                   ref_idx: np.ndarray, tol_m: float = 0.01) -> np.ndarray:
    """(K,) whether each pair's ranges agree within tol_m on at least half the beams read in both
    (a corrected log keeps the raw readings)."""
    beams = max(s.ranges_m.shape[0] for s in (*scans, *reference_scans))
    raw = _ranges_matrix([scans[i] for i in scan_idx], beams)
    ref = _ranges_matrix([reference_scans[i] for i in ref_idx], beams)
    read = (raw >= 0) & (ref >= 0)
    agree = (np.abs(raw - ref) <= tol_m + 1e-9) & read
    return agree.sum(axis=1) * 2 >= np.maximum(read.sum(axis=1), 1)


def reference_for_scans(log: CarmenLog, corrected_path, body: str = "laser",
                        max_dt_ns: int = DEFAULT_MATCH_DT_NS) -> tuple[np.ndarray, Trajectory]:
    """The corrected poses of a corrected log, matched to the log's scans (ranges break time ties).

    Returns scan_idx (K,) and a reference Trajectory (K,) in frame "map", stamped with the matched
    scans' own (full-precision) stamps.
    """
    corrected = mapped_laser(read_carmen(corrected_path))[0]
    reference = read_corrected_poses(corrected_path, body)
    scan_idx, ref_idx = match_reference(log, reference, max_dt_ns, corrected.scans)
    if scan_idx.size == 0:
        raise DatasetError(f"{corrected_path}: no corrected pose within {max_dt_ns * 1e-9:g} s of a scan of {log.path}")
    same = _same_readings(log.scans, corrected.scans, scan_idx, ref_idx)
    if same.sum() * 2 < same.size:  # another recording's poses, paired by a clock that starts at 0 in both
        raise DatasetError(f"{corrected_path} is not the corrected log of {log.path}: of the {same.size} scans paired "
                           f"by time, {same.size - same.sum()} differ in their ranges (more than half their beams by "
                           "over 1 cm)")
    scan_idx, ref_idx = scan_idx[same], ref_idx[same]
    return scan_idx, Trajectory(log.scan_stamps_ns[scan_idx], reference.poses[ref_idx], "map", reference.body)
