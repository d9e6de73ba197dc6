"""The orchard simulator: world, skid-steer plant, sensors, bags with ground truth.

Offline runs:
    cfg = scenario_config("orchard-rows", duration_s=30, seed=1)   # SimConfig
    summary = simulate(cfg, "out/")                                  # writes the DESIGN.md files
    folder = cached_run("orchard-rows", 30, 1)                       # generated once under the cache
"""

from datasets.sim.cache import cached_run
from datasets.sim.config import ObstacleConfig, SimConfig
from datasets.sim.run import simulate
from datasets.sim.scenarios import scenario_config

__all__ = ["scenario_config", "simulate", "cached_run", "SimConfig", "ObstacleConfig"]
