"""--config naming an empty file (a failed dump, a wrong file) is refused in one line naming the file, by
every command alike. Before, orchard-sim --config EMPTY.yaml ran the default world without a word (and
every other command ran its defaults): yaml reads an empty file as None, which was taken for no settings."""

import pytest
from typer.testing import CliRunner

from datasets.cli import sim_app
from slam.cli import localize_app, odometry_app

runner = CliRunner()


@pytest.mark.parametrize("text", ["", "\n  \n", "# lidar:\n#   rate_hz: 20\n"])
@pytest.mark.parametrize("command, app", [("orchard-sim", sim_app), ("orchard-localize", localize_app),
                                          ("orchard-odometry", odometry_app)])
def test_a_config_file_without_settings_is_refused_naming_it(tmp_path, text, command, app):
    path = tmp_path / "world.yaml"
    path.write_text(text)
    result = runner.invoke(app, ["--config", str(path), "--dump-config"])
    assert result.exit_code == 1
    assert result.stderr.strip() == (f"{command}: error: config file {path} holds no settings "
                                     "(it is empty or all comments): leave --config out to run the defaults")


def test_a_config_file_of_a_list_is_refused_naming_it(tmp_path):
    path = tmp_path / "world.yaml"
    path.write_text("- seed: 3\n")
    result = runner.invoke(sim_app, ["--config", str(path), "--dump-config"])
    assert result.exit_code == 1
    assert result.stderr.strip() == f"orchard-sim: error: config file {path} must hold a mapping of settings"
