"""`--namespace` on one side only: the localiser says where the scans arrive instead. Before, a
localiser under --namespace robot1 fed by a replay without one said, after its notice time, "no scan
on robot1/points or robot1/scan yet: still waiting, and no process is connected (nothing has
connected to ...)" once the replay had ended (and the replay only that nobody subscribed)."""

import socket
import time

import numpy as np

from datasets.live import LiveConfig, LiveSession
from datasets.live_codec import POINTCLOUD2, MessageBuilder
from datasets.records import LidarScan, OccupancyGrid
from slam.live_localize import LiveLocalizeConfig, LiveLocalizer


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def grid() -> OccupancyGrid:
    cells = np.zeros((50, 50), dtype=np.int8)
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    return OccupancyGrid(cells, 0.1, np.array([-2.5, -2.5]), "map")


def sweep_message():
    points = np.column_stack([np.linspace(1, 2, 32), np.zeros(32), np.zeros(32)])
    scan = LidarScan(1_700_000_000_000_000_000, points, np.full(32, 1_700_000_000_000_000_000), "lidar_link")
    return MessageBuilder("humble").record(scan)[1]


def starved_after_a_sweep(rx_namespace: str, tx_namespace: str) -> str | None:
    port = free_port()
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",), namespace=rx_namespace)) as rx:
        node = LiveLocalizer(grid(), rx, LiveLocalizeConfig(particle_cloud_hz=0), np.zeros(3))
        with LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",), namespace=tx_namespace)) as tx:
            publisher = tx.publisher("points", POINTCLOUD2, drop_when_congested=False)
            deadline = time.monotonic() + 5   # the connection made and a sweep through: seconds on a loaded machine
            while time.monotonic() < deadline and not node.inputs.stats["points"].received:
                publisher.put(sweep_message())
                time.sleep(0.1)
            node.spin_once(0.5)
        return node.starved_message()


def test_scans_under_another_namespace_are_named_with_this_nodes():
    assert starved_after_a_sweep("robot1", "") == (
        "no scan on robot1/points or robot1/scan yet, but they arrive on points: published under another "
        "--namespace than this node's (robot1)")
    assert starved_after_a_sweep("", "robot2") == (
        "no scan on points or scan yet, but they arrive on robot2/points: published under another --namespace "
        "than this node's (none)")


def test_scans_on_the_nodes_own_key_are_not_taken_for_another_namespace():
    assert starved_after_a_sweep("robot1", "robot1") == (
        "scans arrive but none was localised (dropped: 1 no_extrinsics): no transform from base_link to the scan's "
        "frame (tf_static, an unchanging one on robot1/tf, --T-base-lidar); and nothing on robot1/odom yet")
