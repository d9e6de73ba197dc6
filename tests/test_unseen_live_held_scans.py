"""Scans the live localiser cannot place yet are held for what they lack, not dropped: a sweep
that arrives before tf_static (a replay or a bridge that joins late), sweeps that arrive before an
odometry that lags them by more than a sweep, and a log's first scan before its first odometry.
Before, the first was dropped 'no_extrinsics', a held sweep was dropped 'no_odometry' as soon as
the next one came (an odometry lagging by 0.25 s localised 1 of 3 sweeps), and FR079's first scan
(1 ms before its first ODOM line) was dropped 'no_odometry'."""

import time

import numpy as np
import pytest

from datasets.live_buffer import TopicStats
from datasets.records import WheelOdometry
from datasets.transforms import se2
from slam import live_held_scans
from slam.live_odometry import OdometryWindow
from test_carmen import small_log
from test_unseen_live_first_sweep import MOUNT, SPEED, SWEEP_NS, T0, box_grid, make_node, odometry, replay_into_node, sweep
from tests.conftest import FakeSession


@pytest.fixture(scope="module")
def sweeps():
    return [sweep(k) for k in range(12)]


def odometry_up_to(session, end_ns: int, start: int = 0) -> int:
    """Deliver the 50 Hz odometry from message `start` up to the stamp `end_ns`; the next index."""
    k = start
    while odometry(k).stamp_ns <= end_ns:
        session.deliver("odom", odometry(k))
        k += 1
    return k


def test_a_sweep_before_tf_static_is_held_and_localised_once_the_mount_arrives(sweeps):
    session = FakeSession(clock=time.monotonic_ns)
    node = make_node(session)
    odometry_up_to(session, T0 + 2 * SWEEP_NS)
    session.deliver("points", sweeps[0])
    node.spin_once(0.0)
    assert session.stats["points"].processed == 0 and session.stats["points"].dropped == {}
    assert node.starved_message().startswith("scans arrive but none was localised (dropped: 1 no_extrinsics): "
                                             "no transform from base_link to the scan's frame")
    node.spin_once(0.0)                       # nothing changed: still held, not retried
    assert session.stats["points"].dropped == {}
    session.deliver("tf_static", [MOUNT])
    node.spin_once(0.0)
    assert session.stats["points"].processed == 1 and session.stats["points"].dropped == {}
    assert node.run_rows.stamps_ns == [sweeps[0].point_stamps_ns[0] + 49_500_000]
    np.testing.assert_allclose(node.run_rows.poses[0][:2], [SPEED * 0.0495, 0.0], atol=0.05)


def test_sweeps_held_for_their_mount_are_dropped_once_their_hold_is_over(sweeps, monkeypatch):
    monkeypatch.setitem(live_held_scans.HOLD_S, "no_extrinsics", 0.05)
    session = FakeSession(clock=time.monotonic_ns)
    node = make_node(session)
    odometry_up_to(session, T0 + 2 * SWEEP_NS)
    session.deliver("points", sweeps[0])
    node.spin_once(0.0)
    session.deliver("points", sweeps[1])      # held behind the first, not superseding it
    node.spin_once(0.0)
    assert session.stats["points"].dropped == {}
    time.sleep(0.1)
    node.spin_once(0.0)
    node.spin_once(0.0)
    assert session.stats["points"].dropped == {"no_extrinsics": 2}
    assert node.starved_message() == ("scans arrive but none was localised (dropped: 2 no_extrinsics): no transform "
                                      "from base_link to the scan's frame (tf_static, an unchanging one on tf, "
                                      "--T-base-lidar)")


def test_sweeps_before_an_odometry_lagging_them_are_all_localised_in_order(sweeps):
    session = FakeSession(clock=time.monotonic_ns)
    node = make_node(session)
    session.deliver("tf_static", [MOUNT])
    for k in range(3):                        # the odometry lags the sweeps by more than 0.25 s
        session.deliver("points", sweeps[k])
        node.spin_once(0.0)
    assert session.stats["points"].processed == 0 and session.stats["points"].dropped == {}
    assert node.starved_message() == "scans arrive but none was localised (dropped: 3 no_odometry): no odometry on odom"
    odometry_up_to(session, T0 + 3 * SWEEP_NS)
    for _ in range(4):
        node.spin_once(0.0)
    assert session.stats["points"].processed == 3 and session.stats["points"].dropped == {}
    mids = [s.point_stamps_ns[0] + 49_500_000 for s in sweeps[:3]]
    assert node.run_rows.stamps_ns == mids
    truth = SPEED * (np.array(mids) - T0) * 1e-9
    np.testing.assert_allclose(np.array(node.run_rows.poses)[:, 0], truth, atol=0.05)


def test_no_more_than_max_held_sweeps_wait_the_oldest_is_given_up_first(sweeps, monkeypatch):
    monkeypatch.setattr(live_held_scans, "MAX_HELD", 3)
    session = FakeSession(clock=time.monotonic_ns)
    node = make_node(session)
    session.deliver("tf_static", [MOUNT])
    for k in range(5):
        session.deliver("points", sweeps[k])
        node.spin_once(0.0)
    assert session.stats["points"].dropped == {"no_odometry": 2}
    odometry_up_to(session, T0 + 5 * SWEEP_NS)
    for _ in range(4):
        node.spin_once(0.0)
    assert session.stats["points"].processed == 3
    assert node.run_rows.stamps_ns == [s.point_stamps_ns[0] + 49_500_000 for s in sweeps[2:5]]


def test_held_sweeps_left_when_the_run_stops_are_counted_by_what_they_waited_for(sweeps):
    session = FakeSession(clock=time.monotonic_ns)
    node = make_node(session)
    session.deliver("points", sweeps[0])
    node.spin_once(0.0)
    session.deliver("tf_static", [MOUNT])
    session.deliver("points", sweeps[1])
    node.spin_once(0.0)
    node.spin_once(0.0)
    node.inputs.drop_held()
    assert session.stats["points"].dropped == {"no_odometry": 2}


def pose_x(window: OdometryWindow, stamp_ns: int) -> float:
    return float(window.track(stamp_ns, stamp_ns).poses_at(np.array([stamp_ns]))[0][0, 3])


def test_a_scan_shortly_before_the_first_odometry_is_placed_by_the_first_motion_extrapolated_back():
    window = OdometryWindow(TopicStats("odom"))
    for stamp_s, x in ((0.1, 0.05), (0.2, 0.10), (0.3, 0.15)):
        window.add(WheelOdometry(round(stamp_s * 1e9), se2(x, 0.0, 0.0), [0.5, 0, 0], [0, 0, 0]))
    assert pose_x(window, 50_000_000) == pytest.approx(0.025, abs=1e-9)     # 50 ms back at 0.5 m/s
    assert pose_x(window, 100_000_000 - 200_000_000) == pytest.approx(-0.05, abs=1e-9)  # the 0.2 s limit
    assert window.track(100_000_000 - 200_000_001, 100_000_000) is None


def test_a_log_whose_first_scan_precedes_its_first_odom_line_is_localised_from_its_first_scan(tmp_path):
    lines = small_log(scans=15).splitlines(keepends=True)
    first_odom = next(k for k, line in enumerate(lines) if line.startswith("ODOM"))
    path = tmp_path / "late-odom.clf"
    path.write_text("".join(lines[:first_odom] + lines[first_odom + 1:]))  # the first scan 50 ms before any ODOM
    node, summary = replay_into_node(path, ("/scan", "/odom", "/tf_static"), 1.0, "scan", 15)
    assert summary["topics"]["/scan"] == 15
    assert node.inputs.stats["scan"].dropped == {}
    assert node.inputs.stats["scan"].processed == 15
    assert node.run_rows.stamps_ns[0] == 50_000_000
    # the odometry 50 ms before its first pose (x 0.05 m at 0.1 s; 0.1 m, yaw 0.01 at 0.2 s)
    np.testing.assert_allclose(node.run_rows.odom_poses[0], [0.025, 0.0, -0.005], atol=1e-6)


def test_a_held_sweep_held_again_for_something_else_keeps_its_place_before_later_ones(sweeps):
    session = FakeSession()                   # every message arrives at 0 ns: the order held decides
    node = make_node(session)
    for k in range(2):                        # neither mount nor odometry yet
        session.deliver("points", sweeps[k])
        node.spin_once(0.0)
    session.deliver("tf_static", [MOUNT])     # both retried, both held again for the odometry
    node.spin_once(0.0)
    node.spin_once(0.0)
    assert session.stats["points"].dropped == {} and node.inputs.held.reasons() == {"no_odometry": 2}
    odometry_up_to(session, T0 + 2 * SWEEP_NS)
    for _ in range(3):
        node.spin_once(0.0)
    assert session.stats["points"].processed == 2 and session.stats["points"].dropped == {}
    assert node.run_rows.stamps_ns == [s.point_stamps_ns[0] + 49_500_000 for s in sweeps[:2]]
