"""orchard-sim --duration that is too short or infinite. Before, 0.03 s and 1e-9 s ended in
'internal error (ValueError: The number of derivatives at boundaries does not match ...)' from the
motion's quintic spline (too few of the drive's 100 Hz states), and inf drove on for ever. The
settings refuse both up front, naming the setting (inf and nan by the rule every float setting
follows); 0.1 s (one sweep) still runs."""

import json

import pytest
from typer.testing import CliRunner

from datasets.cli import sim_app

runner = CliRunner()


@pytest.mark.parametrize("duration", ["1e-9", "0.03", "inf", "nan", "0", "-3"])
def test_a_duration_too_short_or_infinite_is_one_line_naming_it(tmp_path, duration):
    result = runner.invoke(sim_app, ["--duration", duration, "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    shown = {"1e-9": "1e-09", "-3": "-3.0", "0": "0.0"}.get(duration, duration)
    if duration in ("inf", "nan"):  # every float setting's rule (datasets.config), before SimConfig's own range
        expected = f"orchard-sim: error: setting 'duration_s' must be a finite number, got {shown}"
    else:
        expected = f"orchard-sim: error: SimConfig: duration_s must be finite and at least 0.1 s, got {shown}"
    assert result.output.strip() == expected
    assert not (tmp_path / "run").exists()


def test_the_shortest_duration_gives_one_sweep(tmp_path):
    result = runner.invoke(sim_app, ["--duration", "0.1", "-o", str(tmp_path / "run")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["lidar_scans"] == 1
    assert summary["imu_samples"] == 20
