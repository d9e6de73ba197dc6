"""orchard-localize --live fed LaserScans without a usable beam (range_max 0, every range NaN). Before:
each was posed from the odometry alone and published as amcl_pose without a word (the 15 s orchard-rows
bag, seed 23, its /scan with range_max 0, replayed: 148 scans, 0 filter updates, 'first scan
localised'); the offline command warns of the same. Now the node says so (rate-limited, as a malformed
message) and its summary counts them."""

import logging

import numpy as np

from datasets.records import LaserScan2D, WheelOdometry
from datasets.transforms import se2
from slam.localize_outputs import summary_figures
from test_unseen_live_start import T0, FakeSession, make_node

WARNING = ("scan: a scan without a usable beam (every range NaN, inf or outside range_min..range_max): posed from "
           "the odometry alone")


def drive(node, session, ranges, range_max=30.0, scans=5):
    for k in range(60):
        session.deliver("odom", WheelOdometry(T0 + k * 20_000_000, se2(0.02 * k, 0, 0), [1.0, 0, 0], [0, 0, 0]))
    for k in range(scans):
        session.deliver("scan", LaserScan2D(T0 + k * 2 * 10**8, -np.pi, np.pi / 18, ranges, 0.1, range_max, "base_link"))
        node.spin_once(0.0)


def test_scans_without_a_usable_beam_are_told_and_counted(caplog):
    session = FakeSession()
    node = make_node(session, scan_source="scan")
    with caplog.at_level(logging.WARNING, logger="orchard.live"):
        drive(node, session, np.full(36, np.nan))
    figures = summary_figures(node.run_rows)
    assert (figures["scans"], figures["updates"], node.unusable_scans) == (5, 0, 5)
    assert [r.getMessage() for r in caplog.records] == [WARNING]  # the others within its 10 s


def test_range_max_zero_leaves_no_usable_beam(caplog):
    session = FakeSession()
    node = make_node(session, scan_source="scan")
    with caplog.at_level(logging.WARNING, logger="orchard.live"):
        drive(node, session, np.full(36, 2.0), range_max=0.0)
    assert node.unusable_scans == 5
    assert [r.getMessage() for r in caplog.records] == [WARNING]


def test_scans_with_beams_are_not_counted(caplog):
    session = FakeSession()
    node = make_node(session, scan_source="scan")
    with caplog.at_level(logging.WARNING, logger="orchard.live"):
        drive(node, session, np.full(36, 2.0))
    assert summary_figures(node.run_rows)["updates"] >= 1 and node.unusable_scans == 0
    assert caplog.records == []
