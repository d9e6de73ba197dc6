"""orchard-map says what its odometry found about the inputs, as orchard-odometry does (sweeps without
per-point time, dropped repeated messages, IMU gaps ...): before, the odometry's warnings were left
out of its summary and nothing was printed."""

import json

from typer.testing import CliRunner

from tests.conftest import copy_sim_bag

runner = CliRunner()


def test_orchard_map_prints_and_keeps_the_odometrys_warnings(tmp_path):
    from datasets.config import from_dict
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate
    from slam.cli import map_app

    simulate(from_dict(SimConfig, {"duration_s": 4.0, "seed": 2}), tmp_path / "sim")
    bag = copy_sim_bag(tmp_path / "sim" / "bag", tmp_path / "twice",
                       lambda topic, record: [(topic, record)] * (2 if topic == "/points" else 1))
    result = runner.invoke(map_app, [str(bag), "-o", str(tmp_path / "map")])
    assert result.exit_code == 0, result.output
    line = "40 messages on /points dropped: 40 with the previous one's header stamp, 0 stamped before it"
    assert f"orchard-map: warning: {line}" in result.output
    assert json.loads((tmp_path / "map" / "summary.json").read_text())["warnings"] == [line]


def test_orchard_map_of_several_sessions_prints_each_sessions_warnings(tmp_path):
    from datasets.config import from_dict
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate
    from slam.cli import map_app

    simulate(from_dict(SimConfig, {"duration_s": 4.0, "seed": 2}), tmp_path / "sim")
    twice = copy_sim_bag(tmp_path / "sim" / "bag", tmp_path / "twice",
                         lambda topic, record: [(topic, record)] * (2 if topic == "/points" else 1))
    result = runner.invoke(map_app, [str(tmp_path / "sim" / "bag"), str(twice), "-o", str(tmp_path / "map")])
    assert result.exit_code == 0, result.output
    line = "session 1 (twice): 40 messages on /points dropped: 40 with the previous one's header stamp, 0 stamped before it"
    assert f"orchard-map: warning: {line}" in result.output
    assert json.loads((tmp_path / "map" / "summary.json").read_text())["warnings"] == [line]
