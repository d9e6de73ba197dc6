"""The live localiser and a robot that publishes its LiDAR mount on /tf (no /tf_static), as older ROS 1
drivers and robot_state_publisher do: a base -> sensor transform that stays the same is the mount, as
offline since d8be22f; one that changes (odom -> base_link, a moving joint) is not. Before: every scan
was dropped as no_extrinsics ('no transform from base_link to the scan's frame'). A scan that comes
before the mount is known is held for it (slam.live_held_scans)."""

import numpy as np

from datasets.records import LaserScan2D, StaticTransform, WheelOdometry
from datasets.transforms import se2
from tests.test_unseen_live_start import T0, FakeSession, make_node

MOUNT = se2(0.3, 0.05, 0.1)


def scan(k: int, frame: str = "laser") -> LaserScan2D:
    return LaserScan2D(T0 + k * 10**8, -np.pi, np.pi / 18, np.full(36, 2.0), 0.1, 30.0, frame)


def odom_to_base(k: int) -> StaticTransform:
    return StaticTransform("odom", "base_link", se2(0.05 * k, 0.0, 0.01 * k))


def publish(session, topic: str, record) -> None:
    if topic in session.sinks:  # as on the network: a topic nobody subscribes to reaches no one
        session.deliver(topic, record)


def drive(session, node, tf_messages, scans: int = 6) -> None:
    """Odometry over the run, then per scan one /tf message (while they last) and the scan."""
    for k in range(5 * scans + 5):
        session.deliver("odom", WheelOdometry(T0 + k * 20_000_000, se2(0.01 * k, 0, 0), [0.5, 0, 0], [0, 0, 0]))
    for k in range(scans):
        if k < len(tf_messages):
            publish(session, "tf", tf_messages[k])
        session.deliver("scan", scan(k))
        while node.spin_once(0.0):   # a held scan, then the new one
            pass


def test_an_unchanging_mount_on_tf_localises_the_scans(caplog):
    session = FakeSession()
    node = make_node(session, scan_source="scan")
    drive(session, node, [[StaticTransform("base_link", "laser", MOUNT), odom_to_base(k)] for k in range(6)])
    # the first scan comes with the first message: one message cannot tell a mount from a motion, the
    # second does, and the first scan, held for it, is localised then
    assert session.stats["scan"].dropped == {}
    assert session.stats["scan"].processed == 6
    assert node.run_rows.stamps_ns == [scan(k).stamp_ns for k in range(6)]
    np.testing.assert_allclose(node.inputs.extrinsic("laser", lidar=False), MOUNT, atol=1e-12)
    assert node.inputs.extrinsics_source == "/tf (unchanging transforms)"


def test_the_robots_motion_on_tf_is_never_a_mount_even_while_it_stands_still():
    session = FakeSession()
    node = make_node(session, scan_source="scan")
    standing = [[StaticTransform("base_link", "laser", MOUNT), odom_to_base(0)] for _ in range(3)]
    drive(session, node, standing + [[odom_to_base(k)] for k in range(1, 4)])
    assert node.inputs.extrinsic("odom", lidar=False) is None  # odom -> base_link would make 'odom' a sensor frame
    assert session.stats["scan"].processed == 6


def test_a_mount_that_changes_is_dropped_for_good():
    session = FakeSession()
    node = make_node(session, scan_source="scan")
    joint = [se2(0.3, 0.0, 0.0)] * 3 + [se2(0.3, 0.0, 0.2), se2(0.3, 0.0, 0.0), se2(0.3, 0.0, 0.0)]
    drive(session, node, [[StaticTransform("base_link", "laser", T)] for T in joint])
    assert session.stats["scan"].processed == 3  # scans 0 to 2, before the joint moved
    node.inputs.drop_held()                        # the rest waited for a mount in vain
    assert session.stats["scan"].dropped == {"no_extrinsics": 3}
    assert node.inputs.extrinsic("laser", lidar=False) is None


def test_tf_static_wins_over_tf_for_the_same_frame():
    session = FakeSession()
    node = make_node(session, scan_source="scan")
    session.deliver("tf_static", [StaticTransform("base_link", "laser", MOUNT)])
    drive(session, node, [[StaticTransform("base_link", "laser", se2(0.5, 0.0, 0.0))] for _ in range(3)])
    np.testing.assert_allclose(node.inputs.extrinsic("laser", lidar=False), MOUNT, atol=1e-12)
    assert node.inputs.extrinsics_source == "/tf_static"
    assert session.stats["scan"].processed == 6
