"""CARMEN logs: real Intel and fr079 logs with their corrected poses, small logs made here, bad input."""

import bz2
import gzip

import numpy as np
import pytest

from datasets.carmen import read_carmen
from datasets.carmen_bag import carmen_to_bag
from datasets.carmen_reference import match_reference, read_corrected_poses, reference_for_scans
from datasets.errors import DatasetError
from datasets.metrics import ate, rpe
from datasets.records import Trajectory
from datasets.transforms import yaw_of
from tests.conftest import require_file

HEADER = "# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp\n"


def flaser(n, ranges, laser, robot, ipc, logger, host="host"):
    values = " ".join(f"{r:.2f}" for r in ranges)
    pose = " ".join(f"{v:.6f}" for v in (*laser, *robot))
    return f"FLASER {n} {values} {pose} {ipc:.6f} {host} {logger:.6f}\n"


def odom(x, y, theta, tv, rv, ipc, logger):
    return f"ODOM {x:.6f} {y:.6f} {theta:.6f} {tv:.6f} {rv:.6f} 0.000000 {ipc:.6f} host {logger:.6f}\n"


def small_log(scans=20):
    """A log with `scans` FLASER lines (laser 0.1 m ahead of the base) and two ODOM lines per scan."""
    lines = [HEADER, "PARAM robot_frontlaser_offset 0.1 nohost 0\n"]
    for k in range(scans):
        t = 0.2 * k
        x, theta = 0.1 * k, 0.01 * k
        lines.append(odom(x, 0.0, theta, 0.5, 0.05, 1000 + t, t))
        ranges = 1.0 + 0.01 * np.arange(180) + k * 0.01
        laser = (x + 0.1 * np.cos(theta), 0.1 * np.sin(theta), theta)
        lines.append(flaser(180, ranges, laser, (x, 0.0, theta), 1000 + t + 0.05, t + 0.05))
        lines.append(odom(x + 0.05, 0.0, theta, 0.5, 0.05, 1000 + t + 0.1, t + 0.1))
    return "".join(lines)


@pytest.fixture(scope="module")
def intel(shared_data):
    return read_carmen(require_file(shared_data / "carmen" / "intel.clf.bz2"))


def test_intel_log_has_the_published_scan_and_odometry_counts(intel):
    assert len(intel.scans) == 13631
    assert len(intel.odometry) == 26915
    scan = intel.scans[0]
    assert scan.ranges_m.shape == (180,)
    assert scan.angle_min_rad == pytest.approx(-np.pi / 2)
    assert scan.angle_increment_rad == pytest.approx(np.radians(1.0))
    assert scan.range_max_m == 80.0  # 81.83 readings are "no return"
    assert not scan.valid_mask()[np.isclose(scan.ranges_m, 81.83)].any()
    assert intel.timestamp_source == "logger"
    # Logger time: the first ODOM is logged at 0 s, the first scan at 0.000246 s.
    assert intel.odometry[0].stamp_ns == 0
    assert intel.scan_stamps_ns[0] == 246_000
    assert (np.diff(intel.scan_stamps_ns) >= 0).all()
    assert (np.diff([o.stamp_ns for o in intel.odometry]) >= 0).all()
    # 45 minutes of logging.
    assert intel.scan_stamps_ns[-1] * 1e-9 / 60 == pytest.approx(45, abs=1.5)
    np.testing.assert_allclose(intel.T_base_laser, np.eye(4))


def test_intel_scans_match_the_corrected_log_by_timestamp(intel, shared_data):
    corrected_path = require_file(shared_data / "carmen" / "intel-corrected.log.gz")
    corrected = read_carmen(corrected_path)
    reference = read_corrected_poses(corrected_path)
    assert len(reference) == 910 and reference.frame == "map"
    scan_idx, ref_idx = match_reference(intel, reference, reference_scans=corrected.scans)
    assert scan_idx.size == 910
    # The matched scans are the same measurements: identical ranges, stamps within the 5 ms
    # rounding of the corrected log's 6-digit stamps.
    for a, b in zip(scan_idx[::37], ref_idx[::37]):
        np.testing.assert_allclose(intel.scans[a].ranges_m, corrected.scans[b].ranges_m, atol=1e-9)
    assert np.abs(intel.scan_stamps_ns[scan_idx] - reference.stamps_ns[ref_idx]).max() <= 5_000_000
    # Time alone pairs most of them (bursts of scans 1 ms apart make some ambiguous).
    by_time, _ = match_reference(intel, reference)
    assert by_time.size == 910
    assert np.mean(by_time == scan_idx) > 0.75

    idx, ref_traj = reference_for_scans(intel, corrected_path)
    assert np.array_equal(idx, scan_idx)
    assert np.array_equal(ref_traj.stamps_ns, intel.scan_stamps_ns[scan_idx])
    # Wheel odometry against the corrected poses: locally good (a decimetre per metre driven), but
    # its heading drift over 45 minutes puts it metres off the building's corrected layout.
    odometry = Trajectory(intel.scan_stamps_ns[idx], intel.scan_laser_poses.poses[idx])
    assert ate(odometry, ref_traj, align="se3")["rmse_m"] > 5.0
    assert rpe(odometry, ref_traj, delta=1.0, unit="m")["trans_rmse_m"] < 0.2
    # The corrected run starts where the odometry does.
    np.testing.assert_allclose(ref_traj.poses[0, :2, 3], odometry.poses[0, :2, 3], atol=1.0)


def test_fr079_log_has_360_beams_the_laser_offset_and_its_corrected_poses(shared_data):
    log = read_carmen(require_file(shared_data / "carmen" / "fr079.clf.bz2"))
    assert len(log.scans) == 4934 and len(log.odometry) == 8951
    assert log.scans[0].ranges_m.shape == (360,)
    assert log.scans[0].angle_increment_rad == pytest.approx(np.radians(0.5))
    assert log.scans[0].range_max_m == pytest.approx(80.99)  # PARAM robot_front_laser_max
    assert log.T_base_laser[0, 3] == pytest.approx(-0.04)  # PARAM robot_frontlaser_offset
    # The laser poses in the FLASER lines agree with the offset.
    offset = np.linalg.inv(log.scan_odometry.poses[100]) @ log.scan_laser_poses.poses[100]
    assert offset[0, 3] == pytest.approx(-0.04, abs=1e-5)
    corrected_path = require_file(shared_data / "carmen" / "freiburg-079-corrected.log.gz")
    idx, reference = reference_for_scans(log, corrected_path)
    assert idx.size == 4791
    base = read_corrected_poses(corrected_path, body="base")
    laser = read_corrected_poses(corrected_path, body="laser")
    # The base sits 4 cm ahead of the laser along the heading.
    step = base.poses[:, :2, 3] - laser.poses[:, :2, 3]
    heading = np.column_stack([np.cos(yaw_of(laser.poses)), np.sin(yaw_of(laser.poses))])
    np.testing.assert_allclose(np.einsum("ij,ij->i", step, heading), 0.04, atol=1e-9)


@pytest.mark.parametrize("compress", ["plain", "gz", "bz2"])
def test_small_log_reads_the_same_plain_gzip_and_bzip2(tmp_path, compress):
    text = small_log().encode()
    path = tmp_path / f"small.log{'' if compress == 'plain' else '.' + compress}"
    path.write_bytes({"plain": text, "gz": gzip.compress(text), "bz2": bz2.compress(text)}[compress])
    log = read_carmen(path)
    assert len(log.scans) == 20 and len(log.odometry) == 40
    assert log.scans[3].stamp_ns == 650_000_000
    np.testing.assert_allclose(log.scans[3].ranges_m, 1.03 + 0.01 * np.arange(180), atol=1e-9)
    np.testing.assert_allclose(log.T_base_laser[:3, 3], [0.1, 0.0, 0.0])
    odo = log.odometry[1]
    assert odo.stamp_ns == 100_000_000
    np.testing.assert_allclose(odo.T_odom_base[:2, 3], [0.05, 0.0])
    np.testing.assert_allclose(odo.linear_mps, [0.5, 0, 0])
    np.testing.assert_allclose(odo.angular_radps, [0, 0, 0.05])
    np.testing.assert_allclose(yaw_of(log.scan_odometry.poses), 0.01 * np.arange(20), atol=1e-6)


def test_robotlaser_and_rear_laser_lines_carry_their_own_geometry(tmp_path):
    ranges = " ".join(["2.0"] * 5)
    remissions = " ".join(["0.5"] * 5)
    line = (f"ROBOTLASER1 0 -0.5 1.0 0.25 30.0 0.01 0 5 {ranges} 5 {remissions} "
            "1.2 0.0 0.0 1.0 0.0 0.0 0.3 0.0 0.5 0.2 1.0 12.5 host 2.5\n")
    rear = "RLASER 181 " + " ".join(["3.0"] * 181) + " -0.2 0 3.141593 0 0 0 13.0 host 3.0\n"
    path = tmp_path / "robot.clf"
    path.write_text(HEADER + line + rear + "NEFF 12\n")
    log = read_carmen(path)
    scan = log.scans[0]
    assert scan.stamp_ns == 2_500_000_000
    assert (scan.angle_min_rad, scan.angle_increment_rad, scan.range_max_m) == (-0.5, 0.25, 30.0)
    np.testing.assert_allclose(scan.intensities, 0.5)
    np.testing.assert_allclose(log.T_base_laser[:3, 3], [0.2, 0.0, 0.0])  # laser pose - robot pose
    assert len(log.rear_scans) == 1 and log.rear_scans[0].frame == "rear_laser"
    assert log.rear_scans[0].angle_increment_rad == pytest.approx(np.radians(1.0))
    np.testing.assert_allclose(log.T_base_rear_laser[:2, 3], [-0.2, 0.0], atol=1e-9)
    assert abs(yaw_of(log.T_base_rear_laser)) == pytest.approx(np.pi, abs=1e-5)  # looking backwards
    assert log.skipped == {"NEFF": 1}


def test_bad_logs_name_the_file_and_line(tmp_path):
    path = tmp_path / "bad.log"
    good = flaser(180, np.ones(180), (0, 0, 0), (0, 0, 0), 1.0, 1.0)
    short = flaser(180, np.ones(179), (0, 0, 0), (0, 0, 0), 2.0, 2.0)
    path.write_text(HEADER + good + short)
    with pytest.raises(DatasetError, match=r"bad.log:3: FLASER line has 188 numbers, expected 189"):
        read_carmen(path)
    path.write_text(HEADER + good + good.replace(" 1.00 ", " x.yz ", 1))
    with pytest.raises(DatasetError, match=r"bad.log:3: FLASER line: 'x.yz' is not a number"):
        read_carmen(path)
    path.write_text(HEADER + "ODOM 1 2 3 4 5 6 7.0 host 7.0\nODOM 1 2 3 host 8.0\n")
    with pytest.raises(DatasetError, match=r"bad.log:3: ODOM line has 4 numbers, expected 8"):
        read_carmen(path)
    path.write_text(HEADER + "FLASER\n")
    with pytest.raises(DatasetError, match=r"bad.log:2: FLASER line: no beam count"):
        read_carmen(path)
    path.write_text(HEADER + "PARAM robot_frontlaser_offset 0.0 nohost 0\n")
    with pytest.raises(DatasetError, match=r"bad.log: no CARMEN laser or odometry messages"):
        read_carmen(path)
    path.write_bytes(b"ODOM 1 2 3\n\xff\xfe\x00binary")
    with pytest.raises(DatasetError, match=r"bad.log:2: not a CARMEN text log \(binary data at byte 11\)"):
        read_carmen(path)
    corrupt = tmp_path / "cut.clf.bz2"
    corrupt.write_bytes(bz2.compress(small_log().encode())[:300])
    with pytest.raises(DatasetError, match=r"cut.clf.bz2: corrupt compressed CARMEN log"):
        read_carmen(corrupt)
    with pytest.raises(DatasetError, match=r"CARMEN log not found: .*none.clf"):
        read_carmen(tmp_path / "none.clf")


@pytest.mark.parametrize("fmt", ["ros2", "ros1"])
def test_carmen_to_bag_writes_scan_odom_and_tf_that_read_back(tmp_path, fmt):
    from datasets.bags import BagReader

    path = tmp_path / "small.log"
    path.write_text(small_log(scans=15))
    bag_path = tmp_path / ("small.bag" if fmt == "ros1" else "small_bag")
    summary = carmen_to_bag(path, bag_path, fmt=fmt)
    assert (summary["scans"], summary["odometry"], summary["tf"]) == (15, 30, 30)
    log = read_carmen(path)
    with BagReader(bag_path) as bag:
        assert {name: info.count for name, info in bag.topics.items()} == {
            "/scan": 15, "/odom": 30, "/tf": 30, "/tf_static": 1}
        np.testing.assert_allclose(bag.static_transforms().lookup("base_link", "laser"), log.T_base_laser, atol=1e-9)
        scans = [rec for _, rec in bag.records(["/scan"])]
        odoms = [rec for _, rec in bag.records(["/odom"])]
        tfs = [rec for _, rec in bag.records(["/tf"])]
    assert [s.stamp_ns for s in scans] == log.scan_stamps_ns.tolist()
    np.testing.assert_allclose(scans[7].ranges_m, log.scans[7].ranges_m, atol=1e-6)
    assert scans[7].angle_increment_rad == pytest.approx(log.scans[7].angle_increment_rad, abs=1e-7)
    np.testing.assert_allclose(odoms[5].T_odom_base, log.odometry[5].T_odom_base, atol=1e-9)
    assert (tfs[5][0].parent, tfs[5][0].child) == ("odom", "base_link")
    np.testing.assert_allclose(tfs[5][0].T_parent_child, log.odometry[5].T_odom_base, atol=1e-9)
