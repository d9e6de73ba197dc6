"""A command refused before it wrote anything, run without -o. Before, it had already made
results/<command>-<timestamp>/ and pointed results/latest at it: the refusal left an empty folder
and `latest` no longer led to the last results (orchard-odometry on a bag with two LiDAR topics
after a good run). Now a run that wrote nothing removes the folder it made and leaves `latest` as
it was; a run that wrote its files points `latest` at them as before."""

import os

from typer.testing import CliRunner

from slam.cli import posegraph_app

runner = CliRunner()
GRAPH = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
REFUSAL = "{path}:3: edge names vertex 7, which has no vertex line"  # the bad graph's edge to vertex 7


def test_a_refused_run_keeps_latest_on_the_last_results(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "g.g2o").write_text(GRAPH)
    (tmp_path / "bad.g2o").write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n")
    assert runner.invoke(posegraph_app, ["g.g2o"]).exit_code == 0
    good = os.readlink(tmp_path / "results" / "latest")
    assert (tmp_path / "results" / good / "optimized.g2o").is_file()
    result = runner.invoke(posegraph_app, ["bad.g2o"])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-posegraph: error: {REFUSAL.format(path='bad.g2o')}"
    assert os.readlink(tmp_path / "results" / "latest") == good
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == sorted([good, "latest"])


def test_a_refused_run_into_a_new_o_folder_leaves_none(tmp_path):
    (tmp_path / "bad.g2o").write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n")
    result = runner.invoke(posegraph_app, [str(tmp_path / "bad.g2o"), "-o", str(tmp_path / "new")])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-posegraph: error: {REFUSAL.format(path=tmp_path / 'bad.g2o')}"
    assert not (tmp_path / "new").exists()


def test_a_refused_run_into_an_existing_o_folder_keeps_it(tmp_path):
    (tmp_path / "bad.g2o").write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n")
    (tmp_path / "old").mkdir()
    result = runner.invoke(posegraph_app, [str(tmp_path / "bad.g2o"), "-o", str(tmp_path / "old")])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-posegraph: error: {REFUSAL.format(path=tmp_path / 'bad.g2o')}"
    assert (tmp_path / "old").is_dir() and list((tmp_path / "old").iterdir()) == []
