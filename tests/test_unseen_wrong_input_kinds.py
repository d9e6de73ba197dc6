"""A CARMEN log or a bag folder given to a command that reads neither says what it is and which
commands read it, instead of 'not a bag (expected ...)', "unknown record 'PARAM'" or 'no such
pose-graph file' for a folder that is there."""

from typer.testing import CliRunner

runner = CliRunner()
LOG = "# CARMEN log\nPARAM robot_frontlaser_offset 0.0 nohost 0\nODOM 0 0 0 0 0 0 0.1 nohost 0.1\n"


def test_orchard_odometry_names_a_carmen_log_and_the_commands_that_read_it(tmp_path):
    from slam.cli import odometry_app

    (tmp_path / "run.clf").write_text(LOG)
    result = runner.invoke(odometry_app, [str(tmp_path / "run.clf"), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip() == (f"orchard-odometry: error: {tmp_path / 'run.clf'}: not a bag but, by its name, a "
                                     "CARMEN log: orchard-map (alone), orchard-localize, orchard-info and orchard-replay "
                                     "read it")


def test_orchard_posegraph_names_a_carmen_log_and_a_folder(tmp_path):
    from slam.cli import posegraph_app

    (tmp_path / "run.log").write_text(LOG)
    (tmp_path / "bag").mkdir()
    lines = []
    for source in (tmp_path / "run.log", tmp_path / "bag"):
        result = runner.invoke(posegraph_app, [str(source), "-o", str(tmp_path / "out")])
        assert result.exit_code == 1
        lines.append(result.output.strip())
    assert lines == [f"orchard-posegraph: error: {tmp_path / 'run.log'}:2: PARAM: a CARMEN log, not a pose graph: "
                     "orchard-map maps it",
                     f"orchard-posegraph: error: {tmp_path / 'bag'}: a folder, not a pose-graph file (g2o or TORO text)"]
