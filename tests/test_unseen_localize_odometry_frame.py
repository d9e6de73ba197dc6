"""orchard-localize --odometry FILE.tum whose '# frame:' line names a sensor (the simulator's
ground_truth_lidar_link.tum, a LiDAR odometry's own output): before, its poses were taken as
base_link's without a word, so every scan was placed off by the sensor's mount and map -> odom
carried it. The ground truth was already refused so; now the odometry file is too."""

from typer.testing import CliRunner

from datasets.trajectory_io import read_tum, write_tum
from datasets.records import Trajectory
from slam.cli import localize_app
from tests.test_localize_cli import room_run

runner = CliRunner()


def test_odometry_of_a_sensor_frame_is_refused_by_its_frame_line(tmp_path):
    bag, map_yaml, truth = room_run(tmp_path / "room", duration_s=2.0)
    base = read_tum(truth)
    laser = tmp_path / "laser.tum"
    write_tum(laser, Trajectory(base.stamps_ns, base.poses, "odom", "laser"))
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                          "--odometry", str(laser), "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-localize: error: --odometry {laser} describes 'laser' (its '# frame:' line), not base_link: "
        "give base_link's poses")


def test_odometry_of_base_link_is_used(tmp_path):
    bag, map_yaml, truth = room_run(tmp_path / "room", duration_s=2.0)
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                          "--odometry", str(truth), "-o", str(tmp_path / "run"), "--json"])
    assert result.exit_code == 0, result.output
    assert f"TUM {truth}" in result.output
