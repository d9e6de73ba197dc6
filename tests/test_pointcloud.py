"""PointCloud2 decoding: layouts, per-point time conventions, padding, endianness, invalid points."""

import numpy as np
import pytest

from conftest import require_file
from datasets.bag_writer import BagWriter
from datasets.record_messages import LIDAR_LAYOUTS
from datasets.bags import BagReader
from datasets.errors import DatasetError
from datasets.pointcloud import decode_pointcloud2, detect_time_field, structured_points
from datasets.records import LidarScan

T0_NS = 1_650_000_000_123_456_789
FLOAT32, FLOAT64, UINT16, UINT32 = 7, 8, 4, 6


def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def cloud_message(fields, values: dict, stamp_ns=T0_NS, point_step=None, height=1, row_pad=0, bigendian=False, frame="lidar"):
    """A sensor_msgs/PointCloud2 with `fields` [(name, offset, datatype)] holding `values` {name: (N,)}."""
    store = typestore()
    T = store.types
    formats = {FLOAT32: "f4", FLOAT64: "f8", UINT16: "u2", UINT32: "u4"}
    order = ">" if bigendian else "<"
    step = point_step or max(off + np.dtype(formats[dt]).itemsize for _, off, dt in fields)
    dtype = np.dtype({"names": [f[0] for f in fields], "formats": [order + formats[f[2]] for f in fields],
                      "offsets": [f[1] for f in fields], "itemsize": step})
    n = len(next(iter(values.values())))
    width = n // height
    points = np.zeros(n, dtype=dtype)
    for name, v in values.items():
        points[name] = v
    rows = points.tobytes()
    row_step = width * step + row_pad
    data = b"".join(rows[r * width * step:(r + 1) * width * step] + b"\xab" * row_pad for r in range(height))
    sec, nsec = divmod(stamp_ns, 10**9)
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame)
    return T["sensor_msgs/msg/PointCloud2"](
        header=header, height=height, width=width,
        fields=[T["sensor_msgs/msg/PointField"](name=nm, offset=off, datatype=dt, count=1) for nm, off, dt in fields],
        is_bigendian=bigendian, point_step=step, row_step=row_step, data=np.frombuffer(data, np.uint8), is_dense=False)


XYZ = [("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32)]


def sample_scan(n=3000, stamp_ns=T0_NS, seed=1):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-30, 30, (n, 3)).astype(np.float32).astype(np.float64)
    stamps = stamp_ns + np.sort(rng.integers(0, 99_999_000, n))
    return LidarScan(stamp_ns, points, stamps, "lidar", True, rng.uniform(0, 100, n).astype(np.float32), np.arange(n) % 16)


@pytest.mark.parametrize("stamp_ns", [T0_NS, 50_000_000], ids=["epoch", "simulated-time"])
@pytest.mark.parametrize("layout, field, tolerance_ns", [
    ("robosense", "timestamp", 500),  # float64 absolute seconds: ~240 ns resolution at epoch times
    ("velodyne", "time", 8),  # float32 relative seconds: ~6 ns resolution at 0.1 s
    ("ouster", "t", 0),
    ("livox", "offset_time", 0),
])
def test_each_vendor_time_convention_decodes_to_the_same_absolute_stamps(tmp_path, layout, field, tolerance_ns, stamp_ns):
    scan = sample_scan(stamp_ns=stamp_ns)
    with BagWriter(tmp_path / "bag", lidar_layout=layout) as writer:
        writer.write("/points", scan)
    with BagReader(tmp_path / "bag") as bag:
        [(_, _, message)] = list(bag.messages("/points"))
    decoded = decode_pointcloud2(message)
    time_field = detect_time_field(message)
    assert time_field.name == field
    assert time_field.relative == (layout != "robosense")
    assert decoded.deskewable and decoded.stamp_ns == stamp_ns
    np.testing.assert_allclose(decoded.points, scan.points, atol=0)
    assert np.abs(decoded.point_stamps_ns - scan.point_stamps_ns).max() <= tolerance_ns
    np.testing.assert_array_equal(decoded.ring, scan.ring)


def test_layouts_carry_the_drivers_field_names():
    names = {layout: [f[0] for f in fields] for layout, (fields, _) in LIDAR_LAYOUTS.items()}
    assert names["ouster"] == ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range"]
    assert names["velodyne"] == ["x", "y", "z", "intensity", "ring", "time"]
    assert names["robosense"] == ["x", "y", "z", "intensity", "ring", "timestamp"]
    assert "offset_time" in names["livox"]


def test_time_convention_is_described_for_reports():
    n = 100
    msg = cloud_message(XYZ + [("t", 12, UINT32)], {"x": np.ones(n), "y": np.ones(n), "z": np.ones(n), "t": np.arange(n) * 1000})
    assert detect_time_field(msg).convention == "uint32 ns relative to the header stamp"
    msg = cloud_message(XYZ + [("timestamp", 16, FLOAT64)],
                        {"x": np.ones(n), "y": np.ones(n), "z": np.ones(n), "timestamp": T0_NS / 1e9 + np.arange(n) * 1e-4})
    assert detect_time_field(msg).convention == "float64 s absolute"


def test_relative_seconds_in_a_field_named_timestamp_are_recognised():
    n = 200
    offsets_s = np.linspace(0, 0.1, n)
    msg = cloud_message(XYZ + [("timestamp", 16, FLOAT64)], {"x": np.ones(n), "y": np.ones(n), "z": np.ones(n), "timestamp": offsets_s})
    scan = decode_pointcloud2(msg)
    assert detect_time_field(msg).relative is True
    np.testing.assert_array_equal(scan.point_stamps_ns, T0_NS + np.round(offsets_s * 1e9).astype(np.int64))


def test_absolute_seconds_in_a_float64_time_field_are_recognised():
    n = 200
    absolute_s = (T0_NS // 10**9) + np.linspace(0.2, 0.3, n)
    msg = cloud_message(XYZ + [("time", 16, FLOAT64)], {"x": np.ones(n), "y": np.ones(n), "z": np.ones(n), "time": absolute_s})
    scan = decode_pointcloud2(msg)
    assert detect_time_field(msg).relative is False
    expected = (T0_NS // 10**9) * 10**9 + np.round(np.linspace(0.2, 0.3, n) * 1e9).astype(np.int64)
    assert np.abs(scan.point_stamps_ns - expected).max() <= 500


def test_cloud_without_time_field_is_not_deskewable():
    n = 50
    msg = cloud_message(XYZ + [("intensity", 12, FLOAT32)], {"x": np.arange(1, n + 1), "y": np.ones(n), "z": np.ones(n), "intensity": np.ones(n)})
    scan = decode_pointcloud2(msg)
    assert not scan.deskewable and detect_time_field(msg) is None
    np.testing.assert_array_equal(scan.point_stamps_ns, np.full(n, T0_NS))
    assert scan.ring is None and scan.intensity.shape == (n,)


def test_big_endian_clouds_decode_like_little_endian_ones():
    n = 64
    values = {"x": np.linspace(-5, 5, n), "y": np.linspace(1, 2, n), "z": np.full(n, 0.5), "t": np.arange(n) * 1000, "ring": np.arange(n) % 8}
    fields = XYZ + [("t", 12, UINT32), ("ring", 16, UINT16)]
    little = decode_pointcloud2(cloud_message(fields, values, point_step=20))
    big = decode_pointcloud2(cloud_message(fields, values, point_step=20, bigendian=True))
    np.testing.assert_array_equal(big.points, little.points)
    np.testing.assert_array_equal(big.point_stamps_ns, T0_NS + values["t"])
    np.testing.assert_array_equal(big.ring, values["ring"])


def test_padding_inside_points_and_at_row_ends_is_skipped():
    height, width = 4, 25
    n = height * width
    values = {"x": np.arange(n) + 1.0, "y": -np.arange(n) - 1.0, "z": np.full(n, 2.0), "time": np.arange(n) * 1e-3}
    fields = [("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("time", 24, FLOAT32)]  # 12..24 padding
    scan = decode_pointcloud2(cloud_message(fields, values, point_step=32, height=height, row_pad=13))
    np.testing.assert_array_equal(scan.points[:, 0], values["x"])
    np.testing.assert_array_equal(scan.points[:, 1], values["y"])
    stored_s = values["time"].astype(np.float32).astype(np.float64)
    np.testing.assert_array_equal(scan.point_stamps_ns, T0_NS + np.round(stored_s * 1e9).astype(np.int64))


def test_non_finite_and_no_return_points_are_dropped_with_one_shared_mask():
    n = 40
    x = np.arange(n, dtype=np.float64) + 1
    y, z = np.ones(n), np.ones(n)
    x[3], y[7], z[11] = np.nan, np.inf, -np.inf
    x[20] = y[20] = z[20] = 0.0  # no return
    t = np.arange(n) * 10_000
    ring = np.arange(n) % 16
    intensity = np.arange(n) * 2.0
    fields = XYZ + [("intensity", 12, FLOAT32), ("t", 16, UINT32), ("ring", 20, UINT16)]
    scan = decode_pointcloud2(cloud_message(fields, {"x": x, "y": y, "z": z, "intensity": intensity, "t": t, "ring": ring}))
    keep = np.setdiff1d(np.arange(n), [3, 7, 11, 20])
    assert len(scan) == n - 4
    np.testing.assert_array_equal(scan.points[:, 0], x[keep])
    np.testing.assert_array_equal(scan.point_stamps_ns, T0_NS + t[keep])
    np.testing.assert_array_equal(scan.ring, ring[keep])
    np.testing.assert_array_equal(scan.intensity, intensity[keep])


def test_points_with_non_finite_time_are_dropped():
    n = 10
    time = np.arange(n) * 1e-3
    time[4] = np.nan
    scan = decode_pointcloud2(cloud_message(XYZ + [("time", 12, FLOAT32)], {"x": np.ones(n), "y": np.ones(n), "z": np.ones(n), "time": time}))
    assert len(scan) == 9 and scan.point_stamps_ns.min() == T0_NS


def test_malformed_clouds_raise_one_line_errors():
    n = 10
    ones = {"x": np.ones(n), "y": np.ones(n), "z": np.ones(n)}
    msg = cloud_message([("x", 0, FLOAT32), ("y", 4, FLOAT32)], {"x": np.ones(n), "y": np.ones(n)})
    with pytest.raises(DatasetError, match=r"PointCloud2 has no 'z' field \(fields: x, y\)"):
        decode_pointcloud2(msg)
    msg = cloud_message(XYZ, ones)
    msg.data = msg.data[:-5]
    with pytest.raises(DatasetError, match=r"PointCloud2 carries 115 bytes, its 1x10 points need 120"):
        decode_pointcloud2(msg)
    msg = cloud_message(XYZ, ones)
    msg.fields[2].offset = 10
    with pytest.raises(DatasetError, match=r"PointCloud2 field 'z' \(offset 10, 4 bytes\) lies outside point_step 12"):
        decode_pointcloud2(msg)


def test_real_ouster_scan_decodes_its_t_field(shared_data):
    path = require_file(shared_data / "ouster" / "OS-1-128_lb_n3_converted.bag")
    with BagReader(path) as bag:
        topic = bag.find_topic("lidar")
        [(_, _, message)] = list(bag.messages(topic))[:1]
        scans = [r for _, r in bag.records(topic)]
        lidar_origin = bag.static_transforms().lookup("os_sensor", "os_lidar")[:3, 3]
    field = detect_time_field(message)
    assert (field.name, field.datatype, field.relative) == ("t", "uint32", True)
    assert len(scans) == 3
    for scan in scans:
        offsets_ms = (scan.point_stamps_ns - scan.stamp_ns) / 1e6
        # one 1024x10 revolution: points spread over the 100 ms scan
        assert offsets_ms.min() >= 0 and offsets_ms.max() == pytest.approx(100.0, abs=0.5)
        assert len(scan) > 100_000 and scan.frame == "os_sensor"
        assert set(np.unique(scan.ring)) <= set(range(128)) and len(np.unique(scan.ring)) > 100
    # the driver's own range field (mm, from the lidar origin) agrees with the decoded points
    first = structured_points(message)
    driver_range_m = first["range"][first["range"] > 0] / 1000.0
    decoded_range_m = np.linalg.norm(scans[0].points - lidar_origin, axis=1)
    assert decoded_range_m.shape == driver_range_m.shape
    assert np.abs(decoded_range_m - driver_range_m).max() < 0.002


def test_time_values_on_a_foreign_clock_leave_the_scan_undeskewed():
    n = 100
    since_boot_s = 1234.5 + np.linspace(0, 0.1, n)  # neither near the header stamp nor offsets from it
    msg = cloud_message(XYZ + [("timestamp", 16, FLOAT64)], {"x": np.ones(n), "y": np.ones(n), "z": np.ones(n), "timestamp": since_boot_s})
    scan = decode_pointcloud2(msg)
    assert detect_time_field(msg) is None and not scan.deskewable
    np.testing.assert_array_equal(scan.point_stamps_ns, np.full(n, T0_NS))


def test_absolute_nanoseconds_stored_as_float64_are_recognised():
    n = 100
    absolute_ns = T0_NS + np.linspace(0, 99e6, n)  # as livox_ros_driver2 stores `timestamp`
    msg = cloud_message(XYZ + [("timestamp", 16, FLOAT64)], {"x": np.ones(n), "y": np.ones(n), "z": np.ones(n), "timestamp": absolute_ns})
    field = detect_time_field(msg)
    assert (field.unit, field.relative) == ("ns", False)
    scan = decode_pointcloud2(msg)
    assert np.abs(scan.point_stamps_ns - absolute_ns.astype(np.int64)).max() <= 256  # float64 spacing at 1.6e18


def _same_scan(a: LidarScan, b: LidarScan) -> None:
    assert (a.stamp_ns, a.frame, a.deskewable) == (b.stamp_ns, b.frame, b.deskewable)
    for name in ("points", "point_stamps_ns", "intensity", "ring"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert (x.dtype, x.shape, x.tobytes()) == (y.dtype, y.shape, y.tobytes()), name


def test_clouds_decoded_from_their_cdr_bytes_equal_the_generic_path_to_the_bit():
    from datasets.cdr_fast import pointcloud2_from_cdr

    n = 120
    rng = np.random.default_rng(3)
    xyz = {"x": rng.uniform(-9, 9, n), "y": rng.uniform(-9, 9, n), "z": rng.uniform(-1, 3, n)}
    xyz["x"][5] = np.nan
    xyz["x"][9] = xyz["y"][9] = xyz["z"][9] = 0.0
    clouds = [
        (XYZ + [("intensity", 12, FLOAT32), ("ring", 16, UINT16), ("timestamp", 18, FLOAT64)],
         {"intensity": rng.uniform(0, 1, n), "ring": np.arange(n) % 16, "timestamp": T0_NS / 1e9 + np.arange(n) * 1e-4}, {}),
        (XYZ + [("t", 12, UINT32), ("ring", 16, UINT16)], {"t": np.arange(n) * 1000, "ring": np.arange(n) % 8},
         {"point_step": 20, "height": 4, "row_pad": 13}),
        (XYZ + [("time", 16, FLOAT32)], {"time": np.where(np.arange(n) == 7, np.nan, np.arange(n) * 1e-4)},
         {"point_step": 24, "frame": "/velodyne"}),
        (XYZ + [("t", 12, UINT32)], {"t": np.arange(n) * 1000}, {"point_step": 16, "bigendian": True}),
        (XYZ, {}, {"stamp_ns": 50_000_000}),
    ]
    store = typestore()
    for fields, values, options in clouds:
        msg = cloud_message(fields, {**xyz, **values}, **options)
        raw = store.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2").tobytes()
        _same_scan(pointcloud2_from_cdr(raw), decode_pointcloud2(msg))


def test_cdr_bytes_the_fast_decoder_cannot_read_go_the_generic_path():
    from datasets.cdr_fast import pointcloud2_from_cdr

    n = 10
    store = typestore()
    ones = {"x": np.ones(n), "y": np.ones(n), "z": np.ones(n)}
    raw = store.serialize_cdr(cloud_message(XYZ, ones), "sensor_msgs/msg/PointCloud2").tobytes()
    assert pointcloud2_from_cdr(raw) is not None
    for cut in (10, 40, len(raw) - 20):  # truncated in the header, the fields, the points
        assert pointcloud2_from_cdr(raw[:cut]) is None
    no_z = cloud_message(XYZ[:2], {"x": np.ones(n), "y": np.ones(n)})  # the generic path names the problem
    assert pointcloud2_from_cdr(store.serialize_cdr(no_z, "sensor_msgs/msg/PointCloud2").tobytes()) is None
