"""Ctrl-C while a command is still starting ends it as quietly as once it runs.

Python's own SIGINT handler raises KeyboardInterrupt wherever the interpreter is: during the
imports of a command (half a second on a loaded machine) that is a traceback. Until the command's
body runs (`cli_common.guarded` puts Python's handler back), SIGINT prints one line and exits 130.
Only in a console script of this project: a program that imports a command module keeps its own.
"""

from __future__ import annotations

import os
import signal
import sys


def _interrupted(signum, frame) -> None:
    sys.stderr.write(f"{os.path.basename(sys.argv[0])}: interrupted\n")
    raise SystemExit(130)


def quiet_interrupt_while_starting() -> None:
    if os.path.basename(sys.argv[0]).startswith("orchard-") and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupted)


def running() -> None:
    """The body runs: Ctrl-C is a KeyboardInterrupt again, which the command handles."""
    if signal.getsignal(signal.SIGINT) is _interrupted:
        signal.signal(signal.SIGINT, signal.default_int_handler)
