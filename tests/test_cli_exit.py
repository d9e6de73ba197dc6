"""The console scripts end without the interpreter's teardown (datasets.cli_common.run_and_exit):
what the command printed and wrote is all there, and the exit status is the command's."""

from __future__ import annotations

import subprocess
import sys

COMMAND = """
import sys
import typer
from datasets.cli_common import fail, guarded, make_app, run_and_exit

app = make_app("test")

@app.command()
@guarded("orchard-test")
def main(outcome: str, path: str) -> None:
    with open(path, "w") as f:
        f.write("written")
    sys.stdout.write("x" * 100_000)  # more than one buffer, no newline: flushed before the exit
    if outcome == "error":
        fail("orchard-test", "bad input")
    if outcome == "message":
        sys.exit("orchard-test: stopped")

run_and_exit(app)
raise AssertionError("run_and_exit returned")
"""


def _run(outcome: str, tmp_path):
    path = tmp_path / "out.txt"
    done = subprocess.run([sys.executable, "-c", COMMAND, outcome, str(path)], capture_output=True, text=True, timeout=60)
    return done, path.read_text()


def test_a_command_that_succeeds_exits_zero_with_its_output_flushed(tmp_path):
    done, written = _run("ok", tmp_path)
    assert (done.returncode, done.stdout, done.stderr, written) == (0, "x" * 100_000, "", "written")


def test_a_command_that_fails_keeps_its_one_line_and_status_one(tmp_path):
    done, written = _run("error", tmp_path)
    assert (done.returncode, done.stderr, written) == (1, "orchard-test: error: bad input\n", "written")
    assert done.stdout == "x" * 100_000


def test_an_exit_with_a_message_prints_it_and_exits_one(tmp_path):
    done, _ = _run("message", tmp_path)
    assert (done.returncode, done.stderr) == (1, "orchard-test: stopped\n")
