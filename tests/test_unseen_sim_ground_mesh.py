"""A ground mesh finer than the simulator can hold is refused in one line before anything runs."""

import subprocess
import sys
from pathlib import Path

import pytest

from datasets.config import load_config
from datasets.errors import ConfigError
from datasets.sim.config import SimConfig, WorldConfig
from datasets.sim.world import World

SIM = str(Path(sys.executable).with_name("orchard-sim"))


def _config(tmp_path, resolution_m):
    path = tmp_path / "fine.yaml"
    path.write_text(f"world:\n  ground:\n    mesh_resolution_m: {resolution_m}\n")
    return path


def test_a_tenth_of_a_millimetre_mesh_names_its_size_and_the_coarsest_that_fits(tmp_path):
    with pytest.raises(ConfigError, match=r"^world: ground.mesh_resolution_m 0.0001 makes a 700001 x 560001 ground "
                                          r"mesh over the 70 x 56 m ground \(3.9e\+11 vertices, at most 4,000,000\): "
                                          r"use 0.032 m or coarser$"):
        load_config(SimConfig, _config(tmp_path, 0.0001))


def test_the_coarsest_mesh_named_is_accepted_and_the_default_mesh_is_built_as_before(tmp_path):
    assert load_config(SimConfig, _config(tmp_path, 0.032)).world.ground.mesh_resolution_m == 0.032
    world = World(WorldConfig(), 0)
    assert world.bounds_xy == WorldConfig().ground_bounds_xy() == (-20.0, -20.0, 50.0, 36.0)
    vertices, _ = world.ground.mesh()
    assert len(vertices) == 351 * 281


def test_the_command_ends_with_that_line_and_no_traceback(tmp_path):
    run = subprocess.run([SIM, "--config", str(_config(tmp_path, 0.0001)), "--duration", "2", "-o",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1
    assert "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines() == [
        "orchard-sim: error: world: ground.mesh_resolution_m 0.0001 makes a 700001 x 520001 ground mesh over the "
        "70 x 52 m ground (3.6e+11 vertices, at most 4,000,000): use 0.031 m or coarser"]  # orchard-rows: 4 rows
    assert not (tmp_path / "out").exists()
