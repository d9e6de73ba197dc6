"""Live options given to a run that opens no connection. Before: `orchard-localize BAG --map M --connect
tcp/...` (or --listen, --namespace, --key-style, --domain-id, --zenoh-config) localised the bag and
ignored them without a word, as did `orchard-sim --sensor scan` and `orchard-sim --connect ...` (a bag of
every sensor written, nothing published); `orchard-sim --live --format ros1` ran live and ignored the
format. Now each is one line naming the options, exit 1, before any work (no -o folder is made)."""

import pytest
from typer.testing import CliRunner

from datasets.cli import sim_app
from slam.cli import localize_app

runner = CliRunner()
LOCALIZE = "without it orchard-localize reads SOURCE and opens no connection"
SIM = "without it orchard-sim writes a bag of every sensor and opens no connection"


@pytest.mark.parametrize("options, line", [
    (("--connect", "tcp/127.0.0.1:7450"), f"--connect goes with --live only: {LOCALIZE}"),
    (("--listen", "tcp/127.0.0.1:7450", "--namespace", "robot1"), f"--listen, --namespace go with --live only: {LOCALIZE}"),
    (("--key-style", "rmw_zenoh"), f"--key-style goes with --live only: {LOCALIZE}"),
    (("--domain-id", "3"), f"--domain-id goes with --live only: {LOCALIZE}"),
])
def test_localize_without_live_refuses_the_live_options(tmp_path, options, line):
    # the check comes before the map is read: a missing map shows that nothing else ran
    result = runner.invoke(localize_app, [str(tmp_path / "bag"), "--map", str(tmp_path / "map.yaml"),
                                          "-o", str(tmp_path / "out"), *options])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-localize: error: {line}"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("options, line", [
    (("--sensor", "scan"), f"--sensor goes with --live only: {SIM}"),
    (("--connect", "tcp/127.0.0.1:7450"), f"--connect goes with --live only: {SIM}"),
    (("--sensor", "points", "--domain-id", "3"), f"--domain-id, --sensor go with --live only: {SIM}"),
    (("--live", "--format", "ros1"), "--live publishes over Zenoh and writes no bag: it takes no --format (ros1)"),
])
def test_sim_refuses_options_of_the_other_mode(tmp_path, options, line):
    result = runner.invoke(sim_app, ["--duration", "1", "-o", str(tmp_path / "out"), *options])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-sim: error: {line}"
    assert not (tmp_path / "out").exists()


def test_localize_without_live_options_gets_to_the_map(tmp_path):
    result = runner.invoke(localize_app, [str(tmp_path / "bag"), "--map", str(tmp_path / "map.yaml"), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-localize: error: map file not found: {tmp_path / 'map.yaml'}"
