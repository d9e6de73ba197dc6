"""Ctrl-C at any time gives one line and exit status 130, never a traceback: while a command is
still importing (`datasets/cli_start.py`) and once its body runs (`cli_common.guarded`)."""

import signal
import subprocess
import sys

import pytest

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

# Ctrl-C inside a numba function or an extension's import comes back as another exception
WRAPPED = """
import sys
sys.argv[0] = "/usr/local/bin/orchard-test"
import typer
from datasets.cli_common import guarded

app = typer.Typer()

@app.command()
@guarded("orchard-test")
def body():
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as exc:
        raise {wrapper}("returned a result with an exception set") from exc

app()
"""

ELSEWHERE = """
import signal, sys
from datasets.cli_start import quiet_interrupt_while_starting
quiet_interrupt_while_starting()
print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)
"""


def _interruptible() -> None:
    # A job started in the background of a non-interactive shell inherits SIGINT ignored, and
    # Python then leaves it so: the command would run as it was told, not as a terminal starts it.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=60,
                          preexec_fn=_interruptible)


def test_ctrl_c_while_a_command_starts_is_one_line_and_status_130():
    done = run(STARTING)
    assert (done.returncode, done.stderr) == (130, "orchard-test: interrupted\n")


def test_sigterm_while_a_command_starts_is_one_line_and_status_130():
    done = run(STARTING.replace("signal.SIGINT", "signal.SIGTERM"))  # before: killed without a word (-15)
    assert (done.returncode, done.stderr) == (130, "orchard-test: interrupted\n")


def test_sigterm_once_the_command_runs_ends_it_at_once_but_a_live_nodes_start_up_says_so():
    sigterm = RUNNING.replace("signal.SIGINT)\n    time", "signal.SIGTERM)\n    time").replace(
        "def body():", "def body(live: bool = typer.Option(False, '--live')):")
    done = run(sigterm)
    assert (done.returncode, done.stderr) == (-15, "")   # the default: it and its workers end at once
    done = run(sigterm, "--live")                        # until the node's own handler takes over
    assert (done.returncode, done.stderr) == (130, "orchard-test: interrupted\n")


def test_ctrl_c_once_the_command_runs_is_its_own_interrupted_line_and_status_130():
    done = run(RUNNING)
    assert (done.returncode, done.stderr) == (130, "orchard-test: interrupted\n")


@pytest.mark.parametrize("wrapper", ["SystemError", "ImportError"])
def test_ctrl_c_that_comes_back_as_another_exception_is_still_interrupted_and_status_130(wrapper):
    done = run(WRAPPED.format(wrapper=wrapper))
    assert (done.returncode, done.stderr) == (130, "orchard-test: interrupted\n")


def test_an_error_not_caused_by_ctrl_c_is_still_an_internal_error():
    done = run(WRAPPED.format(wrapper="SystemError").replace("KeyboardInterrupt", "ValueError"))
    assert done.returncode == 1
    assert done.stderr == ("orchard-test: error: internal error (SystemError: returned a result with an exception "
                           "set); rerun with ORCHARD_DEBUG=1 for details\n")


def test_a_program_that_imports_a_command_module_keeps_its_own_ctrl_c():
    done = run(ELSEWHERE)
    assert done.returncode == 0 and done.stdout == "True\n"
