"""A run into an -o folder that already holds results: each command replaces the files it writes and
left the rest without a word. orchard-map of one 20 s bag into the folder of a two-bag run kept
loop_closures.csv, session0/, session1/, trajectory_odometry.tum and trajectory_session0/1.tum of
that run beside its own trajectory.tum, where they pass for this run's. Now the command names them
on stderr after a run that succeeded; a refusal, a failure and a rerun of the same command say
nothing more than before."""

import os
import subprocess
import sys
import time

SCRIPT = """
import sys
from pathlib import Path
import typer
from datasets.cli_common import guarded
from datasets.results_folder import results_dir

app = typer.Typer()

@app.command()
@guarded("orchard-test")
def body(out: Path, names: str, refuse: bool = False, fail: bool = False):
    folder = results_dir("orchard-test", out)
    if refuse:
        raise typer.Exit(1)
    for name in names.split(","):
        (folder / name).write_text("new")
    if fail:
        raise OSError(28, "No space left on device", str(folder / "summary.json"))

app()
"""


def run(out, names, *flags):
    return subprocess.run([sys.executable, "-c", SCRIPT, str(out), names, *flags], capture_output=True, text=True,
                          timeout=60)


def earlier(out, *names):
    out.mkdir(exist_ok=True)
    past = time.time() - 3600
    for name in names:
        (out / name).mkdir() if "." not in name else (out / name).write_text("old")
        os.utime(out / name, (past, past))


def test_files_an_earlier_run_left_are_named(tmp_path):
    earlier(tmp_path, "trajectory.tum", "loop_closures.csv", "session0", "trajectory_session0.tum")
    done = run(tmp_path, "trajectory.tum,summary.json")
    assert done.returncode == 0
    assert done.stderr == (f"orchard-test: warning: {tmp_path} also holds 3 files this run did not write (an earlier "
                           "run's?): loop_closures.csv, session0, trajectory_session0.tum\n")
    assert (tmp_path / "trajectory.tum").read_text() == "new" and (tmp_path / "loop_closures.csv").read_text() == "old"


def test_more_than_five_are_named_five_and_dots(tmp_path):
    earlier(tmp_path, *[f"trajectory_session{i}.tum" for i in range(7)])
    done = run(tmp_path, "summary.json")
    assert done.stderr == (f"orchard-test: warning: {tmp_path} also holds 7 files this run did not write (an earlier "
                           "run's?): trajectory_session0.tum, trajectory_session1.tum, trajectory_session2.tum, "
                           "trajectory_session3.tum, trajectory_session4.tum, ...\n")


def test_a_rerun_of_the_same_files_or_a_refusal_says_nothing(tmp_path):
    earlier(tmp_path, "trajectory.tum", "summary.json")
    assert run(tmp_path, "trajectory.tum,summary.json").stderr == ""
    earlier(tmp_path, "loop_closures.csv")
    refused = run(tmp_path, "trajectory.tum", "--refuse")
    assert (refused.returncode, refused.stderr) == (1, "")


def test_a_run_that_fails_after_writing_is_its_one_error_line(tmp_path):
    earlier(tmp_path, "summary.json")
    done = run(tmp_path, "trajectory.tum", "--fail")
    assert (done.returncode, done.stderr) == (
        1, f"orchard-test: error: No space left on device: {tmp_path / 'summary.json'}\n")


def test_a_new_folder_says_nothing(tmp_path):
    done = run(tmp_path / "run", "trajectory.tum")
    assert (done.returncode, done.stderr) == (0, "")
