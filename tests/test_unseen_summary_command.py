"""Several commands into one -o folder: each replaced the summary.json (and config.yaml) of the one
before without a word, and a summary did not say which command wrote it. Now every command's
summary.json (and its --json) carries "command" first, and a command that replaces another
command's summary says so in one warning line after a run that succeeded; a rerun of the same
command, an older summary that names no command and a failure say nothing more than before."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

SCRIPT = """
import os
from pathlib import Path
import typer
from datasets.cli_common import guarded, to_json, write_results, write_text_whole
from datasets.results_folder import results_dir

app = typer.Typer()

@app.command()
@guarded(os.environ["COMMAND_NAME"])
def body(out: Path, json_out: bool = False, pipeline: bool = False, fail: bool = False):
    folder = results_dir("orchard-test", out)
    summary = {"scans": 20, "ate_m": 0.0125}
    if pipeline:  # a pipeline writing its own summary, as slam.map_pipeline does
        write_text_whole(folder / "summary.json", to_json(summary) + "\\n")
    else:
        write_results(folder, summary, as_json=json_out)
    if fail:
        raise OSError(28, "No space left on device", str(folder / "config.yaml"))

app()
"""


def run(command, out, *flags):
    return subprocess.run([sys.executable, "-c", SCRIPT, str(out), *flags], capture_output=True, text=True,
                          timeout=60, env={**os.environ, "COMMAND_NAME": command})


def summary_of(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("flags", [(), ("--pipeline",)], ids=["write_results", "pipeline"])
def test_a_summary_names_the_command_that_wrote_it_first(tmp_path, flags):
    done = run("orchard-odometry", tmp_path, *flags)
    assert (done.returncode, done.stderr) == (0, "")
    assert list(summary_of(tmp_path).items()) == [("command", "orchard-odometry"), ("scans", 20), ("ate_m", 0.0125)]


def test_the_json_printed_is_the_summary_written(tmp_path):
    done = run("orchard-odometry", tmp_path, "--json-out")
    assert json.loads(done.stdout) == summary_of(tmp_path) == {"command": "orchard-odometry", "scans": 20, "ate_m": 0.0125}


@pytest.mark.parametrize("flags", [(), ("--pipeline",)], ids=["write_results", "pipeline"])
def test_replacing_another_commands_summary_is_said_in_one_line(tmp_path, flags):
    run("orchard-odometry", tmp_path)
    done = run("orchard-map", tmp_path, *flags)
    assert (done.returncode, done.stderr) == (
        0, f"orchard-map: warning: {tmp_path / 'summary.json'} was orchard-odometry's; replaced\n")
    assert summary_of(tmp_path)["command"] == "orchard-map"


def test_a_rerun_an_older_summary_and_a_failure_say_nothing_more(tmp_path):
    run("orchard-odometry", tmp_path)
    assert run("orchard-odometry", tmp_path).stderr == ""
    (tmp_path / "summary.json").write_text('{"scans": 3}\n')  # written before summaries named their command
    assert run("orchard-map", tmp_path).stderr == ""
    failed = run("orchard-localize", tmp_path, "--fail")  # replaced orchard-map's, then failed: its one line
    assert (failed.returncode, failed.stderr) == (
        1, f"orchard-localize: error: No space left on device: {tmp_path / 'config.yaml'}\n")


def test_a_library_caller_writes_the_summary_it_was_given(tmp_path):
    from datasets.cli_common import to_json, write_text_whole

    write_text_whole(tmp_path / "summary.json", to_json({"scans": 20}) + "\n")
    assert summary_of(tmp_path) == {"scans": 20}


# The commands themselves: orchard-info's report into the folder of an orchard-sim run.
def test_orchard_info_into_a_simulated_runs_folder_names_the_summary_it_replaced(tmp_path):
    exe = Path(sys.executable).parent
    out = tmp_path / "run"
    sim = subprocess.run([str(exe / "orchard-sim"), "--scenario", "orchard-rows", "--duration", "1", "--seed", "0",
                          "-o", str(out), "--json"], capture_output=True, text=True, timeout=300)
    assert sim.returncode == 0, sim.stderr
    assert json.loads(sim.stdout)["command"] == summary_of(out)["command"] == "orchard-sim"
    past = time.time() - 3600  # the simulated run's files an hour old, as a later session finds them
    for path in out.iterdir():
        os.utime(path, (past, past))
    info = subprocess.run([str(exe / "orchard-info"), str(out / "bag"), "-o", str(out), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert info.returncode == 0, info.stderr
    lines = info.stderr.splitlines()
    assert lines[0] == f"orchard-info: warning: {out / 'summary.json'} was orchard-sim's; replaced"
    assert lines[1].startswith(f"orchard-info: warning: {out} also holds ") and len(lines) == 2
    assert summary_of(out)["command"] == "orchard-info" and summary_of(out)["format"] == "ROS 2 bag (sqlite3)"
