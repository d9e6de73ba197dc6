"""The live wire: CDR round trips of the live types, strict decoding, keys, endpoints, buffers, sessions."""

import socket
import threading
import time

import numpy as np
import pytest

from datasets import live_codec as lc
from datasets.live_buffer import LatestBuffer, TopicStats
from datasets.live_config import LiveConfig, TransportError, check_endpoint, key_expr
from datasets.records import LaserScan2D, LidarScan, WheelOdometry
from datasets.transforms import se2


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(condition, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


@pytest.fixture()
def builder():
    return lc.MessageBuilder()


def roundtrip(msgtype, message):
    return lc.message_to_record(msgtype, lc.decode(msgtype, lc.encode(msgtype, message)))


# --- CDR and records ---------------------------------------------------------------------------

def test_odometry_scan_and_cloud_survive_the_cdr_round_trip(builder):
    odom = WheelOdometry(1_700_000_000_123_456_789, se2(1.5, -2.0, 0.7), [0.5, 0, 0], [0, 0, 0.1])
    back = roundtrip(*builder.record(odom))
    assert back.stamp_ns == odom.stamp_ns
    np.testing.assert_allclose(back.T_odom_base, odom.T_odom_base, atol=1e-12)
    np.testing.assert_allclose(back.angular_radps, [0, 0, 0.1])

    ranges = np.array([1.0, np.inf, 2.5, 30.0])
    scan = LaserScan2D(5_000_000_000, -np.pi, 0.5, ranges, 0.1, 30.0, "base_link")
    back = roundtrip(*builder.record(scan))
    np.testing.assert_allclose(back.ranges_m, ranges, rtol=1e-7)
    assert (back.angle_min_rad, back.frame) == (pytest.approx(-np.pi), "base_link")

    rng = np.random.default_rng(1)
    points = rng.uniform(-20, 20, (500, 3))
    stamps = 7_000_000_000 + np.sort(rng.integers(0, 100_000_000, 500))
    cloud = LidarScan(7_000_000_000, points, stamps, "lidar_link")
    back = roundtrip(*builder.record(cloud))
    np.testing.assert_allclose(back.points, points, atol=1e-5)  # float32 on the wire
    np.testing.assert_array_equal(back.point_stamps_ns, stamps)


def test_pose_twist_tf_and_particles_round_trip(builder):
    cov = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.0], [0.0, 0.0, 0.02]])
    pose = roundtrip(lc.POSE_COV_STAMPED, builder.pose_with_covariance(42, "map", [3.0, -1.0, 2.5], cov))
    assert (pose.stamp_ns, pose.frame) == (42, "map")
    np.testing.assert_allclose(pose.pose, [3.0, -1.0, 2.5], atol=1e-12)
    np.testing.assert_allclose(pose.covariance, cov)

    assert roundtrip(lc.TWIST, builder.twist(0.8, -0.3)) == lc.VelocityCommand(0.8, -0.3)

    tf = roundtrip(lc.TFMESSAGE, builder.transform("map", "odom", [1.0, 2.0, -0.5], 9))
    assert [(t.parent, t.child) for t in tf] == [("map", "odom")]
    np.testing.assert_allclose(tf[0].T_parent_child, se2(1.0, 2.0, -0.5), atol=1e-12)

    particles = np.random.default_rng(0).uniform(-3, 3, (2000, 3))
    back = roundtrip(lc.POSE_ARRAY, builder.pose_array(9, "map", particles))
    np.testing.assert_allclose(back, particles, atol=1e-9)


def test_the_particle_cloud_laid_out_by_numpy_is_rosbags_cdr_to_the_byte(builder):
    rng = np.random.default_rng(1)
    for frame in ("", "m", "map", "mapp", "map1234", "robot_1/map"):   # every padding of the frame name
        for n in (0, 1, 3, 2000):
            for stamp in (0, 9, 1_800_000_000_123_456_789):
                poses = rng.normal(size=(n, 3)) * [10.0, 10.0, 4.0]
                assert builder.pose_array_cdr(stamp, frame, poses) == \
                    lc.encode(lc.POSE_ARRAY, builder.pose_array(stamp, frame, poses))


def test_the_pose_and_tf_laid_out_directly_are_rosbags_cdr_of_the_same_values(builder):
    rng = np.random.default_rng(2)
    for frame in ("", "m", "map", "mapp", "map1234", "robot_1/map"):   # every padding of the frame name
        for stamp in (0, 9, 1_800_000_000_123_456_789):
            pose = rng.normal(size=3) * [10.0, 10.0, 4.0]
            a = rng.normal(size=(3, 3))
            cov = a @ a.T
            for msgtype, fast, built in (
                    (lc.POSE_COV_STAMPED, builder.pose_with_covariance_cdr(stamp, frame, pose, cov),
                     builder.pose_with_covariance(stamp, frame, pose, cov)),
                    (lc.TFMESSAGE, builder.transform_cdr(frame, "odom", pose, stamp), builder.transform(frame, "odom", pose, stamp))):
                message = lc.decode(msgtype, fast)
                assert lc.encode(msgtype, message) == fast                 # rosbags' layout, to the byte
                assert len(fast) == len(lc.encode(msgtype, built))
                mine = message.pose.pose if msgtype == lc.POSE_COV_STAMPED else message.transforms[0].transform
                theirs = built.pose.pose if msgtype == lc.POSE_COV_STAMPED else built.transforms[0].transform
                for q in ("orientation", "position") if msgtype == lc.POSE_COV_STAMPED else ("rotation", "translation"):
                    for axis in ("x", "y", "z", "w") if q in ("orientation", "rotation") else ("x", "y", "z"):
                        assert getattr(getattr(mine, q), axis) == pytest.approx(getattr(getattr(theirs, q), axis), abs=1e-15)
            back = lc.message_to_record(lc.POSE_COV_STAMPED, lc.decode(lc.POSE_COV_STAMPED, builder.pose_with_covariance_cdr(
                stamp, frame, pose, cov)))
            assert (back.stamp_ns, back.frame) == (stamp, frame)
            np.testing.assert_array_equal(back.covariance, cov)
            np.testing.assert_allclose(back.pose, [pose[0], pose[1], np.angle(np.exp(1j * pose[2]))], atol=1e-12)


def test_random_bytes_truncated_cdr_and_other_types_are_malformed(builder):
    odom = lc.encode(*builder.record(WheelOdometry(1, se2(0, 0, 0))))
    twist = lc.encode(lc.TWIST, builder.twist(0.1, 0.2))
    with pytest.raises(lc.MalformedMessageError, match="without a CDR encapsulation header"):
        lc.decode(lc.ODOMETRY, b"\x17\x99garbage")
    with pytest.raises(lc.MalformedMessageError, match="nav_msgs/msg/Odometry: cannot decode"):
        lc.decode(lc.ODOMETRY, odom[: len(odom) // 2])
    with pytest.raises(lc.MalformedMessageError, match="cannot decode 52 bytes"):
        lc.decode(lc.ODOMETRY, twist)
    with pytest.raises(lc.MalformedMessageError, match="geometry_msgs/msg/Twist"):
        lc.decode(lc.TWIST, odom)
    rng = np.random.default_rng(3)
    accepted = 0
    for _ in range(300):
        payload = b"\x00\x01\x00\x00" + rng.bytes(int(rng.integers(0, 400)))
        for msgtype in (lc.POINTCLOUD2, lc.LASERSCAN, lc.ODOMETRY, lc.POSE_COV_STAMPED, lc.TWIST):
            try:
                lc.message_to_record(msgtype, lc.decode(msgtype, payload))
                accepted += 1
            except lc.MalformedMessageError:
                pass
    assert accepted == 0


def test_ros1_messages_convert_field_by_field_to_ros2():
    from rosbags.typesys import Stores, get_typestore

    ros1 = get_typestore(Stores.ROS1_NOETIC).types
    header = ros1["std_msgs/msg/Header"](seq=7, stamp=ros1["builtin_interfaces/msg/Time"](sec=3, nanosec=5), frame_id="odom")
    point = ros1["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=0.0)
    quat = ros1["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    pose = ros1["geometry_msgs/msg/PoseWithCovariance"](pose=ros1["geometry_msgs/msg/Pose"](position=point, orientation=quat),
                                                      covariance=np.zeros(36))
    vec = ros1["geometry_msgs/msg/Vector3"](x=0.5, y=0.0, z=0.0)
    twist = ros1["geometry_msgs/msg/TwistWithCovariance"](twist=ros1["geometry_msgs/msg/Twist"](linear=vec, angular=vec),
                                                        covariance=np.zeros(36))
    msg = ros1["nav_msgs/msg/Odometry"](header=header, child_frame_id="base_link", pose=pose, twist=twist)
    record = roundtrip(lc.ODOMETRY, lc.ros1_to_ros2(msg, lc.ODOMETRY))
    assert (record.stamp_ns, record.frame, record.child_frame) == (3_000_000_005, "odom", "base_link")
    np.testing.assert_allclose(record.T_odom_base[:3, 3], [1.0, 2.0, 0.0])


# --- keys and endpoints ------------------------------------------------------------------------

def test_keys_follow_the_bridge_and_rmw_zenoh_layouts():
    assert key_expr("/scan", lc.LASERSCAN, LiveConfig()) == "scan"
    assert key_expr("/tf_static", lc.TFMESSAGE, LiveConfig(namespace="/robot1")) == "robot1/tf_static"
    rmw = LiveConfig(key_style="rmw_zenoh", domain_id=3)
    assert key_expr("/cmd_vel", lc.TWIST, rmw) == (
        "3/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a")
    with pytest.raises(TransportError, match="topic 'bad topic' is not a ROS name"):
        key_expr("bad topic", lc.TWIST, LiveConfig())


def test_endpoints_must_name_a_protocol_address_and_port():
    assert check_endpoint("tcp/127.0.0.1:7447") == "tcp/127.0.0.1:7447"
    assert check_endpoint("tls/robot.local:7447") == "tls/robot.local:7447"
    with pytest.raises(TransportError, match=r"endpoint 'tcp/127.0.0.1' is not <protocol>/<address>:<port>"):
        LiveConfig(listen=("tcp/127.0.0.1",))
    with pytest.raises(TransportError, match="port 70000 is out of range"):
        LiveConfig(connect=("tcp/127.0.0.1:70000",))
    with pytest.raises(TransportError, match="key style must be one of bridge, rmw_zenoh"):
        LiveConfig(key_style="dds")


def test_no_endpoint_means_the_default_loopback_listener_and_connect_alone_listens_nowhere(tmp_path):
    import json

    from datasets.live import zenoh_config

    default = zenoh_config(LiveConfig())
    assert json.loads(default.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(default.get_json("scouting/multicast/enabled")) is False
    assert json.loads(default.get_json("scouting/gossip/enabled")) is False
    client = zenoh_config(LiveConfig(connect=("tcp/127.0.0.1:7999",)))
    assert json.loads(client.get_json("listen/endpoints")) == []
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(TransportError, match="bad.json5: not a valid Zenoh configuration"):
        zenoh_config(LiveConfig(zenoh_config=bad))


def test_the_tls_example_configuration_loads():
    import json
    from pathlib import Path

    from datasets.live import zenoh_config

    example = Path(__file__).resolve().parents[1] / "examples" / "zenoh_tls.json5"
    config = zenoh_config(LiveConfig(zenoh_config=example))
    assert json.loads(config.get_json("listen/endpoints")) == ["tls/127.0.0.1:7448"]
    assert json.loads(config.get_json("transport/auth/usrpwd/user")) == "orchard"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False


# --- buffers -----------------------------------------------------------------------------------

def test_a_slow_consumer_gets_the_newest_item_and_every_other_is_counted():
    stats = TopicStats("points")
    buffer = LatestBuffer(stats, capacity=2)
    for k in range(10):
        buffer.put(k, arrival_ns=k)
    assert len(buffer) == 2
    assert buffer.take_newest() == (9, 9)
    assert stats.dropped == {"buffer_full": 8, "superseded": 1}
    assert buffer.take_newest() is None


# --- sessions ----------------------------------------------------------------------------------

def test_a_subscriber_counts_and_skips_malformed_payloads_and_keeps_running(builder):
    from datasets.live import LiveSession

    port = free_port()
    got = []
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",))) as rx, \
            LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as tx:
        stats = rx.subscribe("odom", lc.ODOMETRY, lambda record, arrival_ns: got.append(record.stamp_ns))
        pub = tx.publisher("odom", lc.ODOMETRY)
        assert wait_until(lambda: pub.matched)
        good = lc.encode(lc.ODOMETRY, builder.record(WheelOdometry(11, se2(1, 2, 0)))[1])
        bad = [b"\x00\x01\x00\x00" + bytes(range(40)), good[:30], lc.encode(lc.TWIST, builder.twist(1, 1)), b""]
        for payload in bad + [good]:
            pub.put_bytes(payload)
        assert wait_until(lambda: stats.received == 5)
    assert got == [11]
    assert (stats.received, stats.malformed) == (5, 4)


def test_keys_with_a_namespace_do_not_reach_another_namespace(builder):
    from datasets.live import LiveSession

    port = free_port()
    got = []
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",), namespace="robot1")) as rx, \
            LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",), namespace="robot2")) as other, \
            LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",), namespace="robot1")) as same:
        rx.subscribe("cmd_vel", lc.TWIST, lambda record, arrival_ns: got.append(record))
        p_other, p_same = other.publisher("cmd_vel", lc.TWIST), same.publisher("cmd_vel", lc.TWIST)
        assert wait_until(lambda: p_same.matched)
        p_other.put(builder.twist(9.0, 9.0))
        p_same.put(builder.twist(0.5, 0.1))
        assert wait_until(lambda: len(got) == 1)
        time.sleep(0.1)
    assert got == [lc.VelocityCommand(0.5, 0.1)]


def test_a_session_opens_only_the_loopback_listener_it_was_given():
    import subprocess
    import sys

    import psutil

    port = free_port()
    code = ("import time; from datasets.live import LiveSession, LiveConfig; "
            f"s = LiveSession(LiveConfig(listen=('tcp/127.0.0.1:{port}',))); print('up', flush=True); time.sleep(30)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up"
        connections = psutil.Process(proc.pid).net_connections(kind="inet")
    finally:
        proc.kill()
        proc.wait()
    listening = [(c.laddr.ip, c.laddr.port) for c in connections if c.status == psutil.CONN_LISTEN]
    udp = [c for c in connections if c.type == socket.SOCK_DGRAM]
    assert listening == [("127.0.0.1", port)]
    assert udp == []
    assert all(c.laddr.ip == "127.0.0.1" for c in connections)


def test_stop_on_signals_turns_sigterm_into_a_stop_event():
    import os
    import signal

    from datasets.live_signals import stop_on_signals

    with stop_on_signals() as stop:
        threading.Timer(0.05, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
        assert stop.wait(5.0)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


SET_AT_EVERY_POINT_OF_A_WAIT = """
import sys
from datasets.live_signals import SignalSafeEvent

def profile_events_of_a_wait() -> int:
    stop, count = SignalSafeEvent(), [0]
    sys.setprofile(lambda frame, event, arg: count.__setitem__(0, count[0] + 1))
    stop.wait(0.0)
    sys.setprofile(None)
    return count[0]

points = profile_events_of_a_wait()
for k in range(points):
    stop, seen = SignalSafeEvent(), [0]

    def set_at_point_k(frame, event, arg):
        if seen[0] == k:
            sys.setprofile(None)
            stop.set()
        seen[0] += 1

    sys.setprofile(set_at_point_k)
    stop.wait(0.05)
    sys.setprofile(None)
    assert stop.is_set()
print(points)
"""


def test_a_stop_set_by_a_signal_handler_at_any_point_of_a_wait_never_deadlocks():
    """A signal's handler runs in the main thread between any two of its steps, also inside
    stop.wait(): set the event at every call and return inside a wait, in turn (threading.Event
    deadlocks at the first point after it took its lock: the live sim once hung on SIGTERM)."""
    import subprocess
    import sys

    try:
        run = subprocess.run([sys.executable, "-c", SET_AT_EVERY_POINT_OF_A_WAIT], capture_output=True, text=True,
                             timeout=60)
    except subprocess.TimeoutExpired:
        raise AssertionError("stop.set() from inside stop.wait() deadlocked") from None
    assert run.returncode == 0, run.stderr
    assert int(run.stdout) >= 5  # the points tried: every call and return of a wait


def test_rmw_zenoh_keys_carry_the_type_so_another_type_never_matches(builder):
    from datasets.live import LiveSession

    port = free_port()
    style = {"key_style": "rmw_zenoh", "domain_id": 7}
    got = []
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",), **style)) as rx, \
            LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",), **style)) as tx:
        stats = rx.subscribe("cmd_vel", lc.TWIST, lambda record, arrival_ns: got.append(record))
        wrong = tx.publisher("cmd_vel", lc.POSE_COV_STAMPED)
        right = tx.publisher("cmd_vel", lc.TWIST)
        assert wait_until(lambda: right.matched)
        assert not wrong.matched
        wrong.put(builder.pose_with_covariance(1, "map", [0, 0, 0], np.eye(3)))
        right.put(builder.twist(0.3, 0.0))
        assert wait_until(lambda: len(got) == 1)
    assert got == [lc.VelocityCommand(0.3, 0.0)]
    assert (stats.received, stats.malformed) == (1, 0)
