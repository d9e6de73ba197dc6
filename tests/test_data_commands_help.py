"""The --help of orchard-info and orchard-replay names what they read and write: orchard-info reads
EuRoC sequence folders and writes summary.json only where -o is given (before, its help promised a
default results folder it never made); orchard-replay publishes CARMEN logs too."""

import re

from typer.testing import CliRunner

from datasets.cli import info_app, replay_app


def help_text(app) -> str:
    result = CliRunner().invoke(app, ["--help"], terminal_width=200)
    assert result.exit_code == 0, result.output
    return re.sub(r"[\s│]+", " ", result.output)  # one line, without the panel's borders


def test_orchard_infos_help_names_euroc_and_no_default_results_folder():
    text = help_text(info_app)
    assert "or EuRoC sequence folder." in text
    assert "Folder to write summary.json to (default: none, the report is printed)." in text
    assert "results/<command>-<timestamp>/" not in text


def test_orchard_replays_help_names_carmen_logs():
    assert "ROS 1 .bag, ROS 2 bag folder, .db3, .mcap or CARMEN log." in help_text(replay_app)

