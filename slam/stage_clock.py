"""CPU seconds per stage of a run, by the running thread's own clock.

On a shared machine wall time counts the other processes too; `time.thread_time` counts only the
thread doing the work, so the figures add up and compare across runs.

    clock = StageClock()
    with clock("registration"):
        ...
    clock.cpu_s  # {"registration": 1.23}
"""

from __future__ import annotations

import functools
import time
from collections import defaultdict
from contextlib import nullcontext


class _Stage:
    __slots__ = ("clock", "name", "t0")

    def __init__(self, clock: "StageClock", name: str):
        self.clock, self.name = clock, name

    def __enter__(self):
        self.t0 = time.thread_time()

    def __exit__(self, *exc):
        self.clock.cpu_s[self.name] += time.thread_time() - self.t0


class StageClock:
    def __init__(self):
        self.cpu_s: dict[str, float] = defaultdict(float)

    def __call__(self, stage: str) -> _Stage:
        return _Stage(self, stage)

    def add(self, stage: str, cpu_s: float) -> None:
        self.cpu_s[stage] += cpu_s


class _NoClock:
    """The clock of objects used outside a pipeline: times nothing."""

    _null = nullcontext()

    def __call__(self, stage: str):
        return self._null


NO_CLOCK = _NoClock()


def timed(stage: str):
    """Method decorator: the call's CPU time goes to `stage` of the object's `clock` attribute."""
    def wrap(method):
        @functools.wraps(method)
        def run(self, *args, **kwargs):
            with self.clock(stage):
                return method(self, *args, **kwargs)
        return run
    return wrap
