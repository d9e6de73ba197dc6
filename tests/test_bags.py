"""BagWriter -> BagReader round trips (ROS 1, ROS 2 sqlite3 and mcap), errors, and the real bags."""

import re
import struct

import numpy as np
import pytest

from conftest import require_file
from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.errors import DatasetError, TopicError
from datasets.records import (
    GnssFix, ImuSample, LaserScan2D, LidarScan, PoseStamped, StaticTransform, WheelOdometry,
)
from datasets.transforms import from_xyz_rpy

T0_NS = 1_700_000_000_000_000_000
FORMATS = [("ros1", "sqlite3", "run.bag"), ("ros2", "sqlite3", "run"), ("ros2", "mcap", "run")]
FORMAT_IDS = ["ros1", "ros2-sqlite3", "ros2-mcap"]


def make_records():
    """One second of every record type, stamped from T0_NS."""
    rng = np.random.default_rng(7)
    out = []
    for i in range(100):  # IMU at 100 Hz
        out.append(("/imu", ImuSample(T0_NS + i * 10_000_000, rng.normal(0, 0.1, 3), [0.1, -0.2, 9.81], "imu_link")))
    for i in range(10):  # LiDAR, 2D scans and odometry at 10 Hz
        stamp = T0_NS + i * 100_000_000
        n = 500
        points = rng.uniform(-20, 20, (n, 3))
        point_stamps = stamp + np.sort(rng.integers(0, 99_000_000, n))
        out.append(("/points", LidarScan(stamp, points, point_stamps, "lidar_link", True,
                                         rng.uniform(0, 255, n).astype(np.float32), np.arange(n) % 16)))
        out.append(("/scan", LaserScan2D(stamp, -2.0, 0.01, rng.uniform(0.5, 10, 401), 0.1, 30.0, "laser",
                                         rng.uniform(0, 1, 401).astype(np.float32), 1e-4)))
        out.append(("/odom", WheelOdometry(stamp, from_xyz_rpy(0.1 * i, 0.02 * i, 0, 0, 0, 0.05 * i),
                                           [1.0, 0.0, 0.0], [0.0, 0.0, 0.5], "odom", "base_link")))
    for i in range(5):
        stamp = T0_NS + i * 200_000_000
        out.append(("/pose", PoseStamped(stamp, from_xyz_rpy(i, 2 * i, 0.5, 0.1, -0.2, 0.3 * i), "map")))
        out.append(("/fix", GnssFix(stamp, 48.1 + 1e-5 * i, 11.5, 520.0 + i, np.diag([0.5, 0.5, 2.0]), "gnss_link")))
    out.sort(key=lambda item: item[1].stamp_ns)
    return out


STATIC = [
    StaticTransform("base_link", "lidar_link", from_xyz_rpy(0.3, 0.0, 0.8, 0.0, 0.05, 0.0)),
    StaticTransform("base_link", "imu_link", from_xyz_rpy(0.1, -0.05, 0.2, np.pi, 0.0, 0.0)),
]


def write_bag(path, fmt, storage, records=None, layout="ouster", compression=None):
    with BagWriter(path, fmt=fmt, storage=storage, lidar_layout=layout, compression=compression) as writer:
        writer.write_static_transforms(STATIC, T0_NS)
        for topic, record in records if records is not None else make_records():
            writer.write(topic, record)
        writer.write_transforms([StaticTransform("odom", "base_link", from_xyz_rpy(1.0, 2.0, 0.0))], T0_NS + 5)
    return path


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return {fid: write_bag(root / fid / name, fmt, storage) for fid, (fmt, storage, name) in zip(FORMAT_IDS, FORMATS)}


def assert_same(a, b):
    assert type(a) is type(b)
    assert a.stamp_ns == b.stamp_ns
    if isinstance(a, ImuSample):
        np.testing.assert_allclose(b.gyro, a.gyro, atol=1e-12)
        np.testing.assert_allclose(b.accel, a.accel, atol=1e-12)
        assert b.frame == a.frame
    elif isinstance(a, LidarScan):
        np.testing.assert_allclose(b.points, a.points, atol=1e-5)  # float32 on the wire
        np.testing.assert_array_equal(b.point_stamps_ns, a.point_stamps_ns)
        np.testing.assert_allclose(b.intensity, a.intensity, rtol=1e-6)
        np.testing.assert_array_equal(b.ring, a.ring)
        assert b.deskewable and b.frame == a.frame
    elif isinstance(a, LaserScan2D):
        np.testing.assert_allclose(b.ranges_m, a.ranges_m, rtol=1e-6)
        np.testing.assert_allclose(b.intensities, a.intensities, rtol=1e-6)
        assert b.angle_min_rad == pytest.approx(a.angle_min_rad, abs=1e-6)
        assert b.angle_increment_rad == pytest.approx(a.angle_increment_rad, abs=1e-8)
        assert (b.range_min_m, b.range_max_m) == pytest.approx((a.range_min_m, a.range_max_m), abs=1e-6)
        assert b.frame == a.frame and b.time_increment_s == pytest.approx(a.time_increment_s, rel=1e-6)
    elif isinstance(a, WheelOdometry):
        np.testing.assert_allclose(b.T_odom_base, a.T_odom_base, atol=1e-12)
        np.testing.assert_allclose(b.linear_mps, a.linear_mps)
        np.testing.assert_allclose(b.angular_radps, a.angular_radps)
        assert (b.frame, b.child_frame) == (a.frame, a.child_frame)
    elif isinstance(a, PoseStamped):
        np.testing.assert_allclose(b.T, a.T, atol=1e-12)
        assert b.frame == a.frame
    elif isinstance(a, GnssFix):
        assert (b.latitude_deg, b.longitude_deg, b.altitude_m) == (a.latitude_deg, a.longitude_deg, a.altitude_m)
        np.testing.assert_allclose(b.covariance, a.covariance)
        assert b.frame == a.frame


def assert_each_expected_record_was_read(got, expected) -> dict:
    """Compare topic by topic, in order; returns {topic: records read beyond the expected ones}."""
    by_topic = {}
    for topic, record in got:
        by_topic.setdefault(topic, []).append(record)
    for topic, record in expected:
        assert_same(record, by_topic[topic].pop(0))
    return by_topic


@pytest.mark.parametrize("fid", FORMAT_IDS)
def test_every_record_type_survives_a_round_trip(written, fid):
    expected = make_records()
    with BagReader(written[fid]) as bag:
        topics = ["/imu", "/points", "/scan", "/odom", "/pose", "/fix"]
        got = list(bag.records(topics))
    assert len(got) == len(expected) == 140
    unmatched = assert_each_expected_record_was_read(got, expected)
    assert all(not rest for rest in unmatched.values())


@pytest.mark.parametrize("fid", FORMAT_IDS)
def test_records_arrive_in_log_time_order(written, fid):
    with BagReader(written[fid]) as bag:
        stamps = [r.stamp_ns for _, r in bag.records(["/imu", "/points", "/odom"])]
    assert len(stamps) == 120
    assert np.all(np.diff(stamps) >= 0)


@pytest.mark.parametrize("fid", FORMAT_IDS)
def test_topics_counts_and_duration_come_from_the_bag(written, fid):
    with BagReader(written[fid]) as bag:
        counts = {name: info.count for name, info in bag.topics.items()}
        assert counts == {"/imu": 100, "/points": 10, "/scan": 10, "/odom": 10, "/pose": 5, "/fix": 5,
                          "/tf_static": 1, "/tf": 1}
        assert bag.start_ns == T0_NS
        assert bag.end_ns == T0_NS + 990_000_000
        assert bag.duration_s == pytest.approx(0.99, abs=1e-9)
        spelled = bag.topics["/imu"].msgtype
        assert spelled == ("sensor_msgs/Imu" if fid == "ros1" else "sensor_msgs/msg/Imu")
        spans = bag.time_spans_ns()
        assert spans["/points"] == (T0_NS, T0_NS + 900_000_000)


@pytest.mark.parametrize("fid", FORMAT_IDS)
def test_static_transforms_form_a_tree_with_lookups(written, fid):
    with BagReader(written[fid]) as bag:
        tree = bag.static_transforms()
    assert tree.frames == ["base_link", "imu_link", "lidar_link"]
    T_lidar_imu = tree.lookup("lidar_link", "imu_link")
    expected = np.linalg.inv(STATIC[0].T_parent_child) @ STATIC[1].T_parent_child
    np.testing.assert_allclose(T_lidar_imu, expected, atol=1e-12)


@pytest.mark.parametrize("fid", FORMAT_IDS)
def test_dynamic_tf_is_read_as_a_list_of_transforms(written, fid):
    with BagReader(written[fid]) as bag:
        [(topic, transforms)] = list(bag.records(["/tf"]))
    assert topic == "/tf" and transforms[0].parent == "odom" and transforms[0].child == "base_link"
    np.testing.assert_allclose(transforms[0].T_parent_child[:3, 3], [1.0, 2.0, 0.0])


@pytest.mark.parametrize("fid", FORMAT_IDS)
def test_time_range_selects_seconds_from_the_bag_start(written, fid):
    seen = []
    with BagReader(written[fid]) as bag:
        stamps = [r.stamp_ns for _, r in bag.records(["/imu"], start_s=0.25, end_s=0.5, progress=lambda d, t: seen.append((d, t)))]
    assert stamps[0] == T0_NS + 250_000_000 and stamps[-1] == T0_NS + 500_000_000
    assert len(stamps) == 26
    assert seen[-1] == (pytest.approx(0.25), pytest.approx(0.25))
    assert all(0 <= d <= t for d, t in seen)


def test_reversed_time_range_is_refused(written):
    with BagReader(written["ros1"]) as bag:
        with pytest.raises(DatasetError, match=r"time range end 0.1 s is not after its start 0.5 s"):
            list(bag.records(["/imu"], start_s=0.5, end_s=0.1))


def test_storage_files_and_metadata_open_directly(written):
    db3 = next(written["ros2-sqlite3"].glob("*.db3"))
    mcap = next(written["ros2-mcap"].glob("*.mcap"))
    for path in (db3, mcap, written["ros2-mcap"] / "metadata.yaml"):
        with BagReader(path) as bag:
            assert bag.topics["/points"].count == 10
            assert sum(1 for _ in bag.records("/points")) == 10


def test_find_topic_detects_the_single_candidate_of_each_kind(written):
    with BagReader(written["ros2-mcap"]) as bag:
        assert [bag.find_topic(k) for k in ("lidar", "imu", "odom", "scan", "pose", "fix")] == [
            "/points", "/imu", "/odom", "/scan", "/pose", "/fix"]
        assert bag.find_topic("imu", "/imu") == "/imu"
        with pytest.raises(TopicError, match=r"topic /imu_missing not in run \(topics: /fix, /imu"):
            bag.find_topic("imu", "/imu_missing")
        with pytest.raises(TopicError, match=r"topic /odom carries nav_msgs/msg/Odometry, not imu data"):
            bag.find_topic("imu", "/odom")


def test_find_topic_lists_candidates_when_ambiguous_and_none_when_absent(tmp_path):
    path = tmp_path / "two_imus.bag"
    with BagWriter(path, fmt="ros1") as writer:
        writer.write("/imu_a", ImuSample(T0_NS, [0, 0, 0], [0, 0, 9.8]))
        writer.write("/imu_b", ImuSample(T0_NS, [0, 0, 0], [0, 0, 9.8]))
    with BagReader(path) as bag:
        with pytest.raises(TopicError, match=r"several imu topics in two_imus.bag: /imu_a, /imu_b; choose one \(--imu-topic\)$"):
            bag.find_topic("imu")
        assert bag.find_topic("lidar") is None


def test_uint32_layouts_refuse_points_on_both_sides_of_the_header_stamp(tmp_path):
    scan = LidarScan(T0_NS, np.ones((2, 3)), [T0_NS - 1000, T0_NS + 1000], "lidar")
    with BagWriter(tmp_path / "x", lidar_layout="ouster") as writer:
        with pytest.raises(DatasetError, match=r"ouster layout stores point times as uint32 ns after the header stamp"):
            writer.write("/points", scan)


def test_uint32_layouts_count_a_sweep_stamped_at_its_end_from_its_start(tmp_path):
    from datasets.sweep_stamps import header_stamps_at

    scan = LidarScan(T0_NS, np.ones((3, 3)), [T0_NS - 1000, T0_NS - 400, T0_NS], "lidar")
    with BagWriter(tmp_path / "x", lidar_layout="ouster") as writer:
        writer.write("/points", scan)
    with BagReader(tmp_path / "x") as bag:
        assert next(bag.records(["/points"]))[1].point_stamps_ns.tolist() == [T0_NS, T0_NS + 600, T0_NS + 1000]
    with header_stamps_at("end"), BagReader(tmp_path / "x") as bag:
        assert next(bag.records(["/points"]))[1].point_stamps_ns.tolist() == scan.point_stamps_ns.tolist()


def test_the_xyzi_layout_carries_no_point_time_and_reads_back_as_not_deskewable(tmp_path):
    scan = next(r for t, r in make_records() if t == "/points")
    with BagWriter(tmp_path / "x", lidar_layout="xyzi") as writer:
        writer.write("/points", scan)
    with BagReader(tmp_path / "x") as bag:
        (_, got), = bag.records("/points")
    assert not got.deskewable and (got.point_stamps_ns == got.stamp_ns).all()
    np.testing.assert_array_equal(got.points, scan.points.astype(np.float32))
    np.testing.assert_array_equal(got.intensity, scan.intensity)


def test_writer_refuses_an_existing_bag_and_a_topic_with_two_types(tmp_path):
    path = write_bag(tmp_path / "a.bag", "ros1", "sqlite3", records=[])
    with pytest.raises(DatasetError, match=r"a.bag: exists already, not overwriting"):
        BagWriter(path, fmt="ros1").open()
    with BagWriter(tmp_path / "b", fmt="ros2") as writer:
        writer.write("/x", ImuSample(T0_NS, [0, 0, 0], [0, 0, 9.8]))
        with pytest.raises(DatasetError, match=r"topic /x already carries sensor_msgs/msg/Imu"):
            writer.write("/x", PoseStamped(T0_NS, np.eye(4)))


# --- Bad input --------------------------------------------------------------------------------

def test_missing_path_is_one_clear_error(tmp_path):
    with pytest.raises(DatasetError, match=r"nothing.bag: no such file or folder$"):
        BagReader(tmp_path / "nothing.bag")


def test_files_that_are_not_bags_are_named(tmp_path):
    (tmp_path / "notes.bag").write_text("hello")
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match=r"notes.bag: not a ROS 1 bag \(no '#ROSBAG V2.0' header\)"):
        BagReader(tmp_path / "notes.bag")
    with pytest.raises(DatasetError, match=r"notes.txt: not a bag \(expected a ROS 1 .bag, a ROS 2 bag folder, .db3 or .mcap\)"):
        BagReader(tmp_path / "notes.txt")
    with pytest.raises(DatasetError, match=r"empty: not a ROS 2 bag folder \(no metadata.yaml, .db3 or .mcap inside\)"):
        BagReader(tmp_path / "empty")
    (tmp_path / "fake.mcap").write_bytes(b"\x00" * 64)
    with pytest.raises(DatasetError, match=r"fake.mcap: cannot read as a ROS 2 bag: not a bag file"):
        BagReader(tmp_path / "fake.mcap")


def test_an_euroc_sequence_folder_given_for_a_bag_is_named_as_such(tmp_path):
    # orchard-odometry / orchard-map on a EuRoC folder said "not a ROS 2 bag folder", as for any folder.
    (tmp_path / "V1_02" / "mav0" / "imu0").mkdir(parents=True)
    (tmp_path / "V1_02" / "mav0" / "imu0" / "data.csv").write_text("#timestamp [ns],w_x,w_y,w_z,a_x,a_y,a_z\n")
    with pytest.raises(DatasetError) as error:
        BagReader(tmp_path / "V1_02")
    assert str(error.value) == (f"{tmp_path / 'V1_02'}: an EuRoC sequence folder (IMU and ground truth, no LiDAR or "
                                "laser scans), not a bag")


def test_a_frame_folder_given_for_a_bag_is_named_as_such(tmp_path):
    # orchard-map on a KITTI/PCD frame folder (which orchard-odometry reads) said "not a ROS 2 bag folder".
    (tmp_path / "seq" / "clouds").mkdir(parents=True)
    (tmp_path / "seq" / "clouds" / "0.pcd").write_text("")
    with pytest.raises(DatasetError) as error:
        BagReader(tmp_path / "seq")
    assert str(error.value) == (f"{tmp_path / 'seq'}: a KITTI/PCD frame folder, not a bag (orchard-odometry, "
                                "orchard-map and orchard-info read it)")


def _cut(path, fraction):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


@pytest.mark.parametrize("fid, message", [
    ("ros1", r"truncated ROS 1 bag: index expected at byte \d+, file has \d+ bytes"),
    ("ros2-sqlite3", r"cannot read as a ROS 2 bag: the bag is damaged: run.db3 is cut off: \d+ of the \d+ bytes its header gives$"),
    ("ros2-mcap", r"cannot read as a ROS 2 bag: truncated MCAP file"),
], ids=FORMAT_IDS)
def test_truncated_bags_fail_with_one_line(tmp_path, fid, message):
    fmt, storage, name = FORMATS[FORMAT_IDS.index(fid)]
    path = write_bag(tmp_path / name, fmt, storage)
    _cut(path if fmt == "ros1" else next(path.glob(f"*.{'db3' if storage == 'sqlite3' else 'mcap'}")), 0.5)
    with pytest.raises(DatasetError, match=message) as info:
        BagReader(path)
    assert "\n" not in str(info.value)


def test_ros1_bag_cut_inside_its_index_is_reported_truncated(tmp_path):
    path = write_bag(tmp_path / "run.bag", "ros1", "sqlite3")
    data = path.read_bytes()
    path.write_bytes(data[:-10])
    with pytest.raises(DatasetError, match=r"truncated ROS 1 bag: record at byte \d+ is cut off by the end of the file"):
        BagReader(path)


def _index_data_records(data: bytes):
    """(position of the data-length field, count) of each index-data record of a ROS 1 bag."""
    out, pos = [], data.index(b"\n") + 1
    while pos < len(data):
        (header_len,) = struct.unpack_from("<I", data, pos)
        header = data[pos + 4: pos + 4 + header_len]
        (data_len,) = struct.unpack_from("<I", data, pos + 4 + header_len)
        if b"op=\x04" in header:
            count = struct.unpack_from("<I", header, header.index(b"count=") + 6)[0]
            out.append((pos + 4 + header_len, count))
        pos += 4 + header_len + 4 + data_len
    return out


def test_ros1_bag_with_a_malformed_index_is_read_by_rebuilding_it(tmp_path):
    path = write_bag(tmp_path / "run.bag", "ros1", "sqlite3")
    data = bytearray(path.read_bytes())
    records = _index_data_records(bytes(data))
    assert records
    length_at, count = records[0]
    struct.pack_into("<I", data, length_at, count * 20)  # the damage seen in the wild: wrong record length
    broken = tmp_path / "broken.bag"
    broken.write_bytes(bytes(data))
    expected = make_records()
    with BagReader(broken) as bag:
        assert bag.notes and "rebuilt from the chunks" in bag.notes[0]
        got = list(bag.records(["/imu", "/points", "/scan", "/odom", "/pose", "/fix"]))
        assert bag.static_transforms().has("imu_link")
    assert len(got) == len(expected)
    assert_each_expected_record_was_read(got, expected)


@pytest.mark.parametrize("fmt, storage, name, compression", [
    ("ros1", "sqlite3", "run.bag", "bz2"), ("ros1", "sqlite3", "run.bag", "lz4"),
    ("ros2", "sqlite3", "run", "zstd"), ("ros2", "mcap", "run", "zstd")])
def test_compressed_bags_round_trip(tmp_path, fmt, storage, name, compression):
    path = write_bag(tmp_path / name, fmt, storage, compression=compression)
    expected = [r for t, r in make_records() if t == "/points"]
    with BagReader(path) as bag:
        got = [r for _, r in bag.records("/points")]
    assert len(got) == len(expected)
    for a, b in zip(expected, got):
        assert_same(a, b)


def test_compressed_bags_refuse_an_unknown_compressor(tmp_path):
    with pytest.raises(DatasetError, match=r"ros1 bags compress with bz2 or lz4, not 'zstd'"):
        BagWriter(tmp_path / "x.bag", fmt="ros1", compression="zstd")


@pytest.mark.parametrize("compression", [None, "lz4"])
def test_unindexed_ros1_bag_is_read_by_rebuilding_the_index(tmp_path, compression):
    path = write_bag(tmp_path / "run.bag", "ros1", "sqlite3", compression=compression)
    data = bytearray(path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    struct.pack_into("<Q", data, at, 0)  # as a recorder that died before writing its index leaves it
    path.write_bytes(bytes(data))
    with BagReader(path) as bag:
        assert "Bag is not indexed" in bag.notes[0]
        assert sum(1 for _ in bag.records(["/imu"])) == 100


def test_unknown_topics_are_refused_by_name(written):
    with BagReader(written["ros1"]) as bag:
        with pytest.raises(TopicError, match=r"topic /nope not in run.bag"):
            list(bag.records(["/imu", "/nope"]))


# --- Real bags --------------------------------------------------------------------------------

def test_hokuyo_demo_bag_gives_360_laser_scans(shared_data):
    path = require_file(shared_data / "ros1_bags" / "hokuyo_scan_demo.bag")
    with BagReader(path) as bag:
        assert bag.find_topic("scan") == "/scan"
        scans = [r for _, r in bag.records("/scan")]
    assert len(scans) == 360
    assert scans[0].ranges_m.shape == (681,)
    # URG-04LX: 1024 steps per turn, 240 degrees field of view
    assert scans[0].angle_increment_rad == pytest.approx(2 * np.pi / 1024, abs=1e-6)
    assert np.degrees(scans[0].angle_increment_rad * 680) == pytest.approx(240.0, abs=1.0)
    assert (scans[-1].stamp_ns - scans[0].stamp_ns) / 1e9 == pytest.approx(35.8, abs=0.1)


def test_hokuyo_bag_with_bad_index_reads_the_same_scans(shared_data):
    good = require_file(shared_data / "ros1_bags" / "hokuyo_scan_demo.bag")
    bad = require_file(shared_data / "ros1_bags" / "hokuyo_scan_demo_bad_index.bag")
    with BagReader(good) as bag:
        expected = [r for _, r in bag.records("/scan")]
    with BagReader(bad) as bag:
        assert "rebuilt from the chunks" in bag.notes[0]
        scans = [r for _, r in bag.records("/scan")]
    assert len(scans) == 360
    for a, b in zip(expected, scans):
        assert a.stamp_ns == b.stamp_ns
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)


def test_husky_bag_streams_imu_odometry_and_gps(shared_data):
    path = require_file(shared_data / "ros1_bags" / "husky_imu_odom_gps.bag")
    with BagReader(path) as bag:
        topics = [bag.find_topic(k) for k in ("imu", "odom", "fix")]
        assert topics == ["/imu/data", "/husky_velocity_controller/odom", "/fix"]
        counts = {}
        for topic, record in bag.records(topics, start_s=10.0, end_s=20.0):
            counts[topic] = counts.get(topic, 0) + 1
            assert bag.start_ns + 10 * 10**9 <= record.stamp_ns + 50_000_000
    assert counts["/imu/data"] == pytest.approx(300, abs=3)
    assert counts["/husky_velocity_controller/odom"] == pytest.approx(100, abs=2)
    assert counts["/fix"] == pytest.approx(25, abs=1)


# What 20 seeded corruptions (1-19 random bytes each) of make_records' bags give, per format: each
# outcome's exact line (after the bag's path) and how many trials end in it. A read that goes through
# is a flip inside a payload's numbers (or a part not read), or for ROS 1 in the index at the end,
# which is rebuilt from the chunks.
CORRUPTION_OUTCOMES = {
    "ros1": {
        "unreadable ROS 1 bag (the connection record for /tf at byte 261644 holds a message definition that is "
        "not UTF-8 text); rebuilding its index from the chunks failed too (the message definition stored for "
        "/tf_static (tf2_msgs/msg/TFMessage) does not parse)": 1,
        "unreadable ROS 1 bag (the message definition stored for /tf (tf2_msgs/msg/TFMessage) does not parse); "
        "rebuilding its index from the chunks failed too (the connection record for /odom in the chunk at byte "
        "4109 holds a message definition that is not UTF-8 text)": 1,
        "cannot read message 54 (/imu at 0.350 s, in the chunk at byte 4109: the record there has another time "
        "than the index gives; the chunk or the index is corrupt)": 1,
        # its index damaged and rebuilt, a chunk's point cloud too
        "/points at 0.100 s: PointCloud2 field 'intensity' (offset 12, 121860 bytes) lies outside point_step 32": 1,
        "read 142 records": 16,
    },
    "ros2-sqlite3": {
        # sqlite's 'database disk image is malformed' named by the part that does not read
        "cannot read as a ROS 2 bag: the bag is damaged: the message_definitions table of run.db3 does not read: "
        "database disk image is malformed": 1,
        "cannot read as a ROS 2 bag: the bag is damaged: the time index of the messages of run.db3 does not read: "
        "database disk image is malformed": 1,
        "cannot read as a ROS 2 bag: the message definition stored for /imu (sensor_msgs/msg/Imu) differs from "
        "the type hash stored with it; the bag is corrupt": 1,
        "cannot read as a ROS 2 bag: the message definition stored for /points (sensor_msgs/msg/PointCloud2) "
        "does not parse": 1,
        "cannot read message 131 (/points at 0.900 s: Could not deserialize 'sensor_msgs/msg/PointCloud2': "
        "'utf-8' codec can't decode byte 0xcc in position 0: invalid continuation byte)": 1,
        # the topics table's type hash of /odom damaged: rosbags pairs no storage topic with it and reads none
        "metadata.yaml lists 10 messages on /odom (nav_msgs/msg/Odometry), run.db3 holds none of them (its type "
        "hash differs in run.db3 from metadata.yaml's); the bag is corrupt": 1,
        "read 142 records": 14,
    },
    "ros2-mcap": {
        **{"cannot read as a ROS 2 bag: the bag is damaged: the summary at the end of run.mcap (its topics and chunks) "
           f"does not read: 'utf-8' codec can't decode byte 0x{byte} in position {at}: invalid {what} byte": 1
           for byte, at, what in (("fe", 460, "start"), ("c7", 64, "continuation"), ("96", 205, "start"),
                                  ("cc", 443, "continuation"))},
        "read 142 records": 16,
    },
}


def corruption_outcome(path) -> str:
    """'read N records', or the one-line message (after the path) of the DatasetError it raised;
    any other exception is let through, so that a traceback fails the test."""
    try:
        with BagReader(path) as bag:
            return f"read {sum(1 for _ in bag.records([t for t in bag.topics if bag.kind_of(t)]))} records"
    except DatasetError as exc:
        message = str(exc)
        assert message.startswith(f"{path}: ") and "\n" not in message and "Traceback" not in message, message
        return message[len(f"{path}: "):]


@pytest.mark.parametrize("fid", FORMAT_IDS)
def test_randomly_corrupted_bags_are_read_whole_or_fail_with_the_one_line_error_of_their_kind(tmp_path, fid):
    fmt, storage, name = FORMATS[FORMAT_IDS.index(fid)]
    path = write_bag(tmp_path / name, fmt, storage)
    target = path if fmt == "ros1" else next(path.glob(f"*.{'db3' if storage == 'sqlite3' else 'mcap'}"))
    original = target.read_bytes()
    rng = np.random.default_rng(11)
    seen = {}
    for _ in range(20):
        data = bytearray(original)
        for at in rng.integers(0, len(data), rng.integers(1, 20)):
            data[at] = rng.integers(0, 256)
        target.write_bytes(bytes(data))
        outcome = corruption_outcome(path)
        seen[outcome] = seen.get(outcome, 0) + 1
    assert seen == CORRUPTION_OUTCOMES[fid]


def test_ros1_bag_without_its_suffix_is_named_as_such(tmp_path):
    path = write_bag(tmp_path / "run.bag", "ros1", "sqlite3", records=[])
    active = path.rename(tmp_path / "run.bag.active")
    with pytest.raises(DatasetError, match=r"run.bag.active: a ROS 1 bag without the .bag suffix; rename it to end in .bag"):
        BagReader(active)


@pytest.mark.parametrize("fid", FORMAT_IDS)
def test_streaming_a_bag_holds_only_a_few_scans_in_memory(tmp_path, fid):
    import tracemalloc

    fmt, storage, name = FORMATS[FORMAT_IDS.index(fid)]
    n = 20_000
    points = np.random.default_rng(0).uniform(-20, 20, (n, 3))
    with BagWriter(tmp_path / name, fmt, storage, "ouster") as writer:
        for i in range(60):  # 60 scans of 640 kB: a 38 MB bag
            stamp = T0_NS + i * 100_000_000
            writer.write("/points", LidarScan(stamp, points, stamp + np.arange(n) * 5000, "lidar"))
    tracemalloc.start()
    try:
        with BagReader(tmp_path / name) as bag:
            count = sum(1 for _ in bag.records("/points"))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert count == 60
    assert peak < 12e6  # a reader that loaded the bag would hold 38 MB
    with BagReader(tmp_path / name) as bag:  # spans across many chunks, from the index where there is one
        assert bag.time_spans_ns() == {"/points": (T0_NS, T0_NS + 5_900_000_000)}


@pytest.mark.parametrize("fid", FORMAT_IDS)
def test_log_time_orders_the_stream_while_records_keep_their_header_stamps(tmp_path, fid):
    fmt, storage, name = FORMATS[FORMAT_IDS.index(fid)]
    with BagWriter(tmp_path / name, fmt=fmt, storage=storage) as writer:
        # the second sample was stamped earlier but logged later (a late-arriving message)
        writer.write("/imu", ImuSample(T0_NS + 50, [0, 0, 0], [0, 0, 9.8]), log_time_ns=T0_NS + 100)
        writer.write("/imu", ImuSample(T0_NS + 10, [0, 0, 1], [0, 0, 9.8]), log_time_ns=T0_NS + 200)
    with BagReader(tmp_path / name) as bag:
        assert (bag.start_ns, bag.end_ns) == (T0_NS + 100, T0_NS + 200)
        assert [r.stamp_ns for _, r in bag.records("/imu", in_stamp_order=False)] == [T0_NS + 50, T0_NS + 10]
        assert [r.stamp_ns for _, r in bag.records("/imu")] == [T0_NS + 50]  # the late one dropped


def _unindexed_cut(path, fraction):
    """The bag as a recorder that died leaves it: index position 0 and the file cut at `fraction`."""
    data = bytearray(path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    struct.pack_into("<Q", data, at, 0)
    path.write_bytes(bytes(data[: int(len(data) * fraction)]))
    return path


def _big_scan_records(scans=8, points=30_000):
    """`scans` LiDAR sweeps large enough for rosbags to write several chunks, and IMU between them."""
    rng = np.random.default_rng(3)
    out = []
    for i in range(scans):
        stamp = T0_NS + i * 100_000_000
        out.append(("/points", LidarScan(stamp, rng.uniform(-20, 20, (points, 3)),
                                         stamp + np.sort(rng.integers(0, 99_000_000, points)), "lidar_link")))
        out.extend(("/imu", ImuSample(stamp + k * 10_000_000, [0, 0, 0.1], [0, 0, 9.81], "imu_link")) for k in range(10))
    return out


def test_a_recording_whose_recorder_died_keeps_its_complete_chunks(tmp_path):
    records = _big_scan_records()
    full = write_bag(tmp_path / "full.bag", "ros1", "sqlite3", records=records)
    path = _unindexed_cut(write_bag(tmp_path / "run.bag", "ros1", "sqlite3", records=records), 0.7)
    with BagReader(full) as bag:
        expected = [r for _, r in bag.records("/points")]
    with BagReader(path) as bag:
        assert re.search(r"the recording ends in a record cut off at byte \d+ of \d+: read the \d+ complete chunks "
                         r"before it$", bag.notes[0]), bag.notes
        got = [r for _, r in bag.records("/points")]
    assert 0 < len(got) < len(expected)
    for a, b in zip(expected, got):
        assert_same(a, b)


def test_a_recording_cut_before_its_first_complete_chunk_is_refused(tmp_path):
    path = _unindexed_cut(write_bag(tmp_path / "run.bag", "ros1", "sqlite3", records=_big_scan_records()), 0.05)
    with pytest.raises(DatasetError, match=r"run\.bag: truncated ROS 1 bag: cut off at byte \d+ of \d+, before its "
                                           r"first complete chunk$"):
        BagReader(path)


def test_commands_name_a_bag_read_only_by_recovering_it(tmp_path, capsys):
    from datasets.cli_common import guarded

    path = _unindexed_cut(write_bag(tmp_path / "run.bag", "ros1", "sqlite3", records=_big_scan_records()), 0.7)

    @guarded("orchard-test")
    def command():
        with BagReader(path):
            pass

    command()
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert re.fullmatch(rf"orchard-test: note: {re.escape(str(path))}: index unreadable \(Bag is not indexed, reindex "
                        r"before reading\.\); rebuilt from the chunks; the recording ends in a record cut off at byte "
                        rf"\d+ of {path.stat().st_size}: read the 2 complete chunks before it", lines[0]), lines
