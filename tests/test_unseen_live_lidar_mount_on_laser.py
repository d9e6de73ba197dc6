"""orchard-localize --live --T-base-lidar on a robot that sends only LaserScans: T_base_lidar mounts
a PointCloud2 LiDAR and is not used for the laser. Offline refuses it for a LaserScan bag; live
subscribes to both points and scan, so it says so in one warning line when the first scan comes.
Before: the option was left unused without a word."""

import logging

import numpy as np

from datasets.records import LaserScan2D, StaticTransform, WheelOdometry
from datasets.transforms import se2
from slam.config import LocalizeConfig
from slam.live_localize import LiveLocalizeConfig, LiveLocalizer
from tests.conftest import FakeSession
from tests.test_unseen_live_start import T0, open_grid

MOUNT = se2(0.3, 0.05, 0.1)
LINE = ("scan: T_base_lidar (--T-base-lidar) mounts a PointCloud2 LiDAR, and this is a LaserScan: it is not used "
        "for the laser (set the laser's mount as T_base_laser: 'x,y,z,qx,qy,qz,qw' in a --config file, or publish "
        "it on tf_static)")


def run(caplog, T_base_lidar, points: int = 0):
    session = FakeSession()
    cfg = LiveLocalizeConfig(particle_cloud_hz=0, localize=LocalizeConfig(T_base_lidar=T_base_lidar))
    node = LiveLocalizer(open_grid(), session, cfg, np.zeros(3))
    session.deliver("tf_static", [StaticTransform("base_link", "laser", MOUNT)])
    for k in range(35):
        session.deliver("odom", WheelOdometry(T0 + k * 20_000_000, se2(0.01 * k, 0, 0), [0.5, 0, 0], [0, 0, 0]))
    session.stats["points"].count("received", points)   # sweeps that came (none on a laser-only robot)
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        for k in range(6):
            session.deliver("scan", LaserScan2D(T0 + k * 10**8, -np.pi, np.pi / 18, np.full(36, 2.0), 0.1, 30.0, "laser"))
            while node.spin_once(0.0):
                pass
    assert session.stats["scan"].processed == 6
    np.testing.assert_allclose(node.inputs.extrinsic("laser", lidar=False), MOUNT, atol=1e-12)  # the laser's own
    return [r.getMessage() for r in caplog.records if "T_base_lidar" in r.getMessage()]


def test_a_lidar_mount_on_a_laser_only_robot_is_said_unused_once(caplog):
    assert run(caplog, "0,0,0.5,0,0,0,1") == [LINE]


def test_no_line_without_a_lidar_mount_or_while_sweeps_come(caplog):
    assert run(caplog, None) == []
    caplog.clear()
    assert run(caplog, "0,0,0.5,0,0,0,1", points=3) == []
