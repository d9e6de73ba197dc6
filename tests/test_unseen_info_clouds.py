"""orchard-info on clouds as other drivers write them: an organised cloud (one row per beam, the
beams without a return padded with NaN) gives its rows and the points with a return; a topic whose
header.frame_id is empty says so.

Before, a 16-row organised copy of the simulated sweep read '28624 points' where 15806 had a
return (the odometry reads those), and an empty frame_id left the frame line out without a word.
"""

import json

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

TS = get_typestore(Stores.ROS2_HUMBLE)
T0 = TS.types["builtin_interfaces/msg/Time"](sec=1_700_000_000, nanosec=0)


def _header(frame):
    return TS.types["std_msgs/msg/Header"](stamp=T0, frame_id=frame)


def _organised_cloud(frame):
    """4 rows of 3 points, 5 of them padding (NaN, or zeros as some drivers write)."""
    PointField = TS.types["sensor_msgs/msg/PointField"]
    xyz = np.arange(36, dtype=np.float32).reshape(12, 3) + 1.0
    xyz[[1, 4, 5]] = np.nan
    xyz[[8, 11]] = 0.0
    fields = [PointField(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate("xyz")]
    return TS.types["sensor_msgs/msg/PointCloud2"](
        header=_header(frame), height=4, width=3, fields=fields, is_bigendian=False, point_step=12, row_step=36,
        data=np.frombuffer(xyz.tobytes(), np.uint8), is_dense=False)


def _imu(frame):
    Vector3, Quaternion = TS.types["geometry_msgs/msg/Vector3"], TS.types["geometry_msgs/msg/Quaternion"]
    return TS.types["sensor_msgs/msg/Imu"](
        header=_header(frame), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=np.r_[-1.0, np.zeros(8)],
        angular_velocity=Vector3(x=0.0, y=0.0, z=0.0), angular_velocity_covariance=np.zeros(9),
        linear_acceleration=Vector3(x=0.0, y=0.0, z=9.81), linear_acceleration_covariance=np.zeros(9))


def _bag(path):
    with Writer(path, version=8) as writer:
        points = writer.add_connection("/points", "sensor_msgs/msg/PointCloud2", typestore=TS)
        imu = writer.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=TS)
        for k in range(3):
            t = 1_700_000_000_000_000_000 + k * 100_000_000
            writer.write(points, t, TS.serialize_cdr(_organised_cloud("lidar_link"), "sensor_msgs/msg/PointCloud2"))
            writer.write(imu, t, TS.serialize_cdr(_imu(""), "sensor_msgs/msg/Imu"))
    return path


def test_an_organised_cloud_gives_its_rows_and_its_points_with_a_return_and_an_empty_frame_is_named(tmp_path):
    from datasets.cli import info_app

    bag = _bag(tmp_path / "run")
    lines = [line.strip() for line in CliRunner().invoke(info_app, [str(bag)], env={"COLUMNS": "300"}).output.splitlines()]
    assert "12 points (4 rows of 3), 7 with a return, fields x y z" in lines
    imu = lines.index("/imu  sensor_msgs/msg/Imu")
    assert lines[imu + 2] == "frame none (header.frame_id is empty): /tf_static cannot place it"
    topics = json.loads(CliRunner().invoke(info_app, [str(bag), "--json"]).output)["topics"]
    lidar = topics["/points"]
    assert (lidar["points_per_scan"], lidar["rows"], lidar["returns_per_scan"]) == (12, 4, 7)


def test_a_flat_cloud_of_returns_reads_as_before(tmp_path):
    from datasets.cli import info_app
    from datasets.sim import cached_run

    output = CliRunner().invoke(info_app, [str(cached_run("orchard-rows", 20.0, 0) / "bag")]).output
    assert "frame none" not in output and " with a return" not in output and " rows of " not in output
