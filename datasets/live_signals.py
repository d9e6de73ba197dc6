"""SIGINT/SIGTERM as a stop event, so that a live process ends its loop and writes its results."""

from __future__ import annotations

import _thread
import atexit
import os
import select
import signal
import sys
import threading
import time
from contextlib import contextmanager
from functools import partial
from typing import Iterator


class SignalSafeEvent:
    """`threading.Event`'s is_set / set / wait, safe to set from a signal handler.

    `threading.Event.set` takes the lock that `Event.wait` holds around its own checks: a signal
    handled in the main thread just then deadlocks it (about once in 10^4 stops of a loop that
    waits on the event). Here `set` only writes a byte to a pipe, and waiters wait on the pipe."""

    def __init__(self):
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._write_fd, False)
        self._flag = False
        self.starting = 0        # > 0 while a start-up runs that does not look at the event
        self.by_signal = False   # set by a signal (not by code)

    def is_set(self) -> bool:
        return self._flag

    def set(self) -> None:
        if not self._flag:
            self._flag = True
            os.write(self._write_fd, b"\0")  # never drained: every wait, now or later, returns at once

    def wait(self, timeout: float | None = None) -> bool:
        if not self._flag:
            poller = select.poll()  # not select(): a live process may hold more than 1024 descriptors
            poller.register(self._read_fd, select.POLLIN)
            poller.poll(None if timeout is None else max(timeout, 0.0) * 1e3)  # retried after a signal (PEP 475)
        return self._flag

    def __del__(self):
        for fd in (getattr(self, "_read_fd", None), getattr(self, "_write_fd", None)):
            if fd is not None:
                os.close(fd)


@contextmanager
def stop_on_signals(signals=(signal.SIGINT, signal.SIGTERM)) -> Iterator[SignalSafeEvent]:
    """An event set by the first of `signals`; a second one interrupts at once (KeyboardInterrupt).
    Outside the main thread (where handlers cannot be installed) the event is only set by code."""
    stop = SignalSafeEvent()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        interrupt = stop.is_set() or stop.starting > 0
        stop.by_signal = True
        stop.set()
        if interrupt:
            raise KeyboardInterrupt

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield stop
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


@contextmanager
def interrupt_while_starting(stop) -> Iterator[None]:
    """A start-up that does not look at `stop` (a warm-up, a scene build: seconds) is cut short by a
    signal of `stop_on_signals` (KeyboardInterrupt: the command exits 130 'interrupted' before it
    writes results), as a ROS node stops on Ctrl-C at any time. A signal already come when it starts
    interrupts at once. Any other event (set by code) is looked at only once the loop runs.

    The interrupt can land in a finaliser (a compiler's object freed mid warm-up), where Python
    prints it as ignored and the start-up runs on: it is then raised again, quietly, at once."""
    if not isinstance(stop, SignalSafeEvent):
        yield
        return
    if stop.by_signal:
        raise KeyboardInterrupt
    stop.starting += 1
    outer_hook = sys.unraisablehook
    sys.unraisablehook = partial(_interrupt_again, outer_hook, stop)
    try:
        yield
    except KeyboardInterrupt:
        _exit_at_once()
        raise
    except Exception as exc:
        if not stop.by_signal:
            raise
        # Broken by the interrupt on its way (numba's "no compiled object yet" after one landed in
        # its compiler's callback): an interrupt, not an internal error.
        _exit_at_once()
        raise KeyboardInterrupt from exc
    finally:
        stop.starting -= 1
        sys.unraisablehook = outer_hook
    if stop.by_signal:  # caught on its way by the start-up's own code: interrupted all the same
        _exit_at_once()
        raise KeyboardInterrupt


def _exit_at_once() -> None:
    """The command ends 'interrupted' (exit 130, its results folder settled) without the
    interpreter's teardown after it: the finalisers of what a start-up loaded (compiled kernels,
    the transport) take a second or more on a loaded machine, and nothing of them is needed."""
    from datasets.cli_start import console_script

    def exit_now():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)

    if console_script():  # a program (a test) that runs a node in its own process keeps its exit
        atexit.register(exit_now)  # the last registered runs first, before any other exit handler


def _interrupt_again(outer_hook, stop, unraisable) -> None:
    """An interrupt ignored in a finaliser is raised again in the main thread once it is out of it
    (from another thread: raised from here, it would be ignored as the hook's own)."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt):
        threading.Thread(target=_interrupt_if_starting, args=(stop,), daemon=True).start()
        return
    outer_hook(unraisable)


def _interrupt_if_starting(stop) -> None:
    time.sleep(0.01)  # the main thread out of the hook and the finaliser
    if stop.starting > 0:
        _thread.interrupt_main(signal.SIGINT)  # the stop_on_signals handler: raises while starting
