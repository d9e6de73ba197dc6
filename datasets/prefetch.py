"""Read ahead in a thread: the items of an iterator decoded while the consumer works on earlier ones.

Reading a bag is sqlite, CDR and numpy work that releases the GIL for much of its time, as do
the consumer's compiled kernels; with two cores the two overlap. The queue is bounded (`depth`
chunks), so memory stays bounded however far the reader could run ahead.

    with Prefetch(lambda: reader.records(topics), flush=lambda item: item[0] == lidar) as items:
        for topic, record in items:
            ...

An exception in the reader thread is raised again in the consumer, at the point in the stream
where it happened; leaving the `with` block early (or by an exception) stops the thread.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

_END = object()
_POLL_S = 0.1  # how often a blocked reader looks whether the consumer has gone


class _Failure:
    def __init__(self, exc: BaseException):
        self.exc = exc


class Prefetch:
    """source : zero-argument callable giving the iterator, called in the thread. Items travel in
    chunks of up to `chunk` (one lock per chunk, not per IMU sample); a chunk also goes as soon as
    `flush(item)` is true (a scan, so that the consumer never waits on the IMU that follows it).

    cpu_s : CPU seconds the reader thread has spent (its own thread time), final once exhausted."""

    def __init__(self, source: Callable[[], Iterator[Any]], depth: int = 8, chunk: int = 64,
                 flush: Callable[[Any], bool] | None = None):
        if depth < 1 or chunk < 1:
            raise ValueError("depth and chunk must be >= 1")
        self._source, self._chunk, self._flush = source, chunk, flush
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="prefetch", daemon=True)
        self.cpu_s = 0.0

    def __enter__(self) -> Iterator[Any]:
        self._thread.start()
        return self._items()

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the reader (it is blocked at most _POLL_S on a full queue) and wait for it."""
        self._stop.set()
        while self._thread.is_alive():
            try:
                self._queue.get(timeout=_POLL_S)
            except queue.Empty:
                pass
        if self._thread.ident is not None:
            self._thread.join()

    def _items(self) -> Iterator[Any]:
        while True:
            chunk = self._queue.get()
            if chunk is _END:
                return
            if isinstance(chunk, _Failure):
                raise chunk.exc
            yield from chunk

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        cpu0 = time.thread_time()
        chunk: list = []
        try:
            for item in self._source():
                chunk.append(item)
                if len(chunk) >= self._chunk or (self._flush is not None and self._flush(item)):
                    self.cpu_s = time.thread_time() - cpu0
                    if not self._put(chunk):
                        return
                    chunk = []
            self.cpu_s = time.thread_time() - cpu0
            if chunk and not self._put(chunk):
                return
            self._put(_END)
        except BaseException as exc:  # handed to the consumer, which raises it where the stream broke
            self.cpu_s = time.thread_time() - cpu0
            if not chunk or self._put(chunk):
                self._put(_Failure(exc))
