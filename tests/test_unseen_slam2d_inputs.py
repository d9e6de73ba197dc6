"""2D SLAM inputs a user may bring that the logs of the benchmarks do not: CARMEN logs whose
odometry never moves, whose clock jumps back, or whose scans come as RAWLASER1 lines."""

from __future__ import annotations

import numpy as np
import pytest

from slam.pose2d import from_matrix
from slam.slam2d_eval import trajectory_error
from tests.test_slam2d import simulated_log, write_carmen_log

SCANS = 250  # 25 m of the ring corridor, one corner


@pytest.fixture(scope="module")
def ring():
    scans, truth, odom = simulated_log(seed=3)
    return scans[:SCANS], truth[:SCANS], odom[:SCANS]


def test_a_log_whose_odometry_never_moves_is_mapped_by_matching_every_scan(ring, tmp_path):
    from datasets.trajectory_io import read_tum
    from slam.map_pipeline import build_map

    scans, truth, _ = ring
    write_carmen_log(tmp_path / "frozen.clf", scans, np.tile([1.0, 2.0, 0.5], (len(scans), 1)))
    summary = build_map(tmp_path / "frozen.clf", tmp_path / "out")
    assert summary["warnings"] == [
        f"the odometry never moves over the {SCANS} scans (every pose at x 1.000 y 2.000 m): every scan matched "
        "from a constant-velocity guess, as without odometry"]
    est = read_tum(tmp_path / "out" / "trajectory.tum")
    assert np.allclose(est.positions_xyz[0, :2], [1.0, 2.0], atol=1e-6)  # still in the odometry's frame
    assert trajectory_error(from_matrix(est.poses), truth)["ate_rmse_m"] < 0.05


def _shift_stamps(scans, from_index: int, by_s: float):
    from dataclasses import replace

    return [replace(s, stamp_ns=s.stamp_ns + int(by_s * 1e9)) if k >= from_index else s for k, s in enumerate(scans)]


def test_a_log_whose_clock_goes_back_is_refused_at_the_line(ring, tmp_path):
    from datasets.carmen import read_carmen
    from datasets.errors import DatasetError

    scans, _, odom = ring
    write_carmen_log(tmp_path / "joined.clf", _shift_stamps(scans, 100, -30.0), odom)
    # two PARAM lines, then FLASER and ODOM per scan: scan 100 is on line 203
    with pytest.raises(DatasetError, match=r"joined.clf:203: front laser logger time -10.000 s is 29.8 s before an "
                                           r"earlier front laser line's \(19.800 s\): the log joins two recordings or "
                                           r"its clock was reset; cut it there$"):
        read_carmen(tmp_path / "joined.clf")


def test_lines_a_second_out_of_time_order_are_read_in_time_order(ring, tmp_path):
    from datasets.carmen import read_carmen

    scans, _, odom = ring
    write_carmen_log(tmp_path / "jitter.clf", _shift_stamps(scans, 100, -0.9)[:110], odom[:110])  # as Intel's logger
    stamps = read_carmen(tmp_path / "jitter.clf").scan_stamps_ns
    assert len(stamps) == 110 and (np.diff(stamps) >= 0).all()


def write_rawlaser_log(path, scans, odom_xyt) -> None:
    """A CARMEN log of RAWLASER1 lines (readings and laser configuration, no pose) and an ODOM line
    between consecutive scans."""
    lines = ["PARAM robot_frontlaser_offset 0.0 nohost 0.0"]
    for k, (scan, pose) in enumerate(zip(scans, odom_xyt)):  # one line per scan
        r = np.where(np.isfinite(scan.ranges_m), scan.ranges_m, 81.83)
        t = scan.stamp_ns * 1e-9
        fov = scan.angle_increment_rad * (len(r) - 1)
        lines.append(f"RAWLASER1 0 {scan.angle_min_rad:.6f} {fov:.6f} {scan.angle_increment_rad:.6f} 81.9 0.01 0 "
                     f"{len(r)} {' '.join(f'{v:.4f}' for v in r)} 0 {t:.6f} sim {t:.6f}")
        if k + 1 < len(scans):
            mid = (pose + odom_xyt[k + 1]) / 2  # no wrap: the ring's steps turn by 10 deg at most
            p = " ".join(f"{v:.6f}" for v in mid)
            lines.append(f"ODOM {p} 0.5 0.0 0.0 {t + 0.1:.6f} sim {t + 0.1:.6f}")
    path.write_text("\n".join(lines) + "\n")


def test_rawlaser_lines_are_scans_posed_by_the_odometry_between_them(ring, tmp_path):
    from datasets.carmen import read_carmen
    from datasets.trajectory_io import read_tum
    from slam.map_pipeline import build_map

    scans, truth, odom = ring
    write_rawlaser_log(tmp_path / "raw.log", scans, odom)
    log = read_carmen(tmp_path / "raw.log")
    assert len(log.scans) == SCANS and log.scans[0].ranges_m.shape == (181,)
    inner = from_matrix(log.scan_odometry.poses)[1:-1]  # half-way between the ODOM lines on both sides
    expected = (odom[:-2] + 2 * odom[1:-1] + odom[2:]) / 4
    assert np.abs(inner - expected).max() < 1e-5
    summary = build_map(tmp_path / "raw.log", tmp_path / "out")
    assert summary["scans_mapped"] == SCANS
    est = read_tum(tmp_path / "out" / "trajectory.tum")
    assert trajectory_error(from_matrix(est.poses), truth)["ate_rmse_m"] < 0.03


def test_the_corrected_log_of_another_recording_is_refused(tmp_path):
    from dataclasses import replace

    from datasets.carmen import read_carmen
    from datasets.carmen_reference import reference_for_scans
    from datasets.errors import DatasetError

    scans, truth, odom = simulated_log(seed=3)
    write_carmen_log(tmp_path / "run.clf", scans[:SCANS], odom[:SCANS])
    write_carmen_log(tmp_path / "run-corrected.log", scans[:SCANS], truth[:SCANS])
    elsewhere = [replace(s, stamp_ns=scans[k].stamp_ns) for k, s in enumerate(scans[100:100 + SCANS])]
    write_carmen_log(tmp_path / "other-corrected.log", elsewhere, truth[100:100 + SCANS])  # same clock, other place
    log = read_carmen(tmp_path / "run.clf")
    idx, reference = reference_for_scans(log, tmp_path / "run-corrected.log")
    assert len(idx) == SCANS and np.abs(from_matrix(reference.poses) - truth[:SCANS]).max() < 1e-5
    with pytest.raises(DatasetError, match=rf"other-corrected.log is not the corrected log of .*run.clf: of the {SCANS} "
                                           rf"scans paired by time, {SCANS} differ in their ranges \(more than half "
                                           r"their beams by over 1 cm\)$"):
        reference_for_scans(log, tmp_path / "other-corrected.log")


@pytest.mark.parametrize("cut, message", [
    (2, r"FLASER line has 189 numbers, expected 190 \(it ends '0.002195 0.200000 0.200000', no host name: a line "
        r"ends 'ipc_timestamp ipc_hostname logger_timestamp'\)$"),
    (1, r"FLASER line: 'sim' is not a number \(it ends '0.200000 sim': is its logger_timestamp after the host "
        r"missing\?\)$"),
])
def test_a_line_without_its_host_or_logger_time_says_so(ring, tmp_path, cut, message):
    from datasets.carmen import read_carmen
    from datasets.errors import DatasetError

    scans, _, odom = ring
    write_carmen_log(tmp_path / "cut.clf", scans[:3], odom[:3])
    lines = (tmp_path / "cut.clf").read_text().splitlines()
    words = lines[4].split()  # the second FLASER line: ... ipc host logger
    lines[4] = " ".join(words[:-2] + words[-1:] if cut == 2 else words[:-1])
    (tmp_path / "cut.clf").write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=r"cut.clf:5: " + message):
        read_carmen(tmp_path / "cut.clf")


def _with_readings(scans, every: int, value: float):
    from dataclasses import replace

    out = []
    for s in scans:  # one copy per scan
        r = s.ranges_m.copy()
        r[::every] = value
        out.append(replace(s, ranges_m=r))
    return out


def test_zero_and_negative_readings_clear_no_cells_as_nan_ones(ring, tmp_path):
    from datasets.carmen import read_carmen
    from slam.map_pipeline import build_map

    scans, _, odom = ring
    write_carmen_log(tmp_path / "errors.clf", _with_readings(_with_readings(scans, 3, 0.0), 5, -1.0), odom)
    words = [w if w not in ("0.0000", "-1.0000") else "nan" for w in (tmp_path / "errors.clf").read_text().split(" ")]
    (tmp_path / "nan.clf").write_text(" ".join(words))  # the same log, its error readings written 'nan'
    ranges = read_carmen(tmp_path / "errors.clf").scans[0].ranges_m
    assert np.isnan(ranges[::3]).all() and np.isnan(ranges[::5]).all() and np.isfinite(ranges[1:3]).all()
    errors = build_map(tmp_path / "errors.clf", tmp_path / "errors")
    nan = build_map(tmp_path / "nan.clf", tmp_path / "nan")
    assert errors["free_cells"] == nan["free_cells"] and errors["occupied_cells"] == nan["occupied_cells"]
    assert (tmp_path / "errors" / "map.pgm").read_bytes() == (tmp_path / "nan" / "map.pgm").read_bytes()


def test_a_log_of_error_readings_alone_maps_nothing(ring, tmp_path):
    from mapping.errors import MappingError
    from slam.map_pipeline import build_map

    scans, _, odom = ring
    write_carmen_log(tmp_path / "zeros.clf", _with_readings(scans[:20], 1, 0.0), odom[:20])
    with pytest.raises(MappingError, match=r"^the grid has no observed cells: no scan reached it$"):
        build_map(tmp_path / "zeros.clf", tmp_path / "out")
