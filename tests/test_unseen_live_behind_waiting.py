"""Scans passed over while the live localiser waits for the odometry (or a mount) were said to
"come faster than this process localises them": a replay whose odometry topic the node did not
subscribe to (orchard-replay of a bag with /wheel/odom) was told so at its first notice, 0 of 51
scans localised, 49 held or given up for their odometry. The notice now names what they wait for,
with the counts; once the odometry comes, scans passed over are the localiser's speed again."""

import dataclasses
import logging
import time

from test_live_localize import drive, make_node  # noqa: F401  (drive: a fixture)


def notices(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "passed over" in r.getMessage()]


def test_scans_passed_over_while_no_odometry_came_are_said_to_wait_for_it(drive, caplog):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start, scan_buffer=2)
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        for scan in scans[:6]:                     # six scans, and no odometry
            session.deliver("scan", scan)
        node.spin_once(0.0)
    assert notices(caplog) == [
        "scan: 5 scans passed over (buffer_full 4, superseded 1 in all; 0 of 6 localised): scans wait for odometry "
        "(1 held now, 0 given up as no_odometry in all), the newest wins"]


def test_scans_given_up_for_their_odometry_are_counted_and_then_odometry_makes_it_speed_again(drive, caplog):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start, scan_buffer=2)
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        for scan in scans[0:3]:
            session.deliver("scan", scan)
        node.spin_once(0.0)                        # scan 2 held, 0 and 1 passed over
        time.sleep(0.55)                           # its hold for the odometry (0.5 s) is over
        node.spin_once(0.0)                        # scan 2 given up
        node.behind.interval_s = 0.0
        for scan in scans[3:6]:
            session.deliver("scan", scan)
        node.spin_once(0.0)                        # scan 5 held now
        for o in odom[:40]:                        # the odometry comes: scan 5, then 8, localised
            session.deliver("odom", o)
        node.spin_once(0.0)
        for scan in scans[6:9]:
            session.deliver("scan", scan)
        node.spin_once(0.0)
    assert session.stats["scan"].processed == 2
    assert [m.split(": scans ")[1] for m in notices(caplog)] == [
        "wait for odometry (1 held now, 0 given up as no_odometry in all), the newest wins",
        "wait for odometry (1 held now, 1 given up as no_odometry in all), the newest wins",
        "come faster than this process localises them, the newest wins"]
    assert [m.split(" (")[0] for m in notices(caplog)] == [
        "scan: 2 scans passed over", "scan: 2 scans passed over since the last notice",
        "scan: 2 scans passed over since the last notice"]


def test_scans_in_a_frame_without_a_mount_are_said_to_wait_for_it(drive, caplog):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start, scan_buffer=2)
    for o in odom[:30]:
        session.deliver("odom", o)
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        for scan in scans[:3]:                     # a laser frame no transform names yet
            session.deliver("scan", dataclasses.replace(scan, frame="laser_mount"))
        node.spin_once(0.0)
    assert notices(caplog) == [
        "scan: 2 scans passed over (buffer_full 1, superseded 1 in all; 0 of 3 localised): scans wait for their "
        "mount on tf_static (1 held now, 0 given up as no_extrinsics in all), the newest wins"]
