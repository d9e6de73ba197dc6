"""While a command is still starting: Ctrl-C ends it as quietly as once it runs, and the garbage
collector waits.

Python's own SIGINT handler raises KeyboardInterrupt wherever the interpreter is: during the
imports of a command (half a second on a loaded machine) that is a traceback. Until the command's
body runs (`cli_common.guarded` puts Python's handler back), SIGINT prints one line and exits 130,
and so does SIGTERM, which would otherwise end the process without a word (status -15); in a live
node (`--live`) until the node's own handler takes over.

The cyclic collector's passes over the heap that the imports build (numpy, scipy, numba and its
kernels, GTSAM, rosbags) cost an odometry run 0.14 s CPU before its first scan, and find about
2000 objects to free; `collector_off_while_starting` holds it until `started`.

Only in a console script of this project: a program that imports a command module keeps its own.
"""

from __future__ import annotations

import gc
import os
import signal
import sys

_collector_held = False


def _interrupted(signum, frame) -> None:
    sys.stderr.write(f"{os.path.basename(sys.argv[0])}: interrupted\n")
    raise SystemExit(130)


def console_script() -> bool:
    """Whether this process is one of the project's commands (orchard-*)."""
    return os.path.basename(sys.argv[0]).startswith("orchard-")


def quiet_interrupt_while_starting() -> None:
    """Ctrl-C, and SIGTERM (a supervisor stopping a node that is still starting), as one line."""
    if not console_script():
        return
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupted)
    if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _interrupted)


def collector_off_while_starting() -> None:
    """No cyclic garbage collection until `started`."""
    global _collector_held
    if console_script() and gc.isenabled():
        gc.disable()
        _collector_held = True


def started() -> None:
    """Start-up is over: what is alive now is frozen out of the collector's passes (never walked
    again; the few cycles among it stay until exit) and the collector runs as usual."""
    global _collector_held
    if _collector_held:
        _collector_held = False
        gc.freeze()
        gc.enable()


def running() -> None:
    """The body runs: Ctrl-C is a KeyboardInterrupt again, which the command handles."""
    if signal.getsignal(signal.SIGINT) is _interrupted:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    # SIGTERM ends a command at once again (its worker processes too), but for a live node that is
    # still starting: as on Ctrl-C, one line and 130 until its own handler takes over
    # (datasets.live_signals.stop_on_signals).
    if signal.getsignal(signal.SIGTERM) is _interrupted and "--live" not in sys.argv[1:]:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
