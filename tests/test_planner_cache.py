"""The planner's search kernels are compiled once, at install time, and loaded from numba's disk cache after."""

import json
import os
import subprocess
import sys
from pathlib import Path

from numba.core.caching import FunctionCache

from datasets.numba_cache import njit

REPO = Path(__file__).resolve().parents[1]

PLAN = """
import json, numpy as np
from datasets.numba_cache import cache_counts
from datasets.records import OccupancyGrid
from navigation.costmaps import costmap_from_grid
from navigation.planners import plan_path
from navigation.planners.grid_search import _chain, _search
plan = plan_path(costmap_from_grid(OccupancyGrid(np.zeros((100, 100), np.int8), 0.05)), (1.0, 1.0), (4.0, 4.0))
print(json.dumps({"search": cache_counts(_search), "chain": cache_counts(_chain), "nodes": plan.nodes_expanded}))
"""


def python(cache_dir: Path, *args: str) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    out = subprocess.run([sys.executable, *args], env=env, cwd=REPO, capture_output=True, text=True, check=True)
    return out.stdout.strip().splitlines()[-1]


def test_after_the_install_time_step_a_fresh_process_plans_without_compiling(tmp_path):
    assert json.loads(python(tmp_path, "-m", "navigation.planners.precompile")) == {"search": "compiled", "chain": "compiled"}
    assert len(list(tmp_path.rglob("grid_search._search-*.nbi"))) == 1
    assert len(list(tmp_path.rglob("grid_search._chain-*.nbi"))) == 1
    counts = json.loads(python(tmp_path, "-c", PLAN))
    assert counts["search"] == [1, 0] and counts["chain"] == [1, 0]  # (loaded, compiled) signatures
    assert counts["nodes"] > 0
    assert json.loads(python(tmp_path, "-m", "navigation.planners.precompile")) == {"search": "loaded", "chain": "loaded"}


def test_without_the_install_time_step_the_first_plan_compiles(tmp_path):
    counts = json.loads(python(tmp_path, "-c", PLAN))
    assert counts["search"] == [0, 1] and counts["chain"] == [0, 1]


def test_kernels_from_the_shared_decorator_are_always_cached():
    @njit(nogil=True, cache=False)
    def add_one(x):
        return x + 1

    assert isinstance(add_one._cache, FunctionCache)
