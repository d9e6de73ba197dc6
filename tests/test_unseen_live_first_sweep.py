"""A sweep that reaches the live localiser before any odometry: held until the odometry over it
comes (bounded), not dropped. Before, the first sweep of a replay was dropped ('no_odometry')
whenever it arrived before the first odometry message (2 of 9 replays of a simulated bag), where
offline localises it. A simulated bag logs a start-stamped sweep at its header stamp, before the
odometry over its points."""

import socket
import threading
import time

import numpy as np
import pytest

from datasets.bag_writer import BagWriter
from datasets.live import LiveConfig, LiveSession
from datasets.records import LidarScan, OccupancyGrid, StaticTransform, WheelOdometry
from datasets.replay import ReplayConfig, replay_bag
from datasets.transforms import se2
from slam import live_held_scans
from slam.live_localize import LiveLocalizeConfig, LiveLocalizer
from tests.conftest import FakeSession

T0 = 1_700_000_000_000_000_000
SPEED = 0.5           # m/s along x
SWEEP_NS = 100_000_000
ODOM_NS = 20_000_000
LIDAR_Z = 1.0         # the LiDAR above base_link (tf_static)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def box_grid() -> OccupancyGrid:
    """A 10 m x 10 m room, walls one cell thick, and a pillar that fixes x along the drive."""
    cells = np.zeros((100, 100), dtype=np.int8)
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    cells[70:73, 20:23] = 100
    return OccupancyGrid(cells, 0.1, np.array([-5.0, -5.0]), "map")


def sweep(k: int) -> LidarScan:
    """Sweep k (start-stamped at T0 + k * 100 ms, points over 99 ms) in lidar_link, rays cast in the
    grid from the robot's true pose at the sweep's middle, at three heights."""
    grid = box_grid()
    x = SPEED * (k * SWEEP_NS + SWEEP_NS // 2) * 1e-9
    angles = np.deg2rad(np.arange(0.0, 360.0, 2.0))
    ranges = _cast(grid, x, angles)
    stamps = T0 + k * SWEEP_NS + np.linspace(0, 99_000_000, angles.size).astype(np.int64)
    points = np.concatenate([np.column_stack([ranges * np.cos(angles), ranges * np.sin(angles), np.full(angles.size, z)])
                             for z in (-0.6, -0.5, -0.4)])
    return LidarScan(T0 + k * SWEEP_NS, points, np.tile(stamps, 3), "lidar_link")


def _cast(grid: OccupancyGrid, x: float, angles: np.ndarray) -> np.ndarray:
    """The range to the first occupied cell along each angle from (x, 0), in 2 cm steps."""
    r = np.arange(0.05, 14.0, 0.02)
    xy = np.array([x, 0.0]) + r[:, None, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)[None]
    ij = np.clip(((xy - np.asarray(grid.origin_xy)) / grid.resolution_m).astype(int), 0, 99)
    hit = grid.data[ij[..., 1], ij[..., 0]] == 100
    return r[np.argmax(hit, axis=0)]


def odometry(k: int) -> WheelOdometry:
    stamp = k * ODOM_NS
    return WheelOdometry(T0 + stamp, se2(SPEED * stamp * 1e-9, 0.0, 0.0), [SPEED, 0, 0], [0, 0, 0])


MOUNT = StaticTransform("base_link", "lidar_link", np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, LIDAR_Z], [0, 0, 0, 1.0]]))




@pytest.fixture(scope="module")
def sweeps():
    return [sweep(k) for k in range(5)]


def make_node(session):
    return LiveLocalizer(box_grid(), session, LiveLocalizeConfig(particle_cloud_hz=0), np.zeros(3))


def replay_into_node(path, topics: tuple, rate: float, key: str, expected: int):
    """Replays `path` over loopback into a live localiser (make_node) until `expected` scans on `key`
    are processed or dropped (at most 10 s after the replay); returns the node and the replay's summary."""
    port = free_port()
    stop, ready = threading.Event(), threading.Event()
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",))) as rx:
        node = make_node(rx)
        runner = threading.Thread(target=node.run, args=(stop, ready))
        runner.start()
        try:
            ready.wait(30)
            with LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as tx:
                summary = replay_bag(path, tx, ReplayConfig(rate=rate, wait_for_subscribers_s=10.0, topics=topics))
            deadline = time.monotonic() + 10
            stats = node.inputs.stats[key]
            while stats.processed + sum(stats.dropped.values()) < expected and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            stop.set()
            runner.join(30)
    return node, summary


def test_a_sweep_before_any_odometry_is_held_and_localised_once_the_odometry_over_it_comes(sweeps):
    session = FakeSession(clock=time.monotonic_ns)
    node = make_node(session)
    session.deliver("tf_static", [MOUNT])
    session.deliver("points", sweeps[0])
    assert not node.spin_once(0.0) or session.stats["points"].processed == 0
    assert session.stats["points"].dropped == {}
    assert node.starved_message() == "scans arrive but none was localised (dropped: 1 no_odometry): no odometry on odom"
    session.deliver("odom", odometry(0))
    node.spin_once(0.0)                       # one pose: not yet a track over the sweep
    assert session.stats["points"].processed == 0 and session.stats["points"].dropped == {}
    session.deliver("odom", odometry(1))      # 20 ms: the sweep's end is within the extrapolation
    node.spin_once(0.0)
    assert session.stats["points"].processed == 1 and session.stats["points"].dropped == {}
    assert node.run_rows.stamps_ns == [sweeps[0].point_stamps_ns[0] + 49_500_000]   # its middle
    np.testing.assert_allclose(node.run_rows.poses[0][:2], [SPEED * 0.0495, 0.0], atol=0.05)
    node.spin_once(0.0)                       # handed over once: nothing left
    assert session.stats["points"].processed == 1


def test_a_held_sweep_waits_behind_newer_ones_and_is_dropped_once_its_hold_is_over(sweeps, monkeypatch):
    session = FakeSession(clock=time.monotonic_ns)
    node = make_node(session)
    session.deliver("tf_static", [MOUNT])
    session.deliver("points", sweeps[0])
    node.spin_once(0.0)
    session.deliver("points", sweeps[1])      # held behind it: the odometry may still come over both
    node.spin_once(0.0)
    assert session.stats["points"].dropped == {} and len(node.inputs.held) == 2
    time.sleep(live_held_scans.HOLD_S["no_odometry"] + 0.05)
    node.spin_once(0.0)
    node.spin_once(0.0)
    assert session.stats["points"].dropped == {"no_odometry": 2}
    monkeypatch.setitem(live_held_scans.HOLD_S, "no_odometry", 0.05)
    session.deliver("points", sweeps[2])
    node.spin_once(0.0)
    assert session.stats["points"].dropped == {"no_odometry": 2}
    time.sleep(0.1)
    node.spin_once(0.0)
    assert session.stats["points"].dropped == {"no_odometry": 3}
    assert session.stats["points"].processed == 0


def test_a_replay_whose_first_sweep_precedes_its_first_odometry_message_localises_that_sweep(sweeps, tmp_path):
    bag = tmp_path / "bag"
    with BagWriter(bag, fmt="ros2") as writer:
        writer.write_static_transforms([MOUNT], T0)
        for k, scan in enumerate(sweeps):
            writer.write("/points", scan)                       # logged at its header stamp, as the simulator does
        for k in range(len(sweeps) * SWEEP_NS // ODOM_NS + 1):
            writer.write("/odom", odometry(k), T0 + k * ODOM_NS + 10_000_000)   # 10 ms after its stamp
    # a quarter of real time: a loaded machine keeps up, and nothing is superseded
    node, summary = replay_into_node(bag, ("/points", "/odom", "/tf_static"), 0.25, "points", 5)
    assert summary["topics"]["/points"] == 5
    assert node.inputs.stats["points"].dropped == {}
    assert node.inputs.stats["points"].processed == 5
    assert abs(node.run_rows.stamps_ns[0] - (T0 + 49_500_000)) < 1000   # the first sweep's middle (float32 point times)
    truth = SPEED * (np.array(node.run_rows.stamps_ns) - T0) * 1e-9
    np.testing.assert_allclose(np.array(node.run_rows.poses)[:, 0], truth, atol=0.05)
