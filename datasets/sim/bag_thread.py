"""A bag writer in a thread of its own: the simulator hands over each chunk's records and goes on.

Message building, CDR serialisation and the storage writes (sqlite releases the GIL) leave the
simulator's path, so on two cores they overlap with generating the next chunk. The thread opens,
writes and closes the bag itself (sqlite connections belong to the thread that made them). Work
is done in the order it was handed over; a bounded queue keeps memory bounded when writing lags.
"""

from __future__ import annotations

import os
import queue
import threading
from pathlib import Path
from typing import Callable

_STOP = object()


class ThreadedBagWriter:
    """Context manager around `open_writer()` (a callable returning an opened BagWriter).

    `write_batch([(topic, record), ...])` and `call(fn)` (fn(writer), e.g. static transforms) queue
    work; leaving the block waits for it and closes the bag. With `flush_path` (the bag's file or
    folder), every `flush_every`-th batch is followed by writing the files back to disk. An error of the writer thread (the
    bag cannot be created, a record cannot be written) is raised in the caller: at once for
    opening, otherwise by the next hand-over or on leaving.
    """

    def __init__(self, open_writer: Callable, max_pending: int = 4, flush_path=None, flush_every: int = 8):
        self._open_writer = open_writer
        self._flush_path, self._flush_every, self._batches = flush_path, flush_every, 0
        self._queue: queue.Queue = queue.Queue(max_pending)
        self._opened = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)

    def __enter__(self) -> "ThreadedBagWriter":
        self._thread.start()
        self._opened.wait()
        if self._error is not None:
            self._thread.join()
            raise self._error
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self._queue.put(_STOP)
        self._thread.join()
        if exc_type is None and self._error is not None:
            raise self._error

    def _run(self) -> None:
        try:
            writer = self._open_writer()
        except BaseException as exc:  # handed to the caller's thread
            self._error = exc
            self._opened.set()
            return
        self._opened.set()
        try:
            while True:
                work = self._queue.get()
                if work is _STOP:
                    break
                if self._error is None:  # after an error, keep draining so that the caller never blocks
                    try:
                        work(writer)
                    except BaseException as exc:
                        self._error = exc
        finally:
            try:
                writer.close()
            except BaseException as exc:
                self._error = self._error or exc

    def call(self, fn: Callable) -> None:
        if self._error is not None:
            raise self._error
        self._queue.put(fn)

    def write_batch(self, batch: list) -> None:
        def write(writer):
            for topic, record in batch:
                writer.write(topic, record)
        self.call(write)
        self._batches += 1
        if self._flush_path is not None and self._batches % self._flush_every == 0:
            self.call(lambda writer: flush_to_disk(self._flush_path))


def flush_to_disk(path) -> None:
    """Writes back what the files at or under `path` hold so far (fdatasync). Done as the bag grows,
    the storage's final commit (sqlite's fsync) waits for the last batches only, not for the whole bag."""
    path = Path(path)
    for file in ([path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())):
        fd = os.open(file, os.O_RDONLY)
        try:
            os.fdatasync(fd)
        finally:
            os.close(fd)
