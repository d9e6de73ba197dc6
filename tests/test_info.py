"""orchard-info: the report of bags and logs, the REP-145 gravity check, and the command's errors."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, require_file
from datasets.bag_writer import BagWriter
from datasets.errors import DatasetError
from datasets.info import describe, render
from datasets.messages import gravity_check
from datasets.records import ImuSample, LidarScan, StaticTransform
from datasets.transforms import from_xyz_rpy

T0_NS = 1_700_000_000_000_000_000
COMMAND = Path(sys.executable).parent / "orchard-info"


def write_sensor_bag(path, fmt="ros2", storage="mcap", accel=(0.05, -0.02, 9.81), layout="velodyne"):
    rng = np.random.default_rng(3)
    with BagWriter(path, fmt=fmt, storage=storage, lidar_layout=layout) as writer:
        writer.write_static_transforms([StaticTransform("base_link", "velodyne", from_xyz_rpy(0.2, 0.0, 1.1, 0.0, 0.0, np.pi / 2))], T0_NS)
        for i in range(201):  # 2 s of IMU at 100 Hz
            writer.write("/imu/data", ImuSample(T0_NS + i * 10_000_000, rng.normal(0, 0.01, 3), np.array(accel) + rng.normal(0, 0.05, 3), "imu_link"))
        for i in range(21):  # 2 s of LiDAR at 10 Hz
            stamp = T0_NS + i * 100_000_000
            points = rng.uniform(-10, 10, (300, 3))
            writer.write("/velodyne_points", LidarScan(stamp, points, stamp + np.arange(300) * 300_000, "velodyne", True, None, np.arange(300) % 16))
    return path


def test_report_lists_topics_with_types_counts_rates_and_durations(tmp_path):
    report = describe(write_sensor_bag(tmp_path / "run"))
    assert report["format"] == "ROS 2 bag (mcap)"
    assert report["duration_s"] == pytest.approx(2.0, abs=1e-9)
    imu = report["topics"]["/imu/data"]
    lidar = report["topics"]["/velodyne_points"]
    assert (imu["msgtype"], imu["count"], imu["rate_hz"], imu["duration_s"]) == ("sensor_msgs/msg/Imu", 201, pytest.approx(100.0), pytest.approx(2.0))
    assert (lidar["msgtype"], lidar["count"], lidar["rate_hz"]) == ("sensor_msgs/msg/PointCloud2", 21, pytest.approx(10.0))


def test_report_names_the_lidar_fields_and_time_convention(tmp_path):
    lidar = describe(write_sensor_bag(tmp_path / "run"))["topics"]["/velodyne_points"]
    assert lidar["fields"] == ["x", "y", "z", "intensity", "ring", "time"]
    assert lidar["time_field"] == "time"
    assert lidar["time_convention"] == "float32 s relative to the header stamp"
    assert lidar["deskewable"] and lidar["points_per_scan"] == 300 and lidar["frame"] == "velodyne"


def test_report_gives_the_static_transforms_as_translation_and_quaternion_xyzw(tmp_path):
    [tf] = describe(write_sensor_bag(tmp_path / "run"))["static_transforms"]
    assert (tf["parent"], tf["child"]) == ("base_link", "velodyne")
    assert tf["translation_m"] == pytest.approx([0.2, 0.0, 1.1])
    assert tf["quaternion_xyzw"] == pytest.approx([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])


@pytest.mark.parametrize("accel, axis", [((0.1, 0.0, 9.8), "+z"), ((-9.8, 0.3, 0.2), "-x"), ((0.0, 9.81, 0.1), "+y"), ((0.2, 0.1, -9.8), "-z")])
def test_report_says_which_axis_and_sign_gravity_sits_on(tmp_path, accel, axis):
    imu = describe(write_sensor_bag(tmp_path / "run", accel=accel))["topics"]["/imu/data"]
    assert imu["gravity_axis"] == axis
    assert imu["rep145"] == (axis == "+z")
    assert imu["gravity_mps2"] == pytest.approx(np.linalg.norm(accel), abs=0.02)


@pytest.mark.parametrize("axis_index", range(3))
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_gravity_check_rotation_puts_gravity_on_plus_z(axis_index, sign):
    mean = np.array([0.1, -0.2, 0.05])
    mean[axis_index] = sign * 9.81
    check = gravity_check(np.tile(mean, (10, 1)))
    assert check.axis == ("+" if sign > 0 else "-") + "xyz"[axis_index]
    R = check.R_rep145_imu
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    rotated = R @ mean
    assert rotated[2] == pytest.approx(9.81) and np.abs(rotated[:2]).max() <= 0.2 + 1e-12


def test_gravity_check_refuses_zero_acceleration():
    with pytest.raises(DatasetError, match=r"IMU accelerations average to zero: cannot tell where gravity is"):
        gravity_check(np.zeros((5, 3)))


def test_ros1_report_spells_types_as_the_bag_does(tmp_path):
    report = describe(write_sensor_bag(tmp_path / "run.bag", fmt="ros1"))
    assert report["format"] == "ROS 1 bag"
    assert {name: t["msgtype"] for name, t in report["topics"].items()} == {
        "/imu/data": "sensor_msgs/Imu", "/velodyne_points": "sensor_msgs/PointCloud2", "/tf_static": "tf2_msgs/TFMessage"}


def test_bag_without_usable_topics_is_refused(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    path = tmp_path / "chatter"
    with Writer(path, version=8) as writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        writer.write(conn, T0_NS, store.serialize_cdr(store.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"))
    with pytest.raises(DatasetError, match=r"chatter: no usable topics \(LiDAR, IMU, odometry, scans, poses, GNSS or TF\); found /chatter \(std_msgs/msg/String\)"):
        describe(path)


def test_empty_bag_is_refused(tmp_path):
    with BagWriter(tmp_path / "empty.bag", fmt="ros1"):
        pass
    with pytest.raises(DatasetError, match=r"empty.bag: bag holds no messages"):
        describe(tmp_path / "empty.bag")


def test_render_writes_lines_for_a_person(tmp_path):
    from rich.console import Console

    console = Console(width=200, record=True)
    console.print(render(describe(write_sensor_bag(tmp_path / "run"))))
    text = console.export_text()
    assert "/velodyne_points" in text and "per-point time 'time': float32 s relative to the header stamp" in text
    assert "gravity on +z" in text and "base_link" in text


# --- The command ------------------------------------------------------------------------------

def run_info(*args):
    return subprocess.run([str(COMMAND), *map(str, args)], capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_command_prints_the_report_as_json(tmp_path):
    path = write_sensor_bag(tmp_path / "run.bag", fmt="ros1", layout="ouster")
    result = run_info("--json", path)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["topics"]["/velodyne_points"]["msgtype"] == "sensor_msgs/PointCloud2"
    assert report["topics"]["/velodyne_points"]["fields"] == ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range"]
    assert report["topics"]["/velodyne_points"]["time_convention"] == "uint32 ns relative to the header stamp"
    assert report["topics"]["/imu/data"]["gravity_axis"] == "+z"


@pytest.mark.parametrize("make_input, message", [
    (lambda d: d / "missing.bag", r"no such file or folder"),
    (lambda d: _text_file(d / "notes.bag"), r"not a ROS 1 bag \(no '#ROSBAG V2\.0' header\)"),
    (lambda d: _truncated(write_sensor_bag(d / "cut.bag", fmt="ros1")),
     r"truncated ROS 1 bag: index expected at byte \d+, file has {size} bytes"),
], ids=["missing", "not-a-bag", "truncated"])
def test_command_reports_bad_input_in_one_line_and_exits_1(tmp_path, make_input, message):
    path = make_input(tmp_path)
    result = run_info(path)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    size = path.stat().st_size if path.exists() else 0
    assert len(lines) == 1, lines
    assert re.fullmatch(f"orchard-info: error: {re.escape(str(path))}: " + message.format(size=size), lines[0]), lines
    assert "Traceback" not in result.stderr + result.stdout


# Plain output stays whole at 80 columns and in a pipe (where rich falls back to 80): long lines wrap.
WIDTHS = {"80 columns": "80", "120 columns": "120", "pipe": None}


def run_info_plain(path, columns):
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    if columns is not None:
        env["COLUMNS"] = columns
    result = subprocess.run([str(COMMAND), str(path)], capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    assert result.returncode == 0, result.stderr
    return result.stdout


def assert_whole_at_width(path, columns, phrases):
    text = run_info_plain(path, columns)
    width = int(columns or 80)
    assert max(len(line) for line in text.splitlines()) <= width
    assert "…" not in text
    words = " ".join(text.split())  # a wrapped phrase reads whole once the line breaks are spaces again
    for phrase in phrases:
        assert phrase in words


@pytest.mark.parametrize("columns", WIDTHS.values(), ids=WIDTHS.keys())
def test_plain_output_wraps_instead_of_cutting(tmp_path, columns):
    path = write_sensor_bag(tmp_path / "run.bag", fmt="ros1", accel=(-9.8, 0.3, 0.2), layout="ouster")
    assert_whole_at_width(path, columns, [
        "/velodyne_points sensor_msgs/PointCloud2", "21 messages, 10 Hz, 2 s",
        "300 points, fields x y z intensity t reflectivity ring ambient range",
        "per-point time 't': uint32 ns relative to the header stamp",
        "/imu/data sensor_msgs/Imu", "201 messages, 100 Hz, 2 s",
        "gravity on -x (9.81 m/s^2), not +z as REP-145 expects: pass the IMU rotation explicitly",
        "base_link -> velodyne", "translation 0.2 0 1.1, quaternion 0 0 0.707107 0.707107"])


@pytest.mark.parametrize("columns", WIDTHS.values(), ids=WIDTHS.keys())
@pytest.mark.parametrize("name, phrases", [
    ("ouster/OS-1-128_lb_n3_converted.bag", [
        "fields x y z intensity t reflectivity ring ambient range",
        "per-point time 't': uint32 ns relative to the header stamp",
        "gravity on +z (10.62 m/s^2), as REP-145 expects", "os_sensor -> os_lidar"]),
    ("ros1_bags/husky_imu_odom_gps.bag", [
        "/husky_velocity_controller/odom nav_msgs/Odometry", "3952 messages, 9.995 Hz, 395.3 s",
        "frame odom, child base_link",
        "gravity on +y (9.79 m/s^2), not +z as REP-145 expects: pass the IMU rotation explicitly"]),
], ids=["ouster", "husky"])
def test_plain_output_of_real_bags_wraps_instead_of_cutting(shared_data, name, phrases, columns):
    assert_whole_at_width(require_file(shared_data / name), columns, phrases)


def _text_file(path):
    path.write_text("not a bag")
    return path


def _truncated(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


# --- Real inputs ------------------------------------------------------------------------------

def test_euroc_folder_reports_its_imu_and_ground_truth(shared_data):
    # orchard-calibrate reads such a folder; orchard-info refused it as "not a ROS 2 bag folder".
    report = describe(require_file(shared_data / "euroc_v102"))
    assert report["format"] == "EuRoC sequence folder"
    imu, truth = report["topics"]["imu0"], report["topics"]["ground_truth"]
    assert imu["count"] == 7999 and imu["rate_hz"] == pytest.approx(200.0, rel=1e-3)
    assert imu["gravity_axis"] == "+x" and not imu["rep145"]  # the ADIS16448 is mounted x up
    assert truth["rate_hz"] == pytest.approx(40.0, rel=1e-2) and truth["frame"] == "world"
    assert any("gyro 0.00016968 rad/s/sqrt(Hz)" in note for note in report["notes"])


def test_a_bad_euroc_csv_is_one_line_naming_file_and_row(tmp_path):
    imu = tmp_path / "seq" / "mav0" / "imu0"
    imu.mkdir(parents=True)
    (imu / "data.csv").write_text("#timestamp,w_x,w_y,w_z,a_x,a_y,a_z\n1000,0,0,0,9.8,0,0\n2000,0,0,x,9.8,0,0\n")
    result = run_info(tmp_path / "seq")
    assert result.returncode == 1
    assert result.stderr.strip() == (f"orchard-info: error: {imu / 'data.csv'}: not an EuRoC IMU csv with 7 columns "
                                     "(could not convert string 'x' to float64 at row 1, column 4.)")


def test_husky_imu_reports_gravity_on_plus_y(shared_data):
    report = describe(require_file(shared_data / "ros1_bags" / "husky_imu_odom_gps.bag"))
    imu = report["topics"]["/imu/data"]
    assert imu["gravity_axis"] == "+y" and not imu["rep145"]
    assert imu["gravity_mps2"] == pytest.approx(9.8, abs=0.1)
    assert imu["rate_hz"] == pytest.approx(30.0, abs=0.1)
    assert report["topics"]["/fix"]["rate_hz"] == pytest.approx(2.5, abs=0.05)
    odom = report["topics"]["/husky_velocity_controller/odom"]
    assert (odom["msgtype"], odom["frame"], odom["child_frame"]) == ("nav_msgs/Odometry", "odom", "base_link")
    # the suggested rotation takes +y onto +z: a +90 degree turn about x
    assert imu["rotation_to_rep145_xyzw"] == pytest.approx([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])
    assert report["duration_s"] == pytest.approx(395.3, abs=0.1)


def test_ouster_report_names_the_t_field_and_factory_transforms(shared_data):
    report = describe(require_file(shared_data / "ouster" / "OS-1-128_lb_n3_converted.bag"))
    lidar = report["topics"]["/ouster/points"]
    assert lidar["time_field"] == "t" and lidar["time_convention"] == "uint32 ns relative to the header stamp"
    assert lidar["fields"] == ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range"]
    statics = {(t["parent"], t["child"]): t for t in report["static_transforms"]}
    assert statics[("os_sensor", "os_lidar")]["translation_m"] == pytest.approx([0.0, 0.0, 0.03618])
    assert statics[("os_sensor", "os_lidar")]["quaternion_xyzw"] == pytest.approx([0.0, 0.0, 1.0, 0.0])
    assert statics[("os_sensor", "os_imu")]["translation_m"] == pytest.approx([0.006253, -0.011775, 0.007645])


def test_bad_index_bag_is_described_with_a_note(shared_data):
    report = describe(require_file(shared_data / "ros1_bags" / "hokuyo_scan_demo_bad_index.bag"))
    assert report["topics"]["/scan"]["count"] == 360
    assert report["topics"]["/scan"]["rate_hz"] == pytest.approx(10.0, abs=0.1)
    assert report["topics"]["/scan"]["beams"] == 681
    assert report["topics"]["/scan"]["fov_deg"] == pytest.approx(240.0, abs=1.0)
    assert "rebuilt from the chunks" in report["notes"][0]


def test_carmen_log_is_described_as_scan_and_odometry_series(shared_data):
    report = describe(require_file(shared_data / "carmen" / "intel.clf.bz2"))
    assert report["format"] == "CARMEN log"
    assert report["topics"]["front_laser"]["count"] == 13631
    assert report["topics"]["front_laser"]["beams"] == 180
    assert report["topics"]["odometry"]["count"] == 26915
    assert report["duration_s"] == pytest.approx(45 * 60, rel=0.05)


def _write_pcd(path, points):
    header = ("VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
              f"WIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(points)}\nDATA ascii\n")
    path.write_text(header + "\n".join(" ".join(f"{v:.3f}" for v in p) for p in points) + "\n")


def test_frame_folder_is_described_with_cloud_fields_and_poses(tmp_path):
    rng = np.random.default_rng(0)
    (tmp_path / "poses").mkdir()
    for k in range(12):
        _write_pcd(tmp_path / f"{k}.pcd", rng.uniform(-5, 5, (50 + k, 4)))
        pose = np.hstack([np.eye(3), [[k * 0.5], [0.0], [0.0]]])
        (tmp_path / "poses" / f"{k}.txt").write_text(" ".join(f"{v:g}" for v in pose.ravel()) + "\n")
    report = describe(tmp_path)
    clouds = report["topics"]["clouds"]
    assert report["format"] == "KITTI/PCD frame folder"
    assert (clouds["count"], clouds["fields"], clouds["points_per_scan"]) == (12, ["x", "y", "z", "intensity"], 50)
    assert clouds["rate_hz"] == pytest.approx(10.0) and clouds["deskewable"] is False
    assert report["topics"]["poses"]["count"] == 12
    assert report["notes"] == ["frame stamps: synthetic 10 Hz"]


def test_kitti_frames_are_described(shared_data):
    report = describe(require_file(shared_data / "kitti_frames"))
    clouds = report["topics"]["clouds"]
    assert clouds["count"] == 30 and clouds["fields"] == ["x", "y", "z"]
    assert clouds["points_per_scan"] == pytest.approx(124_000, rel=0.05)
    assert report["topics"]["poses"]["count"] == 30
    [calib] = report["static_transforms"]
    assert (calib["parent"], calib["child"]) == ("camera", "velodyne")
    # Tr velo->cam of KITTI: the LiDAR origin sits about 0.29 m behind the camera (camera z forward)
    assert calib["translation_m"][2] == pytest.approx(-0.29, abs=0.02)
    assert np.linalg.norm(calib["translation_m"][:2]) < 0.1


def test_report_flags_a_time_field_it_cannot_interpret(tmp_path):
    scan = LidarScan(T0_NS, np.ones((10, 3)), np.full(10, T0_NS - 3600 * 10**9), "lidar")  # an hour off
    with BagWriter(tmp_path / "run", lidar_layout="robosense") as writer:
        writer.write("/points", scan)
    lidar = describe(tmp_path / "run")["topics"]["/points"]
    assert lidar["time_field"] == "timestamp" and lidar["deskewable"] is False
    assert lidar["time_convention"].startswith("unrecognised: values fit neither the header stamp nor offsets from it")


def test_command_reports_husky_gravity_on_plus_y(shared_data):
    result = run_info("--json", require_file(shared_data / "ros1_bags" / "husky_imu_odom_gps.bag"))
    assert result.returncode == 0, result.stderr
    imu = json.loads(result.stdout)["topics"]["/imu/data"]
    assert (imu["msgtype"], imu["gravity_axis"], imu["rep145"]) == ("sensor_msgs/Imu", "+y", False)
