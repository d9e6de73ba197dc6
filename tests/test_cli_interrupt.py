"""Ctrl-C at any time gives one line and exit status 130, never a traceback: while a command is
still importing (`datasets/cli_start.py`) and once its body runs (`cli_common.guarded`)."""

import subprocess
import sys

STARTING = """
import os, signal, sys, time
sys.argv[0] = "/usr/local/bin/orchard-test"
from datasets.cli_start import quiet_interrupt_while_starting
quiet_interrupt_while_starting()
os.kill(os.getpid(), signal.SIGINT)  # as if it came during the imports that follow
time.sleep(10)
"""

RUNNING = """
import os, signal, sys, time
sys.argv[0] = "/usr/local/bin/orchard-test"
from datasets.cli_start import quiet_interrupt_while_starting
quiet_interrupt_while_starting()
import typer
from datasets.cli_common import guarded

app = typer.Typer()

@app.command()
@guarded("orchard-test")
def body():
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(10)

app()
"""

ELSEWHERE = """
import signal, sys
from datasets.cli_start import quiet_interrupt_while_starting
quiet_interrupt_while_starting()
print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)
"""


def run(script: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)


def test_ctrl_c_while_a_command_starts_is_one_line_and_status_130():
    done = run(STARTING)
    assert (done.returncode, done.stderr) == (130, "orchard-test: interrupted\n")


def test_ctrl_c_once_the_command_runs_is_its_own_interrupted_line_and_status_130():
    done = run(RUNNING)
    assert (done.returncode, done.stderr) == (130, "orchard-test: interrupted\n")


def test_a_program_that_imports_a_command_module_keeps_its_own_ctrl_c():
    done = run(ELSEWHERE)
    assert done.returncode == 0 and done.stdout == "True\n"
