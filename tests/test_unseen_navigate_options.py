"""orchard-navigate options given where they do nothing or mean nothing: a live-only option with
--sim (`--wait-for-pose 5`, `--scan-source points`, `--connect ...`) was ignored without a word, and
`--live --wait-for-pose -1` was refused as 'settle_s must be >= 0 and wait_for_pose_s positive',
which names settings the user never gave. Now each is one line naming the option."""

import pytest
from typer.testing import CliRunner

from navigation.cli import navigate_app

runner = CliRunner()


def navigate(tmp_path, *options):
    # the checks come before the map is read: a missing map shows that nothing else ran
    return runner.invoke(navigate_app, ["--map", str(tmp_path / "map.yaml"), "--waypoints", str(tmp_path / "wp.yaml"),
                                        "-o", str(tmp_path / "nav"), *options])


@pytest.mark.parametrize("options, option", [
    (("--wait-for-pose", "5"), "--wait-for-pose"),
    (("--scan-source", "points"), "--scan-source"),
    (("--connect", "tcp/127.0.0.1:7450"), "--connect"),
    (("--namespace", "robot1"), "--namespace"),
])
def test_a_live_only_option_with_sim_is_refused_by_name(tmp_path, options, option):
    result = navigate(tmp_path, "--sim", *options)
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-navigate: error: {option} is an option of --live (a robot over Zenoh); --sim takes none"


@pytest.mark.parametrize("seconds", ["-1", "0", "nan"])
def test_a_wait_for_pose_that_is_not_a_positive_time_is_named(tmp_path, seconds):
    result = navigate(tmp_path, "--live", "--wait-for-pose", seconds)
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-navigate: error: --wait-for-pose must be a positive number of seconds, got {float(seconds):g}"


def test_sim_without_live_options_gets_to_the_map(tmp_path):
    result = navigate(tmp_path, "--sim")
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-navigate: error: map file not found: {tmp_path / 'map.yaml'}"
