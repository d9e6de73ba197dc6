"""SIGINT/SIGTERM as a stop event, so that a live process ends its loop and writes its results."""

from __future__ import annotations

import os
import select
import signal
import threading
from contextlib import contextmanager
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
    interrupts at once. Any other event (set by code) is looked at only once the loop runs."""
    if not isinstance(stop, SignalSafeEvent):
        yield
        return
    if stop.by_signal:
        raise KeyboardInterrupt
    stop.starting += 1
    try:
        yield
    finally:
        stop.starting -= 1
