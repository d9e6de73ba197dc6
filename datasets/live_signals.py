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
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield stop
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
