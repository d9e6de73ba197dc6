"""Clean a map file into another: load, clean, save, and draw the before/after picture."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.map_io import load_map, save_map
from datasets.records import OccupancyGrid
from mapping.cleanup import clean_map
from mapping.config import CleanupConfig
from mapping.errors import MappingError
from mapping.polygons import load_zones


def before_after_picture(path: Path, before: OccupancyGrid, after: OccupancyGrid) -> None:
    """OUT.png: the map before and after cleanup, north up."""
    from datasets.pictures import grid_image, side_by_side

    side_by_side(path, [grid_image(before), grid_image(after)], ["before", "after cleanup"])


def clean_map_file(map_yaml: Path, out_yaml: Path, config: CleanupConfig,
                   trajectory_path: Path | None = None) -> dict:
    """Clean `map_yaml` into `out_yaml` (+ .pgm, + .png); returns the summary of the passes."""
    out_yaml = Path(out_yaml)
    if out_yaml.suffix.lower() not in (".yaml", ".yml"):
        raise MappingError(f"output must be a .yaml file name, got {out_yaml}")
    grid = load_map(map_yaml)
    trajectory_xy = None
    if trajectory_path is not None:
        from datasets.trajectory_io import read_tum

        trajectory_xy = np.asarray(read_tum(trajectory_path).positions_xyz)[:, :2]
    zones = load_zones(config.polygons_path) if config.polygons_path else None
    cleaned, report = clean_map(grid, config, trajectory_xy=trajectory_xy, zones=zones)
    out_yaml.parent.mkdir(parents=True, exist_ok=True)
    save_map(cleaned, out_yaml)
    picture = out_yaml.with_suffix(".png")
    before_after_picture(picture, grid, cleaned)
    return {"input": str(map_yaml), "output": str(out_yaml), "picture": str(picture), "shape": list(grid.shape),
            "resolution_m": grid.resolution_m, **report}
