"""A recording with neither a mount from base_link nor odometry (the shared Ouster OS-1-128 bag:
/ouster/points, /ouster/imu, a reference pose and a tf_static of the sensor's own frames) replayed
into the live localiser: it said only the missing transform, and once that was given, 10 s later,
the missing odometry. Now both at once."""

import time

import numpy as np

from datasets.records import LidarScan, OccupancyGrid, WheelOdometry
from datasets.transforms import se2
from slam.live_localize import LiveLocalizeConfig, LiveLocalizer, LiveTopics
from tests.conftest import FakeSession

T0 = 1_700_000_000_000_000_000




def sweep(k: int) -> LidarScan:
    points = np.column_stack([np.linspace(1, 3, 64), np.zeros(64), np.zeros(64)])
    return LidarScan(T0 + k * 10**8, points, T0 + k * 10**8 + np.arange(64) * 1_000_000, "os_lidar")


def node_and_session():
    cells = np.zeros((40, 40), dtype=np.int8)
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    session = FakeSession(clock=time.monotonic_ns)
    node = LiveLocalizer(OccupancyGrid(cells, 0.1, np.array([-2.0, -2.0]), "map"), session,
                         LiveLocalizeConfig(particle_cloud_hz=0, topics=LiveTopics(points="/ouster/points")), np.zeros(3))
    return node, session


def test_sweeps_without_a_mount_or_any_odometry_are_told_both():
    node, session = node_and_session()
    for k in range(3):
        session.deliver("/ouster/points", sweep(k))
        node.spin_once(0.0)
    assert node.starved_message() == (
        "scans arrive but none was localised (dropped: 3 no_extrinsics): no transform from base_link to the scan's "
        "frame (tf_static, an unchanging one on tf, --T-base-lidar); and nothing on odom yet")


def test_with_odometry_coming_only_the_mount_is_told():
    node, session = node_and_session()
    session.deliver("odom", WheelOdometry(T0, se2(0, 0, 0), [0, 0, 0], [0, 0, 0]))
    for k in range(3):
        session.deliver("/ouster/points", sweep(k))
        node.spin_once(0.0)
    assert node.starved_message() == (
        "scans arrive but none was localised (dropped: 3 no_extrinsics): no transform from base_link to the scan's "
        "frame (tf_static, an unchanging one on tf, --T-base-lidar)")
