"""orchard-sim --config FILE: the file's scenario, seed and bag format hold unless a flag is given.
Before, the flags' defaults (orchard-rows, --seed 0, --format ros2) replaced them silently: a file
with `scenario: waypoints, seed: 9, bag_format: ros1` gave a seed-0 ROS 2 bag of the orchard-rows
lawnmower drive, labelled 'waypoints'."""

import yaml
from typer.testing import CliRunner

from datasets.cli import sim_app
from datasets.sim import scenario_config

runner = CliRunner()


def dumped(args) -> dict:
    result = runner.invoke(sim_app, [*args, "--dump-config"])
    assert result.exit_code == 0, result.output
    return yaml.safe_load(result.stdout)


def test_the_config_files_scenario_seed_and_format_hold_without_flags(tmp_path):
    path = tmp_path / "wp9.yaml"
    path.write_text("scenario: waypoints\nseed: 9\nbag_format: ros1\nlidar:\n  rate_hz: 20.0\n")
    cfg = dumped(["--config", str(path)])
    assert (cfg["scenario"], cfg["seed"], cfg["bag_format"]) == ("waypoints", 9, "ros1")
    assert cfg["trajectory"]["kind"] == "waypoints" and cfg["lidar"]["rate_hz"] == 20.0


def test_flags_win_over_the_config_file(tmp_path):
    path = tmp_path / "wp9.yaml"
    path.write_text("scenario: waypoints\nseed: 9\nbag_format: ros1\n")
    cfg = dumped(["--config", str(path), "--scenario", "calibration", "--seed", "3", "--format", "ros2"])
    assert (cfg["scenario"], cfg["seed"], cfg["bag_format"]) == ("calibration", 3, "ros2")
    assert cfg["trajectory"]["kind"] == "excitation"


def test_without_file_or_flags_the_defaults_are_orchard_rows_seed_0_ros2():
    cfg = scenario_config()
    assert (cfg.scenario, cfg.seed, cfg.bag_format, cfg.trajectory.kind) == ("orchard-rows", 0, "ros2", "lawnmower")
