"""The garbage collector of a long-lived live process, settled once it has started.

A full collection walks every object alive: after the imports, compiled kernels, maps and
serialisers of a live node that is ~100 ms (190 ms wall on a loaded machine), taken on whatever
scan or control tick triggers it. Frozen after start-up, they are never walked again; what the
loop allocates is still collected as before.
"""

from __future__ import annotations

import gc


def settle_heap() -> None:
    """Collect once, then keep every object alive now out of the collector's reach."""
    gc.collect()
    gc.freeze()
