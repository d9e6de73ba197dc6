"""orchard-replay: a bag's messages on the wire, in order, with their timing scaled by the rate."""

import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from datasets import live_codec as lc
from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.errors import DatasetError, TopicError
from datasets.live import LiveConfig, LiveSession
from datasets.records import LaserScan2D, StaticTransform, WheelOdometry
from datasets.replay import ReplayConfig, replay_bag
from datasets.transforms import se2

T0 = 1_700_000_000_000_000_000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def localize_replayed(bag, map_yaml, out, *options, rate=2.0, topics=()):
    """`orchard-localize --live MAP --scan-topic /scan OPTIONS` on a free loopback port (scouting is
    off in every session), fed `bag` (its `topics`, () for all) at `rate`, stopped with Ctrl-C
    1.5 s after the replay: (its summary, its stderr lines); it must exit 0."""
    port = free_port()
    node = subprocess.Popen([sys.executable, "-c", "from slam.cli import localize_main; localize_main()", "--live",
                             "--map", str(map_yaml), "--scan-topic", "/scan", *options,
                             "--listen", f"tcp/127.0.0.1:{port}", "-o", str(out), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as session:
            sent = replay_bag(bag, session, ReplayConfig(rate=rate, topics=topics, wait_for_subscribers_s=120.0))
        assert sent["subscribers_matched"]
        time.sleep(1.5)
        node.send_signal(signal.SIGINT)
        stdout, stderr = node.communicate(timeout=60)
    finally:
        node.kill()
    assert node.returncode == 0, stderr
    return json.loads(stdout), stderr.splitlines()


def write_bag(path, fmt="ros2", seconds=1.0):
    """odom at 50 Hz, scan at 10 Hz, one tf_static: stamps T0 + k / rate."""
    with BagWriter(path, fmt=fmt) as writer:
        writer.write_static_transforms([StaticTransform("base_link", "laser", se2(0.3, 0.0, 0.0))], T0)
        for k in range(int(50 * seconds)):
            stamp = T0 + k * 20_000_000
            writer.write("/odom", WheelOdometry(stamp, se2(0.01 * k, 0.0, 0.0), [0.5, 0, 0], [0, 0, 0]))
            if k % 5 == 0:
                ranges = np.full(36, 2.0 + 0.01 * k)
                writer.write("/scan", LaserScan2D(stamp, -np.pi, np.pi / 18, ranges, 0.1, 30.0, "laser"))
    return path


def replay_into_subscriber(bag, cfg, inject=None, raw=False):
    port = free_port()
    got = {"/odom": [], "/scan": [], "/tf_static": []}
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",))) as rx, \
            LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as tx:
        for topic, msgtype in (("/odom", lc.ODOMETRY), ("/scan", lc.LASERSCAN), ("/tf_static", lc.TFMESSAGE)):
            sink = (lambda t: lambda item, arrival_ns: got[t].append((item, arrival_ns)))(topic)
            if raw:
                rx.subscribe_raw(topic, msgtype, sink)
            else:
                rx.subscribe(topic, msgtype, sink)
        summary = replay_bag(bag, tx, cfg, inject=inject)
        time.sleep(0.3)
        stats = {t: s.as_dict() for t, s in rx.stats.items()}
    return summary, got, stats


def test_ros2_bytes_go_out_as_stored_in_log_time_order(tmp_path):
    bag = write_bag(tmp_path / "bag")
    summary, got, _ = replay_into_subscriber(bag, ReplayConfig(rate=4.0, wait_for_subscribers_s=5.0), raw=True)
    with BagReader(bag) as reader:
        stored = {t: [raw for _, _, raw in reader.raw_messages([t])] for t in ("/odom", "/scan")}
    assert summary["topics"] == {"/odom": 50, "/scan": 10, "/tf_static": 1}
    assert [payload for payload, _ in got["/odom"]] == stored["/odom"]
    assert [payload for payload, _ in got["/scan"]] == stored["/scan"]
    # Messages never leave before their time: the last, 0.98 s into the bag, at 0.245 s at rate 4.
    assert summary["wall_s"] >= 0.98 / 4.0


def test_ros1_messages_arrive_as_the_same_records(tmp_path):
    bag = write_bag(tmp_path / "orchard.bag", fmt="ros1")
    _, got, stats = replay_into_subscriber(bag, ReplayConfig(rate=8.0, wait_for_subscribers_s=5.0))
    assert stats["/odom"]["malformed"] == 0
    odom = [record for record, _ in got["/odom"]]
    assert [r.stamp_ns for r in odom] == [T0 + k * 20_000_000 for k in range(50)]
    np.testing.assert_allclose(odom[10].T_odom_base, se2(0.1, 0.0, 0.0), atol=1e-12)
    scans = [record for record, _ in got["/scan"]]
    np.testing.assert_allclose(scans[2].ranges_m, np.full(36, 2.1), rtol=1e-6)
    (tf,) = got["/tf_static"][0][0]
    assert (tf.parent, tf.child) == ("base_link", "laser")


def test_latched_topics_are_published_again_for_late_joiners(tmp_path):
    bag = write_bag(tmp_path / "bag")
    _, got, _ = replay_into_subscriber(bag, ReplayConfig(rate=1.0, wait_for_subscribers_s=5.0, latched_every_s=0.2))
    assert len(got["/tf_static"]) >= 4


def test_the_inject_hook_drops_duplicates_and_corrupts_messages(tmp_path):
    bag = write_bag(tmp_path / "bag")

    def inject(topic, log_ns, payload):
        k = (log_ns - T0) // 20_000_000
        if topic == "/odom" and k % 10 == 3:
            return []                              # dropped
        if topic == "/odom" and k % 10 == 5:
            return [payload, payload]              # duplicated
        if topic == "/scan" and k == 25:
            return [payload[:20], payload]         # truncated copy first
        return [payload]

    summary, got, stats = replay_into_subscriber(bag, ReplayConfig(rate=8.0, wait_for_subscribers_s=5.0), inject)
    assert summary["topics"]["/odom"] == 50
    assert stats["/odom"]["received"] == 50 and stats["/odom"]["malformed"] == 0
    assert stats["/scan"] == {"received": 11, "processed": 0, "malformed": 1, "dropped": {}, "dropped_total": 0}
    assert len(got["/scan"]) == 10


def test_bad_replay_requests_name_the_problem(tmp_path):
    bag = write_bag(tmp_path / "bag")
    with pytest.raises(DatasetError, match="replay rate must be positive, got 0"):
        ReplayConfig(rate=0)
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{free_port()}",))) as session:
        with pytest.raises(TopicError, match=r"topic /nope not in bag \(topics: /odom, /scan, /tf_static\)"):
            replay_bag(bag, session, ReplayConfig(topics=("/nope",)))
        with pytest.raises(DatasetError, match="no such file or folder"):
            replay_bag(tmp_path / "missing", session)
        span = r"the bag spans 1\.0 s \(--start and --end count from its first message\)$"
        with pytest.raises(DatasetError, match=r"^replay range 30 s to the end is empty: " + span):
            replay_bag(bag, session, ReplayConfig(start_s=30.0))
        with pytest.raises(DatasetError, match=r"^replay range 0\.6 s to 0\.2 s is empty: " + span):
            replay_bag(bag, session, ReplayConfig(start_s=0.6, end_s=0.2))


def test_the_replay_command_reports_bad_input_in_one_line(tmp_path):
    code = "from datasets.cli import replay_main; replay_main()"
    result = subprocess.run([sys.executable, "-c", code, str(tmp_path / "missing.bag"), "--listen",
                             f"tcp/127.0.0.1:{free_port()}"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [f"orchard-replay: error: {tmp_path / 'missing.bag'}: no such file or folder"]
    result = subprocess.run([sys.executable, "-c", code, str(tmp_path), "--listen", "tcp/127.0.0.1"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "orchard-replay: error: endpoint 'tcp/127.0.0.1' is not <protocol>/<address>:<port> (e.g. tcp/127.0.0.1:7447)"]
