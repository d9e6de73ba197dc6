"""orchard-sim's start pose settings are used or refused, never ignored. The robot starts on its
path facing along it unless `trajectory.start_xy` is given; the excitation drive (calibration
scenario) always starts beside its hill. Before, `start_yaw_rad: 0.6` without `start_xy` gave a
bag whose robot started at yaw 0 (world.yaml `start: yaw_rad: 0.0`), and `start_xy` on the
calibration scenario was dropped the same way, both exit 0."""

import yaml
from typer.testing import CliRunner

from datasets.cli import sim_app

runner = CliRunner()


def simulate(tmp_path, settings: str, *args):
    (tmp_path / "sim.yaml").write_text(settings)
    return runner.invoke(sim_app, ["--config", str(tmp_path / "sim.yaml"), "--duration", "0.3",
                                   "-o", str(tmp_path / "out"), *args])


def test_a_start_yaw_without_a_start_position_is_refused_in_one_line(tmp_path):
    result = simulate(tmp_path, "trajectory: {start_yaw_rad: 0.6}\n")
    assert result.exit_code == 1
    assert result.output.strip() == ("orchard-sim: error: trajectory: start_yaw_rad 0.6 needs start_xy: without "
                                     "it the robot starts on its path, facing along it")
    assert not (tmp_path / "out").exists()


def test_a_start_on_the_calibration_drive_is_refused_in_one_line(tmp_path):
    result = simulate(tmp_path, "trajectory: {start_xy: [1.0, 2.0]}\n", "--scenario", "calibration")
    assert result.exit_code == 1
    assert result.output.strip() == (
        "orchard-sim: error: trajectory: start_xy and start_yaw_rad are not used by the excitation drive "
        "(calibration scenario), which starts beside its hill: leave them out")
    assert not (tmp_path / "out").exists()


def test_a_start_pose_with_its_position_is_where_the_robot_starts(tmp_path):
    result = simulate(tmp_path, "trajectory: {start_xy: [-3.0, -1.0], start_yaw_rad: 0.6}\n")
    assert result.exit_code == 0, result.output
    start = yaml.safe_load((tmp_path / "out" / "world.yaml").read_text())["start"]
    assert start == {"xy_m": [-3.0, -1.0], "yaw_rad": 0.6}
