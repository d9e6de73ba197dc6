"""Simulated runs generated once into the cache, safe when several processes ask at once."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

from datasets.config import dump_yaml, from_dict, to_dict
from datasets.sim.config import SimConfig
from datasets.sim.scenarios import merge_settings, scenario_config

DONE_FILE = "summary.json"
# Part of the cache key: bump whenever the files a run writes change, so stale runs are not reused.
OUTPUT_VERSION = 3  # 3: closed-form bag quaternions (last bits differ from scipy's)


def cache_root() -> Path:
    return Path(os.environ.get("ORCHARD_CACHE", Path.home() / ".cache" / "orchard-slam")) / "sim"


def cached_run(scenario: str, duration_s: float | None, seed: int = 0, root=None, **overrides) -> Path:
    """The folder of the run (scenario, duration, seed, overrides), simulating it when absent.

    overrides: top-level SimConfig settings, nested ones as mappings (imu={"noise": False}).
    Generated into a temporary folder beside the target and renamed into place; when another
    process wins the race, its folder is used and ours is discarded.
    """
    from datasets.cli_common import to_json

    cfg = scenario_config(scenario, duration_s=duration_s, seed=seed, bag_format=overrides.pop("bag_format", "ros2"))
    if overrides:
        cfg = from_dict(SimConfig, merge_settings(to_dict(cfg), overrides))
    keyed = {"output_version": OUTPUT_VERSION, "config": to_dict(cfg)}
    key = hashlib.sha1(json.dumps(keyed, sort_keys=True).encode()).hexdigest()[:10]
    root = Path(root) if root is not None else cache_root()
    length = f"{float(duration_s):g}s" if duration_s is not None else "full"
    target = root / f"{scenario}-{length}-seed{seed}-{key}"
    if (target / DONE_FILE).is_file():
        return target
    root.mkdir(parents=True, exist_ok=True)
    from datasets.sim.run import simulate

    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=root))
    tmp.chmod(0o755)  # mkdtemp's 0700 would hide the run from other users of the cache
    try:
        summary = simulate(cfg, tmp)
        summary["bag"] = str(target / Path(summary["bag"]).name)
        (tmp / "config.yaml").write_text(dump_yaml(cfg))
        (tmp / DONE_FILE).write_text(to_json(summary) + "\n")
        try:
            os.rename(tmp, target)
        except OSError:
            if not (target / DONE_FILE).is_file():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target
