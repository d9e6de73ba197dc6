"""nav_msgs/Odometry whose child_frame_id is a frame mounted off the base (a wheel encoder's or an
IMU's): before, orchard-localize (offline and --live) and orchard-odometry's wheel factor took its
poses as base_link's without a word. Now it is moved onto the base with /tf_static, or, where no
transform joins the frames, refused (orchard-localize), left out with a warning (orchard-odometry's
optional wheel factor) or dropped and named (the live localiser)."""

import numpy as np
import pytest

from datasets.records import StaticTransform, WheelOdometry
from datasets.transforms import from_xyz_rpy, invert
from slam.errors import SlamError

T_BASE_WHEEL = from_xyz_rpy(0.0, 0.5, 0.0, 0.0, 0.0, np.pi / 2)   # 0.5 m to the left, yawed 90 deg


def as_wheel_link(record: WheelOdometry) -> WheelOdometry:
    """The base's odometry as a driver of the wheel_link frame publishes it (pose and twist)."""
    T_wheel_base = invert(T_BASE_WHEEL)
    R = T_wheel_base[:3, :3]
    v = R @ (record.linear_mps + np.cross(record.angular_radps, T_BASE_WHEEL[:3, 3]))
    return WheelOdometry(record.stamp_ns, record.T_odom_base @ T_BASE_WHEEL, v, R @ record.angular_radps,
                         record.frame, "wheel_link")


def wheel_link_bag(src, dst, with_mount: bool, end_s: float = 8.0):
    """The simulated bag's first `end_s` with /odom rewritten as wheel_link's (and its mount on /tf_static)."""
    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader

    with BagReader(src) as source, BagWriter(dst) as out:
        tf = source.static_transforms()
        mounts = [StaticTransform("base_link", c, tf.lookup("base_link", c)) for c in ("lidar_link", "imu_link")]
        out.write_static_transforms(mounts + ([StaticTransform("base_link", "wheel_link", T_BASE_WHEEL)]
                                              if with_mount else []), source.start_ns)
        for topic, record in source.records(["/points", "/imu", "/odom"], end_s=end_s):
            out.write(topic, as_wheel_link(record) if topic == "/odom" else record)
    return dst


@pytest.fixture(scope="module")
def sim_bag():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0) / "bag"


def _base_odometry(bag, end_s=8.0):
    from datasets.bags import BagReader

    with BagReader(bag) as reader:
        return [r for _, r in reader.records(["/odom"], end_s=end_s)]


def test_localize_moves_the_odometry_onto_the_base(sim_bag, tmp_path):
    from slam.localize_inputs import open_recording

    bag = wheel_link_bag(sim_bag, tmp_path / "bag", with_mount=True)
    recording = open_recording(bag)
    truth = _base_odometry(sim_bag)
    poses = recording.odometry.poses_at(np.array([r.stamp_ns for r in truth]))
    error = np.abs(poses - np.stack([r.T_odom_base for r in truth])).max()
    assert error < 1e-9  # before: 0.5 m and 90 deg off (the wheel_link's poses)
    assert recording.description["odometry"] == "wheel odometry /odom (wheel_link moved to base_link by its mount)"


def test_localize_refuses_an_odometry_frame_without_a_mount(sim_bag, tmp_path):
    from slam.localize_inputs import open_recording

    bag = wheel_link_bag(sim_bag, tmp_path / "bag", with_mount=False, end_s=3.0)
    with pytest.raises(SlamError) as err:
        open_recording(bag)
    assert str(err.value) == ("/odom gives the poses of 'wheel_link' (its child_frame_id), not base_link, and no "
                              "/tf_static or URDF transform joins them (give --odometry lio or FILE.tum)")


def test_odometry_wheel_factor_uses_the_base(sim_bag, tmp_path):
    from slam.pipeline import run_odometry

    moved = run_odometry(wheel_link_bag(sim_bag, tmp_path / "moved", with_mount=True), None)
    plain = run_odometry(sim_bag, None, end_s=8.0)
    # the same wheel increments up to rounding (before the rotated increments moved the end by 0.1 m)
    gap = np.linalg.norm(moved.trajectory.poses[-1, :3, 3] - plain.trajectory.poses[-1, :3, 3])
    assert gap < 0.01
    unjoined = run_odometry(wheel_link_bag(sim_bag, tmp_path / "alone", with_mount=False, end_s=3.0), None)
    assert ("/odom gives the poses of 'wheel_link' (its child_frame_id), not base_link, and no /tf_static or URDF "
            "transform joins them: run without the wheel odometry") in unjoined.warnings
    assert unjoined.topics["odom"] is None


def test_moved_twist_is_the_base_motion():
    """The moved twist is the base's: the derivative of the moved poses."""
    from slam.wheel_increments import odometry_in_base

    base_v, base_w = np.array([0.8, 0.0, 0.0]), np.array([0.0, 0.0, 0.4])
    dt = 1e-4
    T0 = from_xyz_rpy(1.0, 2.0, 0.0, 0.0, 0.0, 0.3)
    step = from_xyz_rpy(base_v[0] * dt, 0.0, 0.0, 0.0, 0.0, base_w[2] * dt)
    rec = [as_wheel_link(WheelOdometry(int(k * dt * 1e9), T, base_v, base_w)) for k, T in enumerate((T0, T0 @ step))]
    moved = [odometry_in_base(r, T_BASE_WHEEL, "base_link") for r in rec]
    assert np.allclose(moved[0].T_odom_base, T0, atol=1e-12)
    assert np.allclose(moved[0].linear_mps, base_v, atol=1e-12)
    assert np.allclose(moved[0].angular_radps, base_w, atol=1e-12)
    assert moved[0].child_frame == "base_link"
    assert not np.allclose(rec[0].linear_mps, base_v, atol=0.1)   # the wheel_link's own twist differs


def test_live_odometry_waits_for_the_mount_then_is_moved(caplog):
    """--live: wheel_link odometry is dropped and named until tf_static joins it to the base, then
    moved onto the base; an odometry frame other than odom_frame is named once."""
    from slam.live_inputs import LiveInputs
    from slam.live_localize_config import LiveLocalizeConfig
    from tests.test_live_localize import FakeSession

    session = FakeSession()
    cfg = LiveLocalizeConfig(scan_source="scan", particle_cloud_hz=0)
    inputs = LiveInputs(session, cfg, "map")
    T = [from_xyz_rpy(0.1 * k, 0.0, 0.0, 0.0, 0.0, 0.02 * k) for k in range(6)]
    base = [WheelOdometry(k * 20_000_000, T[k], [5.0, 0, 0], [0, 0, 1.0], "wheel_odom") for k in range(6)]
    with caplog.at_level("WARNING"):
        for r in base[:3]:
            session.deliver("odom", as_wheel_link(r))
        assert session.stats["odom"].dropped["unknown_child_frame"] == 3
        assert inputs.odometry.newest_ns() is None
        session.deliver("tf_static", [StaticTransform("base_link", "wheel_link", T_BASE_WHEEL)])
        for r in base[3:]:
            session.deliver("odom", as_wheel_link(r))
    track = inputs.odometry.track(base[3].stamp_ns, base[5].stamp_ns)
    poses = track.poses_at(np.array([r.stamp_ns for r in base[3:]]))
    assert np.abs(poses - np.stack(T[3:])).max() < 1e-9
    text = caplog.text
    assert ("odom: dropped until tf_static joins 'wheel_link' to base_link: the messages give the poses of "
            "'wheel_link' (their child_frame_id), not base_link's") in text
    assert "odom gives the poses of 'wheel_link' (its child_frame_id), not base_link" in inputs._odom_unjoined
    assert text.count("odom is in frame 'wheel_odom': map -> odom is published as map -> odom") == 1


def _odometry_frames_bag(src, dst, frame_at):
    """The first 3 s of `src` (/points, /odom) with each odometry message's header frame frame_at(t_s)."""
    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader

    with BagReader(src) as source, BagWriter(dst) as out:
        tf = source.static_transforms()
        out.write_static_transforms([StaticTransform("base_link", c, tf.lookup("base_link", c))
                                     for c in ("lidar_link", "imu_link")], source.start_ns)
        for topic, r in source.records(["/points", "/odom"], end_s=3.0):
            if topic == "/odom":
                r = WheelOdometry(r.stamp_ns, r.T_odom_base, r.linear_mps, r.angular_radps,
                                  frame_at((r.stamp_ns - source.start_ns) * 1e-9))
            out.write(topic, r)
    return dst


def test_localize_names_an_odometry_frame_other_than_odom(sim_bag, tmp_path):
    from slam.localize_inputs import open_recording

    other = open_recording(_odometry_frames_bag(sim_bag, tmp_path / "other", lambda t: "wheel_odom"))
    assert other.description["odometry"] == "wheel odometry /odom in frame 'wheel_odom' (map_to_odom.tum's odom)"
    # a driver restarted mid-recording into another frame: two tracks, refused
    mixed = _odometry_frames_bag(sim_bag, tmp_path / "mixed", lambda t: "odom" if t < 1.5 else "wheel_odom")
    with pytest.raises(SlamError, match=r"/odom of .* mixes header frames 'odom', 'wheel_odom': give one odometry"):
        open_recording(mixed)


def _scan_bag(src, dst, child: str, with_mount: bool, end_s: float = 6.0):
    """The simulated bag's LaserScan, its mounts and /odom (as `child`'s poses) alone: a 2D robot's bag."""
    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader

    with BagReader(src) as source, BagWriter(dst) as out:
        tf = source.static_transforms()
        first = next(r for _, r in source.records(["/scan"]))
        mounts = [StaticTransform("base_link", first.frame, tf.lookup("base_link", first.frame))]
        if with_mount:
            mounts.append(StaticTransform("base_link", "wheel_link", T_BASE_WHEEL))
        out.write_static_transforms(mounts, source.start_ns)
        for topic, record in source.records(["/scan", "/odom"], end_s=end_s):
            out.write(topic, as_wheel_link(record) if topic == "/odom" and child == "wheel_link" else record)
    return dst


def test_orchard_map_of_a_laser_scan_bag_moves_the_odometry_onto_the_base(sim_bag, tmp_path):
    # Before: the wheel_link's poses were taken as the base's: the scans placed 0.5 m aside and turned 90 deg.
    from datasets.trajectory_io import read_tum
    from slam.map_pipeline import build_map

    base = build_map(_scan_bag(sim_bag, tmp_path / "base_bag", "base_link", False), tmp_path / "base")
    moved = build_map(_scan_bag(sim_bag, tmp_path / "wheel_bag", "wheel_link", True), tmp_path / "wheel")
    assert moved["poses"] == base["poses"] == "2D SLAM on the scans and wheel odometry /odom"
    a, b = (read_tum(tmp_path / name / "trajectory.tum") for name in ("base", "wheel"))
    assert np.abs(a.poses - b.poses).max() < 1e-3


def test_orchard_map_of_a_laser_scan_bag_maps_by_scan_matching_where_no_mount_is_known(sim_bag, tmp_path):
    from slam.map_pipeline import build_map

    summary = build_map(_scan_bag(sim_bag, tmp_path / "bag", "wheel_link", False, end_s=3.0), tmp_path / "out")
    assert summary["poses"] == "2D SLAM on the scans alone (no odometry: constant-velocity guess)"
    assert summary["warnings"] == ["/odom gives the poses of 'wheel_link' (its child_frame_id), not base_link, and "
                                   "no /tf_static or URDF transform joins them: mapped by scan matching alone"]
