"""The tree rows of a site as `mapping.rows.detect_rows` finds them, the queries that judge a map
cell by them (on a row, on a row's line, in the block), and the rows' files (CSV, GeoJSON)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datasets.atomic_write import written_atomically


@dataclass(frozen=True)
class TreeRow:
    """One row: the line `point_xy + s * direction_xy`, trees at s = first_s + k * spacing_m for
    k = 0..n_positions - 1. trees_xy : (T, 2) the blobs found at those positions."""

    point_xy: np.ndarray
    direction_xy: np.ndarray
    first_s: float
    spacing_m: float
    n_positions: int
    trees_xy: np.ndarray

    @property
    def start_xy(self) -> np.ndarray:
        return self.point_xy + self.first_s * self.direction_xy

    @property
    def end_xy(self) -> np.ndarray:
        return self.point_xy + (self.first_s + (self.n_positions - 1) * self.spacing_m) * self.direction_xy

    def positions_xy(self) -> np.ndarray:
        """(n_positions, 2) the lattice positions (where a tree stands or would stand)."""
        s = self.first_s + self.spacing_m * np.arange(self.n_positions)
        return self.point_xy + s[:, None] * self.direction_xy

    def coordinates(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) -> along (N,) and across (N,) metres in the row's frame."""
        d = np.asarray(xy, float).reshape(-1, 2) - self.point_xy
        u = self.direction_xy
        return d @ u, d @ np.array([-u[1], u[0]])


@dataclass(frozen=True)
class RowModel:
    """The rows of a site (empty: not an orchard) and the tolerances that judge a blob."""

    rows: tuple[TreeRow, ...]
    across_tolerance_m: float
    along_tolerance_m: float
    headland_m: float

    @property
    def found(self) -> bool:
        return len(self.rows) > 0

    @property
    def heading_rad(self) -> float:
        """Direction of the rows, in [0, pi)."""
        if not self.rows:
            return float("nan")
        u = self.rows[0].direction_xy
        return float(math.atan2(u[1], u[0]) % math.pi)

    def on_row(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) -> (N,) bool: on a row line, from one spacing before its first tree to one
        spacing after its last (trees, missing trees, the posts at the row ends)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        out = np.zeros(len(xy), bool)
        for row in self.rows:
            along, across = row.coordinates(xy)
            span = (along >= row.first_s - row.spacing_m) & \
                (along <= row.first_s + row.n_positions * row.spacing_m)
            out |= (np.abs(across) <= self.across_tolerance_m) & span
        return out

    def on_row_line(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) -> (N,) bool: on the line of a row anywhere along the block (one spacing beyond
        its first and last positions, where the end posts stand), or on the line of a row missing
        between two rows a whole number of row distances apart. A row found shorter than it is (its
        trees joined by their canopies into blobs too large for trees) has its thin trunks and
        posts on that line, and so has a row that was not found between two that were."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        if not self.rows:
            return np.zeros(len(xy), bool)
        first = self.rows[0]
        offsets = np.sort([float(first.coordinates(r.point_xy)[1][0]) for r in self.rows])
        gaps = np.diff(offsets)
        distance = float(np.median(gaps)) if len(gaps) else 0.0
        if distance > 2.0 * self.across_tolerance_m:  # closer lines are pieces of one row
            multiple = np.round(gaps / distance)
            missing = (multiple >= 2) & (np.abs(gaps - multiple * distance) <= 0.25 * distance)
            between = [o + g / k * np.arange(1, k) for o, g, k in
                       zip(offsets[:-1][missing], gaps[missing], multiple[missing].astype(int))]
            offsets = np.concatenate([offsets, *between])
        spacing = max(r.spacing_m for r in self.rows)
        ends = np.concatenate([first.coordinates(np.vstack([r.start_xy, r.end_xy]))[0] for r in self.rows])
        along, across = first.coordinates(xy)
        span = (along >= ends.min() - spacing) & (along <= ends.max() + spacing)
        return span & (np.abs(across[:, None] - offsets[None, :]).min(axis=1) <= self.across_tolerance_m)

    def in_block(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) -> (N,) bool: inside the block the rows span, grown by `headland_m` (its lanes
        and headlands), where the orchard rule applies."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        if not self.rows:
            return np.zeros(len(xy), bool)
        first = self.rows[0]
        along_all, across_all = [], []
        for row in self.rows:
            ends = np.vstack([row.start_xy, row.end_xy])
            a, c = first.coordinates(ends)
            along_all.append(a)
            across_all.append(c)
        along_all, across_all = np.concatenate(along_all), np.concatenate(across_all)
        a, c = first.coordinates(xy)
        h = self.headland_m
        return (a >= along_all.min() - h) & (a <= along_all.max() + h) & (c >= across_all.min() - h) & \
            (c <= across_all.max() + h)

    def summary(self) -> dict:
        return {"rows": len(self.rows), "heading_rad": None if not self.rows else self.heading_rad,
                "trees": int(sum(len(r.trees_xy) for r in self.rows)),
                "spacing_m": [round(r.spacing_m, 3) for r in self.rows]}


def write_rows_csv(path: Path, model: RowModel) -> None:
    """One line per row: index, start and end (metres, map frame), spacing, lattice positions, trees."""
    lines = ["row,start_x,start_y,end_x,end_y,spacing_m,positions,trees"]
    for i, r in enumerate(model.rows):
        (x0, y0), (x1, y1) = r.start_xy, r.end_xy
        lines.append(f"{i},{x0:.3f},{y0:.3f},{x1:.3f},{y1:.3f},{r.spacing_m:.3f},{r.n_positions},{len(r.trees_xy)}")
    with written_atomically(path) as tmp:  # whole or not at all; a full disk names the file
        tmp.write_text("\n".join(lines) + "\n")


def write_rows_geojson(path: Path, model: RowModel, frame: str) -> None:
    """Rows as LineStrings and trees as MultiPoints (map-frame metres, not WGS84)."""
    features = []
    for i, r in enumerate(model.rows):
        props = {"row": i, "spacing_m": round(r.spacing_m, 4), "positions": r.n_positions, "frame": frame}
        features.append({"type": "Feature", "properties": {**props, "kind": "row"},
                         "geometry": {"type": "LineString", "coordinates": [r.start_xy.round(3).tolist(),
                                                                            r.end_xy.round(3).tolist()]}})
        features.append({"type": "Feature", "properties": {**props, "kind": "trees"},
                         "geometry": {"type": "MultiPoint", "coordinates": r.trees_xy.round(3).tolist()}})
    with written_atomically(path) as tmp:
        tmp.write_text(json.dumps({"type": "FeatureCollection", "features": features}, indent=1) + "\n")
