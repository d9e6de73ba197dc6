"""Starting the live processes as a new user does: in either order, with a topic name that does not
exist, without odometry, twice on one port. On the development machine at load 15-20 the localiser
took 11-26 s to subscribe, longer than orchard-replay's 5 s --wait: the replay published anyway and
the first 6.9 s of a 25 s bag were lost (position RMSE 2.47 m instead of 0.035 m, the initial pose
applied 2.5 m late), with no word from either process; the localiser said nothing about a topic
that never came, and a second one on a taken port ended with Zenoh's Rust source path."""

import logging
import socket
import threading

import numpy as np
import pytest

from datasets import live_codec as lc
from datasets.bag_writer import BagWriter
from datasets.live import LiveSession
from datasets.live_config import LiveConfig, TransportError
from datasets.records import LaserScan2D, OccupancyGrid, StaticTransform, WheelOdometry
from datasets.replay import ReplayConfig, replay_bag
from datasets.transforms import se2
from slam.live_localize import LiveLocalizeConfig, LiveLocalizer, LiveTopics
from tests.conftest import FakeSession

T0 = 1_700_000_000_000_000_000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]




def open_grid() -> OccupancyGrid:
    cells = np.zeros((100, 100), dtype=np.int8)
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    return OccupancyGrid(cells, 0.1, np.array([-5.0, -5.0]), "map")


def make_node(session, **cfg):
    return LiveLocalizer(open_grid(), session, LiveLocalizeConfig(particle_cloud_hz=0, **cfg), np.zeros(3))


def test_the_localiser_says_where_it_listens_and_what_it_waits_for():
    node = make_node(FakeSession(LiveConfig(namespace="robot1")), topics=LiveTopics(points="/velodyne_points"))
    assert node.ready_line() == ("ready (listening on tcp/127.0.0.1:7447): waiting for robot1/velodyne_points or "
                                 "robot1/scan, robot1/odom and robot1/tf_static (or unchanging mounts on robot1/tf)")
    node = make_node(FakeSession(LiveConfig(connect=("tcp/127.0.0.1:7450",))), scan_source="scan")
    assert node.ready_line() == ("ready (connected to tcp/127.0.0.1:7450): waiting for scan, odom and tf_static "
                                 "(or unchanging mounts on tf)")


def test_a_scan_topic_that_never_comes_is_named_after_the_notice_time(caplog):
    node = make_node(FakeSession(), topics=LiveTopics(points="/velodyne_points"), starved_notice_s=0.2)
    stop = threading.Event()
    with caplog.at_level(logging.INFO, logger="orchard.localize"):
        runner = threading.Thread(target=node.run, args=(stop,))
        runner.start()
        threading.Timer(0.6, stop.set).start()
        runner.join(5)
    assert [r.getMessage() for r in caplog.records] == [
        "ready (listening on tcp/127.0.0.1:7447): waiting for velodyne_points or scan, odom and tf_static "
        "(or unchanging mounts on tf)",
        "after 0.2 s: no scan on velodyne_points or scan yet: still waiting (is the topic name, --namespace or "
        "endpoint right?)"]


def test_scans_without_odometry_or_extrinsic_say_what_is_missing():
    session = FakeSession()
    node = make_node(session, scan_source="scan")
    assert node.starved_message() == ("no scan on scan yet: still waiting (is the topic name, --namespace or "
                                      "endpoint right?)")
    for k in range(3):
        session.deliver("scan", LaserScan2D(T0 + k * 10**8, -np.pi, np.pi / 18, np.full(36, 2.0), 0.1, 30.0, "base_link"))
        node.spin_once(0.0)
    assert node.starved_message() == "scans arrive but none was localised (dropped: 3 no_odometry): no odometry on odom"
    node.inputs.drop_held()   # given up, as at the end of their hold: the odometry below would place them
    for k in range(40):
        session.deliver("odom", WheelOdometry(T0 + k * 20_000_000, se2(0.01 * k, 0, 0), [0.5, 0, 0], [0, 0, 0]))
    for k in range(4):   # a frame that /tf_static does not name
        session.deliver("scan", LaserScan2D(T0 + (3 + k) * 10**8, -np.pi, np.pi / 18, np.full(36, 2.0), 0.1, 30.0, "laser"))
        node.spin_once(0.0)
    assert node.starved_message() == ("scans arrive but none was localised (dropped: 4 no_extrinsics, 3 no_odometry): "
                                      "no transform from base_link to the scan's frame (tf_static, an unchanging one on tf, "
                                      "--T-base-lidar)")
    session.deliver("scan", LaserScan2D(T0 + 7 * 10**8, -np.pi, np.pi / 18, np.full(36, 2.0), 0.1, 30.0, "base_link"))
    node.spin_once(0.0)
    assert session.stats["scan"].processed == 1
    assert node.starved_message() is None


def test_a_replay_nobody_listens_to_says_it_publishes_anyway(tmp_path, caplog):
    bag = tmp_path / "bag"
    with BagWriter(bag, fmt="ros2") as writer:
        writer.write_static_transforms([StaticTransform("base_link", "laser", se2(0.3, 0.0, 0.0))], T0)
        for k in range(5):
            writer.write("/odom", WheelOdometry(T0 + k * 20_000_000, se2(0.01 * k, 0, 0), [0.5, 0, 0], [0, 0, 0]))
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{free_port()}",))) as session, \
            caplog.at_level(logging.WARNING, logger="orchard.live"):
        summary = replay_bag(bag, session, ReplayConfig(rate=10.0, wait_for_subscribers_s=0.3))
    assert summary["subscribers_matched"] is False
    assert [r.getMessage() for r in caplog.records] == [
        "no subscriber of /odom within 0.3 s: publishing anyway; a consumer that starts later misses the start "
        "of the bag (start it first, or raise --wait)"]


def test_a_second_process_on_a_taken_port_is_told_so_in_one_line():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with LiveSession(LiveConfig(listen=(endpoint,))):
        with pytest.raises(TransportError) as error:
            LiveSession(LiveConfig(listen=(endpoint,)))
    assert str(error.value) == (f"cannot listen on {endpoint}: another process listens there "
                                "(stop it, or give this one another port with --listen)")
