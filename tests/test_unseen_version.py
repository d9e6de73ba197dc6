"""`orchard-* --version` names the version that is installed: it said 0.1.0 after the release of
0.2.0 (pyproject.toml and the installed distribution)."""

import importlib.metadata
import tomllib
from pathlib import Path

from typer.testing import CliRunner

from datasets import __version__

runner = CliRunner()


def test_the_package_version_is_the_one_of_pyproject_and_the_installed_distribution():
    pyproject = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert __version__ == pyproject["project"]["version"] == importlib.metadata.version("orchard-slam")


def test_every_command_says_that_version():
    from calibration.cli import calibrate_app
    from datasets.cli import info_app, replay_app, sim_app
    from mapping.cli import clean_map_app
    from navigation.cli import navigate_app, plan_app
    from slam.cli import localize_app, map_app, odometry_app, posegraph_app

    for app in (calibrate_app, info_app, replay_app, sim_app, clean_map_app, navigate_app, plan_app, localize_app,
                map_app, odometry_app, posegraph_app):
        result = runner.invoke(app, ["--version"])
        assert (result.exit_code, result.stdout) == (0, f"orchard-slam {__version__}\n")
