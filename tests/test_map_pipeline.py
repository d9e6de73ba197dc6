"""`build_map` on a planar-scan bag written here, on a real CARMEN log, and on bad input."""

import json
import math

import cv2
import numpy as np
import pytest
import yaml

from conftest import copy_sim_bag, require_file
from datasets.bag_writer import BagWriter
from datasets.config import from_dict, to_dict
from datasets.map_io import load_map
from datasets.pictures import colour_of
from datasets.records import LaserScan2D, StaticTransform, WheelOdometry
from datasets.trajectory_io import read_tum
from datasets.transforms import se2
from slam.errors import SlamError
from slam.map_pipeline import MapPipelineConfig, build_map


def room_scan(x: float, stamp_ns: int) -> LaserScan2D:
    """A 360-beam scan from (x, 0) inside the square room [-3, 7] x [-3, 3] (walls only)."""
    angles = np.radians(np.arange(-180.0, 180.0, 1.0))
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (7.0 - x) / c, np.where(c < 0, (-3.0 - x) / c, np.inf))
        ty = np.where(s > 0, 3.0 / s, np.where(s < 0, -3.0 / s, np.inf))
    return LaserScan2D(stamp_ns, -math.pi, math.radians(1.0), np.minimum(tx, ty), 0.05, 30.0, frame="laser")


@pytest.fixture(scope="module")
def scan_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "room"
    with BagWriter(path, fmt="ros2") as writer:
        writer.write_static_transforms([StaticTransform("base_link", "laser", se2(0.0, 0.0, 0.0))], 0)
        for k in range(40):
            stamp = 1_000_000_000 + k * 100_000_000
            x = 0.1 * k
            writer.write("/odom", WheelOdometry(stamp, se2(x, 0.0, 0.0)))
            writer.write("/scan", room_scan(x, stamp + 1_000_000))
    return path


def test_a_laser_scan_bag_is_mapped_from_its_wheel_odometry(scan_bag, tmp_path):
    summary = build_map(scan_bag, tmp_path, MapPipelineConfig(laser_slam=False))  # no 2D SLAM: the odometry alone
    assert summary["poses"] == "wheel odometry /odom" and summary["scans_mapped"] == 39
    grid = load_map(tmp_path / "map_clean.yaml")
    walls = np.array([[7.0, 0.0], [-3.0, 1.0], [2.0, 3.0], [2.0, -3.0]])
    for xy in walls:  # the walls lie on cell edges: one of the two cells beside each is occupied
        r, c = grid.world_to_grid(xy)
        assert (grid.data[r - 1:r + 2, c - 1:c + 2] == 100).any(), xy
    assert grid.data[tuple(grid.world_to_grid(np.array([2.0, 0.5])))] == 0
    assert len(read_tum(tmp_path / "trajectory.tum")) == 39
    # summary.json is the returned summary, whose figures are the written grids'.
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    built = load_map(tmp_path / "map.yaml")
    assert summary["map_shape"] == list(built.shape) == list(grid.shape) and summary["origin_xy"] == list(grid.origin_xy)
    assert summary["occupied_cells"] == (grid.data == 100).sum() and summary["free_cells"] == (grid.data == 0).sum()
    # config.yaml holds exactly the settings of the run.
    assert yaml.safe_load((tmp_path / "config.yaml").read_text()) == to_dict(MapPipelineConfig(laser_slam=False))
    # map.png: as built, cleaned (both scaled to the top view's height) and the top view, under a
    # 34-pixel title band, 10 pixels apart; the top view spans the map plus the picture module's
    # 5 % (at least 0.5 m) margin at 960 px over the longer side, 20 px border.
    picture = cv2.imread(str(tmp_path / "map.png"))
    span_m = np.array(grid.shape[::-1]) * grid.resolution_m
    span_m += 2 * max(0.05 * span_m.max(), 0.5)
    top_w, top_h = np.ceil(span_m * 960 / span_m.max()).astype(int) + 40
    grid_w = round(grid.shape[1] * top_h / grid.shape[0])
    assert picture is not None and picture.shape == (34 + top_h, 2 * grid_w + top_w + 20, 3)
    cleaned_panel = picture[34:, grid_w + 10:2 * grid_w + 10]
    assert (cleaned_panel == 0).all(axis=2).mean() == pytest.approx((grid.data == 100).mean(), rel=0.1)
    assert (picture[34:, 2 * grid_w + 20:] == colour_of(0)).all(axis=2).sum() > 500  # the trajectory


def test_the_written_config_loads_back_into_the_config_the_run_used(scan_bag, tmp_path):
    config = MapPipelineConfig(laser_slam=False)
    build_map(scan_bag, tmp_path, config)
    assert from_dict(MapPipelineConfig, yaml.safe_load((tmp_path / "config.yaml").read_text())) == config


def test_a_carmen_log_is_mapped_from_its_corrected_poses(shared_data, tmp_path):
    corrected = require_file(shared_data / "carmen" / "intel-corrected.log.gz")
    summary = build_map(corrected, tmp_path, poses=corrected)
    assert summary["scans_mapped"] == 910 and summary["frame"] == "map"
    assert summary["occupied_cells"] > 5000 and summary["free_cells"] > 20 * 5000


def test_a_missing_input_is_named(tmp_path):
    with pytest.raises(SlamError, match=r"^input not found: .*nothing\.bag$"):
        build_map(tmp_path / "nothing.bag", tmp_path / "out")


def test_a_bag_without_scans_or_clouds_is_refused(tmp_path):
    path = tmp_path / "odom_only"
    with BagWriter(path, fmt="ros2") as writer:
        writer.write("/odom", WheelOdometry(1, np.eye(4)))
    with pytest.raises(SlamError, match=r"^no PointCloud2 or LaserScan topic in .*odom_only \(topics: /odom\)$"):
        build_map(path, tmp_path / "out")


def test_a_scan_bag_without_poses_or_odometry_is_refused_when_laser_slam_is_off(tmp_path):
    path = tmp_path / "scans_only"
    with BagWriter(path, fmt="ros2") as writer:
        writer.write("/scan", room_scan(0.0, 1))
    with pytest.raises(SlamError, match=r"^a LaserScan bag without wheel odometry needs poses: give --poses \(TUM or "
                                        r"corrected CARMEN log\), or leave laser_slam on to map it by scan matching alone$"):
        build_map(path, tmp_path / "out", MapPipelineConfig(laser_slam=False))


def test_a_scan_bag_without_odometry_is_mapped_by_scan_matching_alone(tmp_path):
    # The room's end walls fix the motion along x: 40 scans 0.1 m apart (1 m/s), no /odom.
    # Measured: largest error 0.7 mm along x, 0.14 mm across.
    path = tmp_path / "scans_only"
    with BagWriter(path, fmt="ros2") as writer:
        writer.write_static_transforms([StaticTransform("base_link", "laser", se2(0.0, 0.0, 0.0))], 0)
        for k in range(40):
            writer.write("/scan", room_scan(0.1 * k, 1_001_000_000 + k * 100_000_000))
    summary = build_map(path, tmp_path / "out")
    assert summary["poses"] == "2D SLAM on the scans alone (no odometry: constant-velocity guess)"
    assert summary["slam2d"]["matched"] == 39 and summary["slam2d"]["lost"] == 0
    xyz = read_tum(tmp_path / "out" / "trajectory.tum").positions_xyz
    assert len(xyz) == 40
    assert np.abs(xyz[:, 0] - 0.1 * np.arange(40)).max() < 0.005 and np.abs(xyz[:, 1]).max() < 0.005


def test_the_real_hokuyo_bag_without_odometry_is_mapped_with_its_scans_in_register(shared_data, tmp_path):
    """CCNY's scan_tools demo (handheld Hokuyo, 360 scans, no odometry, no ground truth): every
    10th scan against the scans more than 2 s away from it, at the SLAM poses. Measured: the 90th
    percentile of a scan's point-to-nearest-point distances 2.7 mm median, 6.7 mm at most; with
    every pose left at the start (no scan matching) 15 mm and 0.60 m."""
    from scipy.spatial import cKDTree

    from datasets.bags import BagReader

    bag = require_file(shared_data / "ros1_bags" / "hokuyo_scan_demo.bag")
    summary = build_map(bag, tmp_path)
    assert summary["poses"].startswith("2D SLAM on the scans alone") and summary["slam2d"]["lost"] == 0
    poses = read_tum(tmp_path / "trajectory.tum").poses
    with BagReader(bag) as reader:
        scans = [r for _, r in reader.records([reader.find_topic("scan")])]
    assert len(poses) == len(scans) == 360
    points = []
    for scan, T in zip(scans, poses):
        ok = scan.valid_mask()
        xy = np.column_stack([scan.ranges_m[ok] * np.cos(scan.angles_rad[ok]), scan.ranges_m[ok] * np.sin(scan.angles_rad[ok])])
        points.append(xy @ T[:2, :2].T + T[:2, 3])
    spread = [np.percentile(cKDTree(np.vstack(points[:max(k - 20, 0)] + points[k + 21:])).query(points[k])[0], 90)
              for k in range(0, len(scans), 10)]
    assert np.median(spread) < 0.005 and max(spread) < 0.02, (np.median(spread), max(spread))


def test_scan_topic_alone_maps_the_planar_laser_of_a_bag_that_also_has_a_lidar(tmp_path):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 20.0, 0)  # /points, /scan, /odom, /imu
    summary = build_map(run / "bag", tmp_path, scan_topic="/scan", config=MapPipelineConfig(laser_slam=False))
    assert summary["poses"] == "wheel odometry /odom" and "odometry" not in summary
    assert summary["scans_mapped"] == len(read_tum(tmp_path / "trajectory.tum")) > 150


def test_a_bag_with_two_imu_topics_is_mapped_with_the_one_named(tmp_path):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 20.0, 0)
    bag = copy_sim_bag(run / "bag", tmp_path / "two_imus",
                       lambda topic, rec: [(topic, rec), ("/imu_raw", rec)] if topic == "/imu" else [(topic, rec)])
    from datasets.errors import TopicError

    with pytest.raises(TopicError, match=r"^several imu topics in two_imus: /imu, /imu_raw; choose one \(--imu-topic\)$"):
        build_map(bag, tmp_path / "refused")
    summary = build_map(bag, tmp_path / "out", imu_topic="/imu", ground_truth=run / "ground_truth.tum")
    assert summary["odometry"]["mode"] == "lio" and summary["odometry"]["ate_rmse_m"] < 0.025  # 0.0124 m
