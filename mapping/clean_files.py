"""Clean a map file into another: load, clean, save, and draw the before/after picture."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.map_io import load_map, read_map_metadata, save_map
from datasets.records import OccupancyGrid
from mapping.cleanup import clean_map
from mapping.config import CleanupConfig
from mapping.errors import MappingError
from mapping.evidence import evidence_path, read_evidence
from mapping.map_blocks import (
    LARGE_MAP_CELLS, image_size_px, load_map_in_blocks, refuse_map_too_large, save_map_in_blocks, thumbnail,
)
from mapping.polygons import load_zones
from mapping.row_model import RowModel, write_rows_csv, write_rows_geojson

PICTURE_MAX_PX = 4096


def draw_rows(image: np.ndarray, grid: OccupancyGrid, model: RowModel) -> np.ndarray:
    """The rows (lines) and their trees (circles) drawn on a `grid_image` of `grid`, in place."""
    import cv2

    def px(xy):
        rc = (np.asarray(xy, float).reshape(-1, 2) - grid.origin_xy) / grid.resolution_m
        return np.column_stack([rc[:, 0], grid.shape[0] - 1 - rc[:, 1]]).round().astype(np.int32)

    for row in model.rows:
        (a, b) = px(np.vstack([row.start_xy, row.end_xy]))
        cv2.line(image, tuple(int(v) for v in a), tuple(int(v) for v in b), (40, 160, 40), 1, cv2.LINE_AA)
        for p in px(row.trees_xy):
            cv2.circle(image, tuple(int(v) for v in p), 3, (0, 0, 220), 1, cv2.LINE_AA)
    return image


def before_after_picture(path: Path, before: OccupancyGrid, after: OccupancyGrid, model: RowModel | None = None) -> None:
    """OUT.png: the map before and after cleanup, north up, the tree rows drawn on the second; a map
    larger than PICTURE_MAX_PX a side is drawn at a whole multiple of its resolution that fits."""
    from datasets.pictures import grid_image, side_by_side

    before, after = thumbnail(before, PICTURE_MAX_PX), thumbnail(after, PICTURE_MAX_PX)
    cleaned = grid_image(after)
    title = "after cleanup"
    if model is not None and model.found:
        draw_rows(cleaned, after, model)
        title = f"after cleanup, {len(model.rows)} tree rows"
    side_by_side(path, [grid_image(before), cleaned], ["before", title])


def written_files(out_yaml: Path) -> tuple[Path, ...]:
    """OUT.yaml, OUT.pgm, OUT.png and the rows found on it, OUT_rows.csv and OUT_rows.geojson: named
    after OUT, so that each is replaced when OUT is and never belongs to another output in its folder."""
    rows = out_yaml.with_name(f"{out_yaml.stem}_rows.csv"), out_yaml.with_name(f"{out_yaml.stem}_rows.geojson")
    return out_yaml, out_yaml.with_suffix(".pgm"), out_yaml.with_suffix(".png"), *rows


def refuse_overwriting_input(map_yaml: Path, out_yaml: Path, zones: Path | None = None,
                             trajectory: Path | None = None) -> None:
    """No file written may be an input (the map's YAML or image, the zones, the trajectory): it would be lost."""
    inputs = {Path(map_yaml).resolve(): "input map", read_map_metadata(map_yaml).image_path.resolve(): "input map"}
    inputs.update({Path(p).resolve(): what for p, what in ((zones, "input zones"), (trajectory, "input trajectory"))
                   if p is not None})
    for written in written_files(out_yaml):
        if written.resolve() in inputs:
            raise MappingError(f"output {out_yaml} would overwrite the {inputs[written.resolve()]} {written}: "
                               "give another name")


def refuse_map_without_free_cells(map_yaml: Path, grid: OccupancyGrid) -> None:
    """Every pass keeps, removes or fills around free cells: a map with none would be written back
    unchanged, as if it had been cleaned (a map read with the wrong thresholds or negate looks so)."""
    if (grid.data == OccupancyGrid.FREE).any():
        return
    occupied = int((grid.data > OccupancyGrid.FREE).sum())
    raise MappingError(f"map {map_yaml} has no free cells ({grid.data.size - occupied} unknown, {occupied} "
                       f"occupied): nothing to clean; are its free_thresh and negate right?")


def refuse_trajectory_off_map(path: Path, trajectory_xy: np.ndarray, grid: OccupancyGrid) -> None:
    """(N, 2) positions none of which is on the grid come from another frame or site; the passes
    would drop them all and run as if no trajectory had been given."""
    if grid.inside(grid.world_to_grid(trajectory_xy)).any():
        return
    (x0, y0), (h, w), res = grid.origin_xy, grid.shape, grid.resolution_m
    raise MappingError(f"trajectory {path}: none of its {len(trajectory_xy)} poses lies on the map "
                       f"(x {x0:.2f}..{x0 + w * res:.2f} m, y {y0:.2f}..{y0 + h * res:.2f} m); is it in the map's frame?")


def _load(map_yaml: Path) -> OccupancyGrid:
    """The map, read in blocks of rows when its image is large."""
    size = image_size_px(read_map_metadata(map_yaml).image_path)
    if size is not None and size[0] * size[1] > LARGE_MAP_CELLS:
        return load_map_in_blocks(map_yaml)
    return load_map(map_yaml)


def _clipped(hits: np.ndarray, protect_hits: int) -> np.ndarray:
    """Hit counts beyond `protect_hits` say no more than it (a cell is protected or not): held in
    the smallest integer type that keeps it."""
    dtype = np.uint8 if protect_hits <= 255 else np.uint16 if protect_hits <= 65535 else np.int32
    return np.minimum(hits, protect_hits).astype(dtype)


def clean_map_file(map_yaml: Path, out_yaml: Path, config: CleanupConfig,
                   trajectory_path: Path | None = None) -> dict:
    """Clean `map_yaml` into `out_yaml` (+ .pgm, + .png, + OUT_rows.csv and OUT_rows.geojson beside it);
    the hit counts of `NAME_evidence.npz` beside the map are used when present. Returns the
    summary of the passes."""
    out_yaml = Path(out_yaml)
    if out_yaml.suffix.lower() not in (".yaml", ".yml"):
        raise MappingError(f"output must be a .yaml file name, got {out_yaml}")
    evidence = evidence_path(map_yaml)
    refuse_map_too_large(map_yaml, evidence.is_file())
    grid = _load(map_yaml)
    refuse_map_without_free_cells(map_yaml, grid)
    refuse_overwriting_input(map_yaml, out_yaml, config.polygons_path, trajectory_path)
    trajectory_xy = None
    if trajectory_path is not None:
        from datasets.trajectory_io import read_tum

        trajectory_xy = np.asarray(read_tum(trajectory_path).positions_xyz)[:, :2]
        refuse_trajectory_off_map(trajectory_path, trajectory_xy, grid)
    zones = load_zones(config.polygons_path) if config.polygons_path else None
    hits = weak = None
    if evidence.is_file():  # written by orchard-map beside the map it built
        hits, weak = read_evidence(evidence, grid.shape)
        hits = _clipped(hits, config.protect_hits)
    used_evidence = hits is not None
    cleaned, report = clean_map(grid, config, trajectory_xy=trajectory_xy, zones=zones, hits=hits, weak=weak)
    del hits, weak
    model = report.pop("row_model")
    out_yaml.parent.mkdir(parents=True, exist_ok=True)
    (save_map_in_blocks if cleaned.data.size > LARGE_MAP_CELLS else save_map)(cleaned, out_yaml)
    _, _, picture, rows_csv, rows_geojson = written_files(out_yaml)
    before_after_picture(picture, grid, cleaned, model)
    write_rows_csv(rows_csv, model)
    write_rows_geojson(rows_geojson, model, grid.frame)
    return {"input": str(map_yaml), "output": str(out_yaml), "picture": str(picture), "shape": list(grid.shape),
            "resolution_m": grid.resolution_m, "rows_csv": str(rows_csv), "rows_geojson": str(rows_geojson),
            "evidence": str(evidence) if used_evidence else None, **report}
