"""orchard-sim with a negative seed: numpy's seed sequence takes only non-negative integers, so
`--seed -1` (or `seed: -1` in a --config file) ran into the ray-casting process and ended in its
traceback and 'internal error (ValueError: expected non-negative integer)'. The settings refuse it
up front, naming the setting."""

import pytest
from typer.testing import CliRunner

from datasets.cli import sim_app
from datasets.errors import ConfigError
from datasets.sim import scenario_config

runner = CliRunner()


def test_a_negative_seed_flag_is_one_line_naming_the_seed(tmp_path):
    result = runner.invoke(sim_app, ["--seed", "-1", "--duration", "1", "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip() == "orchard-sim: error: SimConfig: seed must be a non-negative integer, got -1"
    assert not (tmp_path / "run").exists()


def test_a_negative_seed_in_the_config_file_is_refused(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("seed: -2\n")
    with pytest.raises(ConfigError, match=r"seed must be a non-negative integer, got -2"):
        scenario_config(config_path=path)


def test_seed_zero_still_runs_its_default():
    assert scenario_config(seed=0).seed == 0
