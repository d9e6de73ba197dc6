"""Compile the planner's search kernels into numba's cache (run by `make setup`), so the first
`orchard-plan` after installation loads them instead of spending about 2 s compiling.

Run: python -m navigation.planners.precompile  (prints what it did per kernel: loaded or compiled)
"""

from __future__ import annotations

import json

import numpy as np

from datasets.numba_cache import warm_up


def precompile() -> dict[str, str]:
    """One search on a 4 x 4 grid through `grid_search`, with a heuristic and a step-cost factor (the
    types every planner passes: absent arrays are replaced by float64 placeholders)."""
    from navigation.planners.grid_search import _chain, _search, grid_search

    free = np.ones((4, 4), dtype=bool)
    return warm_up({"search": _search, "chain": _chain},
                   lambda: grid_search(free, (0, 0), (3, 3), np.zeros((4, 4)), np.ones((4, 4))))


def main() -> None:
    print(json.dumps(precompile()))


if __name__ == "__main__":
    main()
