"""`orchard-replay BAG --start S`: the tf_static logged before S goes out with the first message, not
a second later at its first republication. Before, a 20 Hz LiDAR bag replayed from --start 3 into
the live localiser lost its first second of sweeps (20 dropped 'no_extrinsics')."""

import socket
import threading

from datasets import live_codec as lc
from datasets.bag_writer import BagWriter
from datasets.live import LiveConfig, LiveSession
from datasets.records import StaticTransform, WheelOdometry
from datasets.replay import ReplayConfig, replay_bag
from datasets.transforms import se2

T0 = 1_700_000_000_000_000_000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_replay_from_start_s_sends_the_tf_static_logged_before_it_first(tmp_path):
    bag = tmp_path / "bag"
    with BagWriter(bag, fmt="ros2") as writer:
        writer.write_static_transforms([StaticTransform("base_link", "laser", se2(0.3, 0.0, 0.0))], T0)
        for k in range(100):   # 2 s at 50 Hz
            writer.write("/odom", WheelOdometry(T0 + k * 20_000_000, se2(0.01 * k, 0, 0), [0.5, 0, 0], [0, 0, 0]))
    port = free_port()
    got, lock = [], threading.Lock()

    def sink(topic):
        def put(record, _arrival_ns):
            with lock:
                got.append(topic)
        return put

    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",))) as rx, \
            LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as tx:
        rx.subscribe("/odom", lc.ODOMETRY, sink("odom"))
        rx.subscribe("/tf_static", lc.TFMESSAGE, sink("tf_static"))
        summary = replay_bag(bag, tx, ReplayConfig(rate=1.0, start_s=0.5, end_s=1.2, wait_for_subscribers_s=10.0))
    assert summary["topics"] == {"/odom": 36, "/tf_static": 0}   # 0.5 s to 1.2 s of odometry
    assert "tf_static" in got[:2]    # with the first odometry message, not after 50 of them
