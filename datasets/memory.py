"""How much memory this process may still take: the kernel's estimate of what is available without
swapping, within the cgroup's limit where one is set (a container)."""

from __future__ import annotations

import math
import os
from pathlib import Path


def _meminfo_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_room() -> int | None:
    """memory.max - memory.current of the cgroup v2 this process is in; None when unlimited."""
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit == "max":
            return None
        return int(limit) - int(Path("/sys/fs/cgroup/memory.current").read_text())
    except (OSError, ValueError):
        return None


def available_bytes() -> int:
    """Bytes of memory available now (the physical memory where the kernel does not say)."""
    found = [b for b in (_meminfo_available(), _cgroup_room()) if b is not None]
    if not found:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return max(0, min(found))


def finest_fitting_m(side_m: float, bytes_per_cell: float, available: int) -> float:
    """The finest cell size, two significant digits rounded up, at which a square of side_m metres
    of cells of bytes_per_cell fits in `available` bytes."""
    finest = side_m / math.sqrt(max(available, 1) / bytes_per_cell)
    step = 10.0 ** (math.floor(math.log10(finest)) - 1)
    return math.ceil(finest / step) * step
