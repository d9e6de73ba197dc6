"""A bag whose LiDAR is recorded in its driver's own message type (Livox's CustomMsg, raw packets)
says so: orchard-info notes it and orchard-odometry's refusal names it with what gives PointCloud2.

Before, on the 8 s orchard-rows bag with its sweeps rewritten as livox_ros_driver2/msg/CustomMsg on
/livox/lidar, orchard-info listed the topic without a word and orchard-odometry ended with 'no LiDAR
(PointCloud2) topic in ... (topics: /fix, /imu, /livox/lidar, /odom, /scan, /tf_static)'.
"""

import json

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from typer.testing import CliRunner

CUSTOM_POINT = "uint32 offset_time\nfloat32 x\nfloat32 y\nfloat32 z\nuint8 reflectivity\nuint8 tag\nuint8 line\n"
CUSTOM_MSG = ("std_msgs/Header header\nuint64 timebase\nuint32 point_num\nuint8 lidar_id\nuint8[3] rsvd\n"
              "livox_ros_driver2/CustomPoint[] points\n")
LINE = ("/livox/lidar carries livox_ros_driver2/msg/CustomMsg, Livox's own point format (its driver publishes "
        "PointCloud2 with xfer_format 0), which is not read")


def _livox_bag(path, with_imu=False):
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register({**get_types_from_msg(CUSTOM_POINT, "livox_ros_driver2/msg/CustomPoint"),
                    **get_types_from_msg(CUSTOM_MSG, "livox_ros_driver2/msg/CustomMsg")})
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    Point, Msg = store.types["livox_ros_driver2/msg/CustomPoint"], store.types["livox_ros_driver2/msg/CustomMsg"]
    with Writer(path, version=8) as writer:
        lidar = writer.add_connection("/livox/lidar", "livox_ros_driver2/msg/CustomMsg", typestore=store)
        for k in range(3):
            t_ns = 1_700_000_000_000_000_000 + k * 100_000_000
            points = [Point(offset_time=1000 * i, x=float(i), y=1.0, z=0.5, reflectivity=10, tag=0, line=i % 6)
                      for i in range(60)]
            msg = Msg(header=Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="livox_frame"),
                      timebase=t_ns, point_num=60, lidar_id=0, rsvd=np.zeros(3, np.uint8), points=points)
            writer.write(lidar, t_ns, store.serialize_cdr(msg, "livox_ros_driver2/msg/CustomMsg"))
        if with_imu:
            imu = writer.add_connection("/livox/imu", "sensor_msgs/msg/Imu", typestore=store)
            Vector3, Quaternion = store.types["geometry_msgs/msg/Vector3"], store.types["geometry_msgs/msg/Quaternion"]
            for k in range(20):
                t_ns = 1_700_000_000_000_000_000 + k * 5_000_000
                sample = store.types["sensor_msgs/msg/Imu"](
                    header=Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="livox_frame"),
                    orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=np.zeros(9),
                    angular_velocity=Vector3(x=0.0, y=0.0, z=0.0), angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=Vector3(x=0.0, y=0.0, z=9.81), linear_acceleration_covariance=np.zeros(9))
                writer.write(imu, t_ns, store.serialize_cdr(sample, "sensor_msgs/msg/Imu"))
    return path


def test_orchard_info_names_a_livox_custom_msg_topic(tmp_path):
    from datasets.cli import info_app

    bag = _livox_bag(tmp_path / "livox")
    result = CliRunner().invoke(info_app, [str(bag)])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-info: error: {bag}: no usable topics (LiDAR, IMU, odometry, scans, poses, GNSS or TF); found "
        f"/livox/lidar (livox_ros_driver2/msg/CustomMsg): {LINE}")


def test_beside_other_topics_it_is_a_note(tmp_path):
    from datasets.cli import info_app

    bag = _livox_bag(tmp_path / "livox", with_imu=True)
    result = CliRunner().invoke(info_app, [str(bag), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["notes"] == [LINE]


def test_orchard_odometry_names_it_in_its_refusal(tmp_path):
    from slam.cli import odometry_app

    bag = _livox_bag(tmp_path / "livox")
    result = CliRunner().invoke(odometry_app, [str(bag), "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-odometry: error: no LiDAR (PointCloud2) topic in {bag} (topics: /livox/lidar): {LINE}")


def test_orchard_map_names_it_in_its_refusal(tmp_path):
    from slam.cli import map_app

    bag = _livox_bag(tmp_path / "livox")
    result = CliRunner().invoke(map_app, [str(bag), "-o", str(tmp_path / "map")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-map: error: no PointCloud2 or LaserScan topic in {bag} (topics: /livox/lidar): {LINE}")


def _sim_bag_with_livox_sweeps(path, end_s=3.0):
    """The simulated bag's first seconds with /points rewritten as CustomMsg on /livox/lidar (a few
    points of each sweep), its /scan, /odom and /tf_static as they are."""
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    from datasets.sim import cached_run

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register({**get_types_from_msg(CUSTOM_POINT, "livox_ros_driver2/msg/CustomPoint"),
                    **get_types_from_msg(CUSTOM_MSG, "livox_ros_driver2/msg/CustomMsg")})
    Point, Msg = store.types["livox_ros_driver2/msg/CustomPoint"], store.types["livox_ros_driver2/msg/CustomMsg"]
    with AnyReader([Path(cached_run("orchard-rows", 20.0, 0) / "bag")], default_typestore=store) as reader, \
            Writer(path, version=8) as writer:
        out = {}
        start = reader.start_time
        for conn, t_ns, raw in reader.messages([c for c in reader.connections if c.topic in
                                                ("/points", "/scan", "/odom", "/tf_static")]):
            if t_ns - start > end_s * 1e9:
                break
            msg = reader.deserialize(raw, conn.msgtype)
            topic, msgtype = conn.topic, conn.msgtype
            if topic == "/points":
                topic, msgtype = "/livox/lidar", "livox_ros_driver2/msg/CustomMsg"
                points = [Point(offset_time=0, x=1.0, y=0.0, z=0.0, reflectivity=0, tag=0, line=0)] * 10
                msg = Msg(header=msg.header, timebase=t_ns, point_num=10, lidar_id=0, rsvd=np.zeros(3, np.uint8),
                          points=points)
            if topic not in out:
                out[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(out[topic], t_ns, store.serialize_cdr(msg, msgtype))
    return path


def test_orchard_map_that_falls_back_to_the_laser_scan_says_why(tmp_path):
    from slam.cli import map_app

    bag = _sim_bag_with_livox_sweeps(tmp_path / "livox")
    result = CliRunner().invoke(map_app, [str(bag), "-o", str(tmp_path / "map")])
    assert result.exit_code == 0, result.output
    line = f"{LINE}: mapped from the LaserScan /scan in 2D"
    assert f"orchard-map: warning: {line}" in result.output.splitlines()
    assert line in json.loads((tmp_path / "map" / "summary.json").read_text())["warnings"]
