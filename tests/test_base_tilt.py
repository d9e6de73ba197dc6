"""slam.base_tilt: the vertical in base_link from an IMU on a driving, turning, tilted robot, and
the rotation that levels a sweep on it."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets.records import Trajectory
from slam.base_tilt import checked_tilt, level_rotation, tilt_from_attitude, tilt_from_imu
from slam.errors import SlamError
from slam.odometry_history import OdometryHistory

G = 9.80665
PITCH, ROLL = np.radians(-5.0), np.radians(2.0)          # nose up on a slope, leaning left
R_BASE_IMU = Rotation.from_euler("xz", [np.pi, 0.5]).as_matrix()   # upside down, turned 0.5 rad
R_IMU_LEVER = np.array([-0.3, 0.2, 0.5])                   # the IMU's place in base_link (m)


def test_the_level_rotation_turns_the_vertical_onto_z_and_keeps_the_heading():
    rng = np.random.default_rng(3)
    yaw, pitch, roll = rng.uniform(-np.pi, np.pi, 50), rng.uniform(-0.6, 0.6, 50), rng.uniform(-0.6, 0.6, 50)
    R_world_base = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll])).as_matrix()
    up = R_world_base[:, 2, :]                              # the world's z in base_link
    R = level_rotation(up)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", R, up), np.tile([0.0, 0.0, 1.0], (50, 1)), atol=1e-12)
    heading = Rotation.from_euler("Z", yaw[:, None]).as_matrix()
    np.testing.assert_allclose(heading @ R, R_world_base, atol=1e-12)


def drive(duration_s=8.0, rate_hz=200.0):
    """A base on a constant tilt driving a planar path: speed and turn rate varying. Returns IMU
    stamps (N,), specific force in the IMU frame (N, 3), the odometry at 50 Hz and the true
    vertical in base_link (3,)."""
    dt = 1e-3
    t = np.arange(0.0, duration_s + 1.0, dt)
    v = 0.3 + 0.4 * np.sin(t)                 # m/s forward
    w = 0.8 * np.cos(0.7 * t)                 # rad/s
    yaw = np.cumsum(w) * dt
    xy = np.cumsum(np.column_stack([v * np.cos(yaw), v * np.sin(yaw)]), axis=0) * dt
    R_world_base = Rotation.from_euler("ZYX", np.column_stack([yaw, np.full_like(t, PITCH), np.full_like(t, ROLL)])).as_matrix()
    imu_world = np.column_stack([xy, np.zeros_like(t)]) + R_world_base @ R_IMU_LEVER
    accel_world = np.gradient(np.gradient(imu_world, dt, axis=0), dt, axis=0)
    force_base = np.einsum("kji,kj->ki", R_world_base, accel_world + [0.0, 0.0, G])
    force_imu = force_base @ R_BASE_IMU           # R_BASE_IMU^T f
    keep = slice(500, 500 + int(duration_s * 1000), int(1000 / rate_hz))
    stamps = (t[keep] * 1e9).astype(np.int64)
    odo = slice(500, 500 + int(duration_s * 1000), 20)
    poses = np.tile(np.eye(4), (len(t[odo]), 1, 1))
    poses[:, :3, :3] = Rotation.from_euler("Z", yaw[odo][:, None]).as_matrix()
    poses[:, :2, 3] = xy[odo]
    odometry = OdometryHistory.of(Trajectory((t[odo] * 1e9).astype(np.int64), poses), "wheel odometry")
    up_true = Rotation.from_euler("YX", [PITCH, ROLL]).as_matrix()[2]    # R_level_base's last row
    return stamps, force_imu[keep], odometry, up_true


def mount():
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_BASE_IMU, R_IMU_LEVER
    return T


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0)))


def test_the_vertical_from_an_imu_on_a_turning_accelerating_robot_is_within_a_quarter_of_a_degree():
    stamps, force, odometry, up_true = drive()
    track = tilt_from_imu(stamps, force, mount(), odometry, 0.5, "IMU /imu")
    inner = (track.stamps_ns > stamps[0] + 5e8) & (track.stamps_ns < stamps[-1] - 5e8)
    errors = angle_deg(track.up_base[inner], up_true)
    # measured 0.14-0.18 deg: the base's acceleration is taken in the plane, not along the tilted
    # axes (a LiDAR 1 m up moves 3 mm for it)
    assert errors.max() < 0.25
    # the force alone (gravity plus the drive's accelerations) points up to degrees away
    force_base = force @ R_BASE_IMU.T
    naive = force_base / np.linalg.norm(force_base, axis=1, keepdims=True)
    assert angle_deg(naive, up_true).max() > 2.0


def test_readings_in_g_give_the_same_vertical():
    stamps, force, odometry, _ = drive(4.0)
    in_si = tilt_from_imu(stamps, force, mount(), odometry, 0.5, "IMU")
    in_g = tilt_from_imu(stamps, force / G, mount(), odometry, 0.5, "IMU")
    np.testing.assert_allclose(in_g.up_base, in_si.up_base, atol=1e-3)


def test_the_rotation_at_a_stamp_levels_a_tilted_vertical_post():
    stamps, force, odometry, up_true = drive(4.0)
    track = tilt_from_imu(stamps, force, mount(), odometry, 0.5, "IMU")
    R = track.rotation_at(int(stamps[len(stamps) // 2]))
    post_base = np.outer([0.2, 1.0, 2.0], up_true) + [3.0, 0.0, 0.0]   # a post 3 m ahead, seen tilted
    levelled = post_base @ R.T
    spread_m = lambda p: np.hypot(*(p[-1, :2] - p[0, :2]))   # noqa: E731 (0.2 m to 2.0 m up the post)
    assert spread_m(post_base) > 0.15
    assert spread_m(levelled) < 0.006                        # measured 4.7 mm: the vertical's 0.15 deg


def test_an_attitude_in_a_levelled_frame_gives_its_vertical():
    R = Rotation.from_euler("ZYX", [[1.0, PITCH, ROLL], [-2.0, 0.1, -0.2]]).as_matrix()
    track = tilt_from_attitude(np.array([0, 10], np.int64), R, "LiDAR-inertial odometry's attitude")
    np.testing.assert_allclose(track.rotation_at(0), Rotation.from_euler("YX", [PITCH, ROLL]).as_matrix(), atol=1e-12)


def test_an_imu_mount_that_puts_gravity_sideways_is_refused_in_one_line():
    stamps, force, odometry, _ = drive(4.0)
    sideways = mount()
    sideways[:3, :3] = Rotation.from_euler("y", np.pi / 2).as_matrix() @ R_BASE_IMU
    track = tilt_from_imu(stamps, force, sideways, odometry, 0.5, "IMU /imu (/tf_static), 0.5 s windows")
    with pytest.raises(SlamError, match=r"^IMU /imu \(/tf_static\), 0\.5 s windows: gravity lies 94\.7 deg from "
                                        r"base_link's z \(median over the recording; more than level_max_tilt_deg 30\): "
                                        r"is the IMU's mount \(/tf_static, --T-base-imu\) right\? Set level_sweeps: "
                                        r"false to slice the sweeps untilted$"):
        checked_tilt(track, 30.0)
