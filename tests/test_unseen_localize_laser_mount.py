"""orchard-localize of a LaserScan bag without /tf_static whose laser frame is not base_link
(hokuyo_scan_demo.bag, frame 'laser', localised in the map orchard-map built of it): the line
said "provide /tf_static or a URDF", which a user cannot add to a recorded bag, and not the
config key that places the laser (T_base_laser: --T-base-lidar is the 3D LiDAR's). It names the
key now, and the key so set localises the bag."""

import json

import numpy as np
import yaml
from typer.testing import CliRunner

from datasets.bag_writer import BagWriter
from datasets.map_io import save_map
from datasets.records import LaserScan2D, Trajectory, WheelOdometry
from datasets.trajectory_io import write_tum
from slam.cli import localize_app
from slam.localize_outputs import se2_matrices
from tests.test_localize_cli import T0_NS, ray_cast, room_grid

runner = CliRunner()


def _bag_without_tf_static(tmp_path):
    """A 4 s drive through the room, 5 Hz scans in frame 'laser' 0.2 m ahead of base_link, no /tf_static."""
    grid = room_grid()
    save_map(grid, tmp_path / "map.yaml")
    t = np.arange(0.0, 4.0, 0.02)
    truth = np.column_stack([1.0 + 0.5 * t, np.full_like(t, 2.0), np.zeros_like(t)])
    stamps = T0_NS + np.round(t * 1e9).astype(np.int64)
    write_tum(tmp_path / "truth.tum", Trajectory(stamps, se2_matrices(truth), "map", "base_link"))
    angles = np.radians(np.arange(-180.0, 180.0, 1.0))
    with BagWriter(tmp_path / "bag", fmt="ros2") as bag:
        for k in range(len(t)):
            bag.write("/odom", WheelOdometry(int(stamps[k]), se2_matrices(truth[k] - truth[0])[0]))
            if k % 10 == 0:
                ranges = ray_cast(grid, truth[k] + [0.2, 0.0, 0.0], angles)
                bag.write("/scan", LaserScan2D(int(stamps[k]), float(angles[0]), float(np.radians(1.0)), ranges,
                                               0.1, 12.0, "laser"))
    return tmp_path / "bag", tmp_path / "map.yaml", tmp_path / "truth.tum"


def test_a_laser_without_a_mount_is_refused_naming_the_config_key(tmp_path):
    bag, map_yaml, _ = _bag_without_tf_static(tmp_path)
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                          "-o", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    assert result.output.strip() == (
        "orchard-localize: error: no extrinsic for the laser frame 'laser' relative to 'base_link': set "
        "T_base_laser: 'x,y,z,qx,qy,qz,qw' in a --config file, or provide /tf_static or a URDF (static frames: none)")


def test_the_config_key_named_places_the_laser(tmp_path):
    bag, map_yaml, truth = _bag_without_tf_static(tmp_path)
    (tmp_path / "laser.yaml").write_text(yaml.safe_dump({"T_base_laser": "0.2,0,0,0,0,0,1"}))
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                          "--config", str(tmp_path / "laser.yaml"), "--ground-truth", str(truth),
                                          "-o", str(tmp_path / "out"), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["extrinsics_scan"] == "config" and summary["matched"] == 20
    assert summary["position_rmse_all_m"] < 0.03


def test_the_lidar_mount_given_for_a_laser_is_refused_naming_the_laser_key(tmp_path):
    # Before, --T-base-lidar was silently not the laser's: with the laser's mount on /tf_static or in
    # T_base_laser the run went on without it (here: refused for the missing laser mount instead).
    bag, map_yaml, _ = _bag_without_tf_static(tmp_path)
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                          "--T-base-lidar", "0.2,0,0,0,0,0,1", "-o", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    assert result.output.strip() == (
        "orchard-localize: error: T_base_lidar (--T-base-lidar) mounts a PointCloud2 LiDAR, and /scan is a LaserScan: "
        "set the laser's mount as T_base_laser: 'x,y,z,qx,qy,qz,qw' in a --config file")


def test_the_lidar_mount_given_for_a_carmen_log_is_refused(tmp_path):
    # Before, a CARMEN log's laser took the log's own offset and --T-base-lidar went unused without a word.
    import pytest

    from slam.config import LocalizeConfig
    from slam.errors import SlamError
    from slam.localize_inputs import open_recording

    log = tmp_path / "run.clf"
    log.write_text("FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 1.0 host 1.0\n")
    with pytest.raises(SlamError, match=r"^T_base_lidar \(--T-base-lidar\) mounts a PointCloud2 LiDAR: .*run\.clf is a "
                                        r"CARMEN log, whose laser is mounted by the log's own laser offset$"):
        open_recording(log, config=LocalizeConfig(T_base_lidar="0.2,0,0,0,0,0,1"))
