"""The live localiser fed scans faster than it localises them (a 40 Hz scan topic replayed at
--rate 5: 213 of 600 sweeps localised, 311 buffer_full and 76 superseded) said nothing while it ran;
the counts came only in the summary at the end. Now it says so at the first scan passed over, at
most every 10 s after that with the count since, and as it stops (those since the last notice)."""

import logging

from test_live_localize import drive, make_node, published_poses  # noqa: F401  (drive: a fixture)


def test_scans_passed_over_for_newer_ones_are_said_at_once(drive, caplog):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start, scan_buffer=2)
    for o in odom[:30]:
        session.deliver("odom", o)
    for scan in scans[:6]:                     # six scans while the consumer is busy
        session.deliver("scan", scan)
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        assert node.spin_once(0.0)
    assert published_poses(session)[0].stamp_ns == scans[5].stamp_ns
    assert [r.getMessage() for r in caplog.records] == [
        "scan: 5 scans passed over (buffer_full 4, superseded 1 in all; 1 of 6 localised): scans come faster "
        "than this process localises them, the newest wins"]


def test_the_notice_waits_its_interval_and_then_counts_the_scans_since(drive, caplog):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start, scan_buffer=2)
    for o in odom[:60]:
        session.deliver("odom", o)
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        for batch in (scans[0:3], scans[3:6], scans[6:9]):
            for scan in batch:
                session.deliver("scan", scan)
            node.spin_once(0.0)
            if batch[0] is scans[3]:
                node.behind.interval_s = 0.0   # the interval has passed before the third batch
    assert [r.getMessage().split(" (")[0] for r in caplog.records] == [
        "scan: 2 scans passed over", "scan: 4 scans passed over since the last notice"]


def test_the_scans_passed_over_since_the_last_notice_are_said_as_the_run_stops(drive, caplog):
    import threading

    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start, scan_buffer=2)
    for o in odom[:60]:
        session.deliver("odom", o)
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        for batch in (scans[0:3], scans[3:6]):
            for scan in batch:
                session.deliver("scan", scan)
            node.spin_once(0.0)
        stop = threading.Event()
        stop.set()
        node.run(stop)                         # stopped at once: only what it says as it stops
    assert [r.getMessage().split(" (")[0] for r in caplog.records] == [
        "scan: 2 scans passed over", "scan: 2 scans passed over since the last notice"]


def test_a_localiser_that_keeps_up_says_nothing(drive, caplog):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start)
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        for k, scan in enumerate(scans[:10]):
            for o in odom[5 * k:5 * k + 6]:
                if node.odometry.newest_ns() is None or o.stamp_ns > node.odometry.newest_ns():
                    session.deliver("odom", o)
            session.deliver("scan", scan)
            node.spin_once(0.0)
    assert session.stats["scan"].processed == 10
    assert [r.getMessage() for r in caplog.records] == []


def test_one_scan_passed_over_is_one_scan(drive, caplog):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start, scan_buffer=2)
    for o in odom[:30]:
        session.deliver("odom", o)
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        for scan in scans[:2]:
            session.deliver("scan", scan)
        node.spin_once(0.0)
    assert [r.getMessage().split(" (")[0] for r in caplog.records] == ["scan: 1 scan passed over"]
