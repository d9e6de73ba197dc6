"""`--dump-config` alone, as a new user first types it: every command with settings prints them
and exits 0 without its inputs (`orchard-map --dump-config > map.yaml`, as `orchard-sim
--dump-config > sim.yaml` in the README). Before, every command but orchard-sim and
orchard-calibrate stopped at the missing input with a usage error, exit 2
("Missing argument 'SOURCES...'", "Missing option '--map'")."""

import pytest
import yaml
from typer.testing import CliRunner

from calibration.cli import calibrate_app
from mapping.cli import clean_map_app
from navigation.cli import navigate_app, plan_app
from slam.cli import localize_app, map_app, odometry_app, posegraph_app

# each command's app, a setting its dump holds (key path), and the config it dumps
COMMANDS = {
    "orchard-odometry": (odometry_app, ("scan", "max_range_m"), "slam.config.OdometryConfig"),
    "orchard-map": (map_app, ("mapping", "grid", "resolution_m"), "slam.map_pipeline.MapPipelineConfig"),
    "orchard-localize": (localize_app, ("amcl", "max_particles"), "slam.config.LocalizeConfig"),
    "orchard-posegraph": (posegraph_app, ("initialisation",), "slam.posegraph.PoseGraphConfig"),
    "orchard-clean-map": (clean_map_app, ("speckle_max_cells",), "mapping.config.CleanupConfig"),
    "orchard-calibrate": (calibrate_app, ("increment_s",), "calibration.config.CalibrationConfig"),
    "orchard-plan": (plan_app, ("costmap", "inflation_radius_m"), "navigation.config.NavigationConfig"),
    "orchard-navigate": (navigate_app, ("costmap", "inflation_radius_m"), "navigation.config.NavigationConfig"),
}


def default_settings(dotted: str) -> dict:
    """The settings of config class `dotted` at its defaults, as YAML reads them back (lists, not tuples)."""
    import importlib
    import json

    from datasets.config import to_dict

    module, name = dotted.rsplit(".", 1)
    return json.loads(json.dumps(to_dict(getattr(importlib.import_module(module), name)())))


def setting(dumped: str, path: tuple):
    value = yaml.safe_load(dumped)
    for key in path:
        value = value[key]
    return value


@pytest.mark.parametrize("command", list(COMMANDS))
def test_dump_config_alone_prints_the_settings(command):
    app, _, config = COMMANDS[command]
    result = CliRunner().invoke(app, ["--dump-config"])
    assert result.exit_code == 0, result.output
    assert yaml.safe_load(result.stdout) == default_settings(config)  # every setting, at its default


@pytest.mark.parametrize("command", ["orchard-map", "orchard-plan"])
def test_dump_config_alone_shows_the_config_file_it_is_given(command, tmp_path):
    app, path, _ = COMMANDS[command]
    nested = {}
    leaf = nested
    for key in path[:-1]:
        leaf = leaf.setdefault(key, {})
    leaf[path[-1]] = 0.1
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(nested))
    result = CliRunner().invoke(app, ["--config", str(tmp_path / "cfg.yaml"), "--dump-config"])
    assert result.exit_code == 0, result.output
    assert setting(result.stdout, path) == 0.1


def test_without_dump_config_a_missing_input_is_still_asked_for():
    """The inputs are optional only for the dump: after one, the same app still needs them."""
    runner = CliRunner()
    assert runner.invoke(map_app, ["--dump-config"]).exit_code == 0
    result = runner.invoke(map_app, [])
    assert result.exit_code == 2 and "Missing argument" in result.output
    result = runner.invoke(plan_app, ["--start", "0,0", "--goal", "1,1"])
    assert result.exit_code == 2 and "Missing option '--map'" in result.output
