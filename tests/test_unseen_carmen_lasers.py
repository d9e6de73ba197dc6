"""CARMEN logs of a rear laser alone or of two lasers, corrected logs that cover only part of a log,
and what orchard-info says of an upside-down or empty LaserScan."""

from __future__ import annotations

import bz2
import math

import numpy as np
import pytest

from tests.conftest import require_file

SCANS = 300


@pytest.fixture(scope="module")
def intel_cut(shared_data, tmp_path_factory):
    """The first SCANS FLASER lines of the Intel log with its PARAM and ODOM lines up to them."""
    lines, scans = [], 0
    with bz2.open(require_file(shared_data / "carmen" / "intel.clf.bz2"), "rt") as log:
        for line in log:  # the log's head only
            scans += line.startswith("FLASER")
            if scans > SCANS:
                break
            lines.append(line)
    path = tmp_path_factory.mktemp("intel") / "cut.clf"
    path.write_text("".join(lines))
    return path


def _as_rear(text: str) -> str:
    return "".join(("RLASER" + line[6:]) if line.startswith("FLASER") else line for line in text.splitlines(True))


def test_a_log_of_a_rear_laser_alone_maps_it(intel_cut, tmp_path):
    from slam.map_pipeline import build_map

    rear = tmp_path / "rear.clf"
    rear.write_text(_as_rear(intel_cut.read_text()))
    summary = build_map(rear, tmp_path / "rear")
    front = build_map(intel_cut, tmp_path / "front")
    assert summary["scans_mapped"] == SCANS and summary["laser"] == "rear (the log's only laser)"
    assert summary.get("warnings", []) == []
    # Intel's laser poses are its robot poses: the rear laser mounted as the front one maps the same
    assert summary["occupied_cells"] == front["occupied_cells"] > 0
    assert (tmp_path / "rear" / "map.pgm").read_bytes() == (tmp_path / "front" / "map.pgm").read_bytes()


def test_a_log_of_two_lasers_maps_the_front_one_and_says_so(intel_cut, tmp_path):
    from slam.map_pipeline import build_map

    text = intel_cut.read_text()
    both = tmp_path / "both.clf"
    both.write_text(text + "".join(line for line in _as_rear(text).splitlines(True) if line.startswith("RLASER")))
    summary = build_map(both, tmp_path / "both")
    front = build_map(intel_cut, tmp_path / "front")
    assert summary["warnings"] == [f"two lasers: the front laser's {SCANS} scans are mapped, the rear laser's {SCANS} "
                                   "are not"]
    assert summary["laser"] == "front" and summary["occupied_cells"] == front["occupied_cells"]
    assert (tmp_path / "both" / "map.pgm").read_bytes() == (tmp_path / "front" / "map.pgm").read_bytes()


def test_a_corrected_log_that_poses_some_scans_says_how_many(intel_cut, shared_data, tmp_path):
    from slam.map_pipeline import build_map

    corrected = require_file(shared_data / "carmen" / "intel-corrected.log.gz")
    summary = build_map(intel_cut, tmp_path / "out", poses=corrected)
    assert summary["scans_mapped"] == 12
    assert summary["warnings"] == [f"intel-corrected.log.gz gives poses to 12 of the {SCANS} scans (poses 32.907-52.858 "
                                   "s, scans 0.000-58.427 s): only those are mapped"]


def _odometry_tum(intel_cut, path, keep: slice, shift_s: float = 0.0):
    """The cut's own odometry poses `keep` as a TUM file, its stamps shifted by shift_s."""
    from dataclasses import replace

    from datasets.carmen import read_carmen
    from datasets.trajectory_io import write_tum

    odom = read_carmen(intel_cut).scan_odometry
    write_tum(path, replace(odom, stamps_ns=odom.stamps_ns[keep] + int(shift_s * 1e9), poses=odom.poses[keep]))
    return path


def test_tum_poses_that_cover_part_of_a_log_say_how_many_scans_they_pose(intel_cut, tmp_path):
    from slam.map_pipeline import build_map

    summary = build_map(intel_cut, tmp_path / "out", poses=_odometry_tum(intel_cut, tmp_path / "part.tum", slice(100)))
    assert summary["scans_mapped"] == 100
    assert summary["warnings"] == [f"part.tum gives poses to 100 of the {SCANS} scans (poses 0.000-19.247 s, scans "
                                   "0.000-58.427 s): only those are mapped"]


def test_tum_poses_that_cover_no_scan_of_a_log_are_refused_with_both_spans(intel_cut, tmp_path):
    from slam.errors import SlamError
    from slam.map_pipeline import build_map

    far = _odometry_tum(intel_cut, tmp_path / "far.tum", slice(100), shift_s=1000.0)
    with pytest.raises(SlamError, match=r"^no scan of .*cut.clf lies within the poses' time span \(poses "
                                        r"1000.000-1019.247 s, scans 0.000-58.427 s: another clock\?\)$"):
        build_map(intel_cut, tmp_path / "out", poses=far)


def _scan_bag(path, scans):
    from datasets.bag_writer import BagWriter

    with BagWriter(path) as bag:
        for scan in scans:  # one message each
            bag.write("/scan", scan)
    return path


def test_info_gives_an_upside_down_scan_its_field_of_view_and_sense_and_skips_an_empty_first_scan(tmp_path):
    from datasets.info import describe, render
    from datasets.records import LaserScan2D
    from rich.console import Console

    inc = -math.radians(0.5)
    scans = [LaserScan2D(1_000_000_000, math.pi, inc, np.zeros(0), 0.1, 30.0)]
    scans += [LaserScan2D(1_000_000_000 + k * 100_000_000, math.pi, inc, np.full(720, 5.0), 0.1, 30.0)
              for k in range(1, 6)]
    report = describe(_scan_bag(tmp_path / "upside_down", scans))
    entry = report["topics"]["/scan"]
    assert entry["beams"] == 720 and entry["fov_deg"] == pytest.approx(359.5)
    console = Console(width=200, record=True)
    console.print(render(report))
    assert ("720 beams over 359.5 deg, clockwise (negative angle_increment: mounted upside down?); the first scan has "
            "none") in console.export_text()


def test_info_gives_a_log_whose_first_scan_is_empty_the_beams_of_the_next(intel_cut, tmp_path):
    from datasets.info import _details, describe

    lines = intel_cut.read_text().splitlines(True)
    at = next(k for k, line in enumerate(lines) if line.startswith("FLASER"))
    lines.insert(at, "FLASER 0 0.0 0.0 0.0 0.0 0.0 0.0 0.000001 nohost 0.000001\n")  # a scan of no beam first
    (tmp_path / "empty_first.clf").write_text("".join(lines))
    entry = describe(tmp_path / "empty_first.clf")["topics"]["front_laser"]
    assert entry["count"] == SCANS + 1 and entry["beams"] == 180
    assert _details(entry)[-1] == "180 beams; the first scan has none"


def _ring_bag(path, scans: int = 20):
    """A LaserScan bag at 10 Hz from 1 s: 360 beams, a wall 5 m round the laser."""
    from datasets.records import LaserScan2D

    return _scan_bag(path, [LaserScan2D(1_000_000_000 + k * 100_000_000, -math.pi, math.radians(1.0),
                                        np.full(360, 5.0), 0.1, 30.0) for k in range(scans)])


def _still_tum(path, stamps_ns):
    from datasets.records import Trajectory
    from datasets.trajectory_io import write_tum

    write_tum(path, Trajectory(np.asarray(stamps_ns, np.int64), np.tile(np.eye(4), (len(stamps_ns), 1, 1)), "map",
                               "base_link"))
    return path


def test_tum_poses_that_cover_part_of_a_laser_scan_bag_say_how_many_scans_they_pose(tmp_path):
    from slam.errors import SlamError
    from slam.map_pipeline import build_map

    bag = _ring_bag(tmp_path / "ring")
    stamps = 1_000_000_000 + np.arange(10) * 100_000_000  # the first 10 scans
    summary = build_map(bag, tmp_path / "out", poses=_still_tum(tmp_path / "part.tum", stamps))
    assert summary["scans_mapped"] == 10
    assert summary["warnings"] == ["part.tum gives poses to 10 of the 20 scans (poses 1.000-1.900 s, scans "
                                   "1.000-2.900 s): only those are mapped"]
    with pytest.raises(SlamError, match=r"^no scan of .*ring lies within the poses' time span \(poses "
                                        r"1001.000-1001.900 s, scans 1.000-2.900 s: another clock\?\)$"):
        build_map(bag, tmp_path / "far", poses=_still_tum(tmp_path / "far.tum", stamps + 1000 * 10**9))


def test_a_log_of_a_rear_laser_alone_localises_as_the_front_one(intel_cut, tmp_path):
    # Before: 'no scan in rear.clf: no FLASER or ROBOTLASER1 lines', exit 1.
    from slam.localize_pipeline import run_localization
    from slam.map_pipeline import build_map

    rear = tmp_path / "rear.clf"
    rear.write_text(_as_rear(intel_cut.read_text()))
    build_map(intel_cut, tmp_path / "map")
    start = "0,0,0"  # the map's origin is the first scan's pose
    front = run_localization(tmp_path / "map" / "map.yaml", intel_cut, tmp_path / "front", initial_pose=start)
    summary = run_localization(tmp_path / "map" / "map.yaml", rear, tmp_path / "rear", initial_pose=start)
    assert summary["scan_source"] == "CARMEN rear laser" and front["scan_source"] == "CARMEN front laser"
    assert (tmp_path / "rear" / "trajectory.tum").read_text() == (tmp_path / "front" / "trajectory.tum").read_text()
