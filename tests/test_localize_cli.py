"""`orchard-localize`: the results files of a run, and one line + exit 1 for each kind of bad input.

The run is a small room written into a bag here: a planar scan ray-cast in the map, wheel
odometry with a 3 % scale error, the true poses as ground truth.
"""

import json

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from datasets.bag_writer import BagWriter
from datasets.config import from_dict
from datasets.map_io import save_map
from datasets.pictures import colour_of
from datasets.records import LaserScan2D, OccupancyGrid, StaticTransform, Trajectory, WheelOdometry
from datasets.trajectory_io import read_tum, write_tum
from slam.cli import localize_app
from slam.config import LocalizeConfig
from slam.localize_outputs import se2_matrices

runner = CliRunner()
RES_M = 0.05
T0_NS = 1_000_000_000_000


def room_grid() -> OccupancyGrid:
    """A 12 m x 8 m room with walls and a few boxes, origin at (-1, -1)."""
    data = np.zeros((160, 240), np.int8)
    data[:2], data[-2:], data[:, :2], data[:, -2:] = 100, 100, 100, 100
    for r, c, h, w in ((40, 60, 10, 10), (100, 120, 12, 6), (60, 180, 8, 20), (120, 40, 6, 30), (30, 150, 20, 4)):
        data[r:r + h, c:c + w] = 100
    return OccupancyGrid(data, RES_M, (-1.0, -1.0), "map")


def ray_cast(grid: OccupancyGrid, pose: np.ndarray, angles: np.ndarray, max_range_m: float = 12.0) -> np.ndarray:
    """(B,) ranges from pose (3,) along `angles` (sensor frame), marching 2 cm steps (all beams at once)."""
    steps = np.arange(0.0, max_range_m, 0.02, dtype=np.float32)
    a = angles + pose[2]
    col = ((pose[0] - grid.origin_xy[0] + np.outer(np.cos(a), steps)) / grid.resolution_m).astype(np.int32)
    row = ((pose[1] - grid.origin_xy[1] + np.outer(np.sin(a), steps)) / grid.resolution_m).astype(np.int32)
    h, w = grid.shape
    hit = grid.data[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)] == 100  # the room is walled in
    first = hit.argmax(axis=1)
    return np.where(hit.any(axis=1), steps[first], np.inf).astype(np.float64)


def room_run(tmp_path, with_scans=True, with_odometry=True, duration_s=14.0, blind=False):
    """bag/, map.yaml and ground_truth.tum of a drive through the room (5 Hz scans, 50 Hz odometry);
    `blind`: every range NaN (a failed or covered sensor)."""
    grid = room_grid()
    tmp_path.mkdir(parents=True, exist_ok=True)
    save_map(grid, tmp_path / "map.yaml")
    t = np.arange(0, duration_s, 0.02)
    yaw = 0.25 * np.sin(0.3 * t)
    speed = 0.5
    x = 1.0 + np.cumsum(speed * np.cos(yaw)) * 0.02
    y = 2.0 + np.cumsum(speed * np.sin(yaw)) * 0.02
    truth = np.column_stack([x, y, yaw])
    stamps = T0_NS + np.round(t * 1e9).astype(np.int64)
    write_tum(tmp_path / "ground_truth.tum", Trajectory(stamps, se2_matrices(truth), "map", "base_link"))
    # Odometry: 3 % long in distance, starting at the identity.
    steps = np.diff(truth[:, :2], axis=0, prepend=truth[:1, :2]) * 1.03
    body = np.einsum("nij,nj->ni", np.stack([np.cos(-yaw), -np.sin(-yaw), np.sin(-yaw), np.cos(-yaw)], 1).reshape(-1, 2, 2), steps)
    heading = yaw - yaw[0]
    odo_xy = np.cumsum(np.einsum("nij,nj->ni", np.stack([np.cos(heading), -np.sin(heading), np.sin(heading),
                                                         np.cos(heading)], 1).reshape(-1, 2, 2), body), axis=0)
    odom = np.column_stack([odo_xy, heading])
    angles = np.radians(np.arange(-180.0, 180.0, 1.0))
    T_base_laser = se2_matrices(np.array([[0.2, 0.0, 0.0]]))[0]
    with BagWriter(tmp_path / "bag", fmt="ros2") as bag:
        bag.write_static_transforms([StaticTransform("base_link", "laser", T_base_laser)], int(stamps[0]))
        for k in range(len(t)):
            if with_odometry:
                bag.write("/odom", WheelOdometry(int(stamps[k]), se2_matrices(odom[k])[0]))
            if with_scans and k % 10 == 0:
                sensor = truth[k] + [0.2 * np.cos(yaw[k]), 0.2 * np.sin(yaw[k]), 0.0]
                ranges = ray_cast(grid, sensor, angles) + np.random.default_rng(k).normal(0, 0.01, angles.size)
                ranges = np.full_like(ranges, np.nan) if blind else ranges
                bag.write("/scan", LaserScan2D(int(stamps[k]), float(angles[0]), float(np.radians(1.0)), ranges,
                                               0.1, 12.0, "laser"))
    return tmp_path / "bag", tmp_path / "map.yaml", tmp_path / "ground_truth.tum"


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    return room_run(tmp_path_factory.mktemp("room"))


def localize(*args):
    return runner.invoke(localize_app, [str(a) for a in args])


def test_a_run_writes_every_results_file_and_tracks_the_true_poses(room, tmp_path):
    bag, map_yaml, truth = room
    out = tmp_path / "out"
    result = localize(bag, "--map", map_yaml, "--initial-pose", "1.25,2.2,0.08", "--ground-truth", truth, "-o", out, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert json.loads((out / "summary.json").read_text()) == summary
    assert from_dict(LocalizeConfig, yaml.safe_load((out / "config.yaml").read_text())) == LocalizeConfig()
    assert (out / "trajectory.tum").read_text().splitlines()[:2] == ["# frame: base_link", "# parent: map"]
    lines = (out / "covariance.csv").read_text().splitlines()
    assert lines[0] == "t,xx,xy,yy,yaw-yaw,particles,converged" and len(lines) == 1 + summary["scans"] == 1 + 70
    estimate = read_tum(out / "trajectory.tum")
    assert len(estimate) == 70 and estimate.frame == "map"
    # The written estimate's errors at the scans' stamps (ground truth has a pose at each) are the
    # summary's, within the bound below.
    reference = read_tum(truth)
    at = np.searchsorted(reference.stamps_ns, estimate.stamps_ns)
    assert (reference.stamps_ns[at] == estimate.stamps_ns).all()
    errors_m = np.hypot(*(estimate.positions_xyz[:, :2] - reference.positions_xyz[at, :2]).T)
    assert errors_m.max() == pytest.approx(summary["position_max_m"], abs=1e-6) and errors_m.max() < 0.05
    assert np.sqrt(np.mean(errors_m**2)) == pytest.approx(summary["position_rmse_m"], abs=1e-6)
    assert int(lines[-1].split(",")[5]) == summary["particles_final"]
    # localization.png: the top view of the 12 m x 8 m room (+ the picture module's 0.6 m margin) at
    # 1360 px over 13.2 m, 20 px border, ground truth and estimate drawn; below, the particle panels.
    picture = cv2.imread(str(out / "localization.png"))
    main_h = int(np.ceil(9.2 * 1360 / 13.2)) + 40
    assert picture is not None and picture.shape[1] in (1400, 1401) and picture.shape[0] > main_h + 100
    for label in (0, 1):  # ground truth, then the estimate over it (mm apart: little truth shows)
        assert (picture[:main_h] == colour_of(label)).all(axis=2).sum() > 50, label
    assert (picture[:main_h] == colour_of(1)).all(axis=2).sum() > 1000
    assert (picture[main_h:] == (40, 40, 220)).all(axis=2).sum() > 1000  # the particles
    assert summary["odometry"] == "wheel odometry /odom" and summary["extrinsics_scan"] == "/tf_static"
    assert summary["updates"] >= 20 and summary["update_ms_mean"] > 0
    assert summary["position_rmse_m"] < 0.05 and summary["yaw_rmse_deg"] < 1.0
    # map_to_odom composed with odometry is the estimate.
    m2o = read_tum(out / "map_to_odom.tum")
    assert m2o.body == "odom" and np.allclose(m2o.stamps_ns, estimate.stamps_ns)


def test_without_an_initial_pose_it_localises_globally_in_the_room(room, tmp_path):
    bag, map_yaml, truth = room
    result = localize(bag, "--map", map_yaml, "--ground-truth", truth, "-o", tmp_path, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["start"] == "global"
    assert summary["within_bound_after_s"] is not None and summary["within_bound_after_s"] < 8.0
    assert summary["position_rmse_within_bound_m"] < 0.08


def error_line(result) -> str:
    assert result.exit_code == 1, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    return lines[0]


def test_scans_without_a_usable_range_give_one_warning_that_the_poses_are_the_odometrys(tmp_path):
    # Before: exit 0, 0 updates, nothing said.
    bag, map_yaml, truth = room_run(tmp_path / "blind", blind=True)
    result = localize(bag, "--map", map_yaml, "--initial-pose", "1,2,0", "-o", tmp_path / "out", "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["updates"] == 0
    assert result.stderr.strip() == (
        f"orchard-localize: warning: none of the {summary['scans']} scans gave the filter a measurement (no beam "
        "with a usable range, or no motion): the poses are the odometry's alone")


def test_a_map_that_does_not_load_is_one_line(room, tmp_path):
    bag, _, _ = room
    line = error_line(localize(bag, "--map", tmp_path / "missing.yaml", "-o", tmp_path))
    assert line == f"orchard-localize: error: map file not found: {tmp_path / 'missing.yaml'}"


def test_an_initial_pose_outside_the_map_or_in_an_obstacle_is_one_line(room, tmp_path):
    bag, map_yaml, _ = room
    line = error_line(localize(bag, "--map", map_yaml, "--initial-pose", "30,2,0", "-o", tmp_path))
    assert line == ("orchard-localize: error: initial pose (30.000, 2.000, 0.000) lies outside the map "
                    "(x -1.00..11.00 m, y -1.00..7.00 m)")
    line = error_line(localize(bag, "--map", map_yaml, "--initial-pose", "2.2,1.2,0", "-o", tmp_path))
    # the cell of (2.2, 1.2) m from the origin (-1, -1) m at 0.05 m: row 44, column 64
    assert line == ("orchard-localize: error: initial pose (2.200, 1.200, 0.000) lies inside an obstacle "
                    "(map cell row 44, col 64)")
    line = error_line(localize(bag, "--map", map_yaml, "--initial-pose", "2.2,1.2", "-o", tmp_path))
    assert line == "orchard-localize: error: --initial-pose must be 'x,y,yaw' (metres, radians), got '2.2,1.2'"


def test_a_source_without_scans_or_without_odometry_is_one_line(tmp_path):
    bag, map_yaml, _ = room_run(tmp_path / "a", with_scans=False, duration_s=1.0)
    line = error_line(localize(bag, "--map", map_yaml, "--initial-pose", "1,2,0", "-o", tmp_path))
    assert line == (f"orchard-localize: error: no scan in {bag}: no PointCloud2 or LaserScan messages "
                    "(topics: /odom, /tf_static)")
    bag, map_yaml, _ = room_run(tmp_path / "b", with_odometry=False, duration_s=1.0)
    line = error_line(localize(bag, "--map", map_yaml, "--initial-pose", "1,2,0", "-o", tmp_path))
    assert line == (f"orchard-localize: error: no odometry in {bag}: no nav_msgs/Odometry topic "
                    "(give --odometry lio or --odometry FILE.tum)")


def test_ground_truth_in_another_frame_than_the_map_is_one_line(room, tmp_path):
    bag, map_yaml, truth = room
    other = read_tum(truth)
    write_tum(tmp_path / "odom_truth.tum", Trajectory(other.stamps_ns, other.poses, "odom", "base_link"))
    line = error_line(localize(bag, "--map", map_yaml, "--initial-pose", "1,2,0", "--ground-truth",
                               tmp_path / "odom_truth.tum", "-o", tmp_path))
    assert line == ("orchard-localize: error: ground truth odom_truth.tum is in frame 'odom' but the map is in "
                    "frame 'map': the map frame cannot match")


def test_an_unknown_odometry_choice_is_one_line(room, tmp_path):
    bag, map_yaml, _ = room
    line = error_line(localize(bag, "--map", map_yaml, "--odometry", "gps", "-o", tmp_path))
    assert line == "orchard-localize: error: --odometry must be wheel, lio or a .tum file, got 'gps'"


def test_odometry_from_a_tum_file_gives_the_run_of_the_bag_odometry(room, tmp_path):
    from datasets.bags import BagReader

    bag, map_yaml, truth = room
    with BagReader(bag) as reader:
        records = [r for _, r in reader.records(["/odom"])]
    write_tum(tmp_path / "odom.tum", Trajectory(np.array([r.stamp_ns for r in records]),
                                                np.stack([r.T_odom_base for r in records]), "odom", "base_link"))
    runs = []
    for odometry in ("wheel", tmp_path / "odom.tum"):
        result = localize(bag, "--map", map_yaml, "--initial-pose", "1.25,2.2,0.08", "--ground-truth", truth,
                          "--odometry", odometry, "-o", tmp_path / "out", "--json")
        assert result.exit_code == 0, result.output
        runs.append(json.loads(result.stdout))
    assert runs[1]["odometry"] == f"TUM {tmp_path / 'odom.tum'}"
    assert runs[1]["position_rmse_m"] == pytest.approx(runs[0]["position_rmse_m"], abs=1e-6)
