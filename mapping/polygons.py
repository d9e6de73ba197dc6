"""Keep-out and keep-in zones, in map-frame metres, from YAML or GeoJSON.

YAML: `keep_out:` and/or `keep_in:`, each a list of polygons, a polygon a list of `[x, y]`.
GeoJSON: a FeatureCollection (or one Feature) of Polygon / MultiPolygon geometries whose
`properties.zone` is `keep_out` (the default) or `keep_in`; coordinates are map-frame metres,
not longitude/latitude, and inner rings are holes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from datasets.records import OccupancyGrid
from mapping.errors import MappingError

ZONES = ("keep_out", "keep_in")


@dataclass(frozen=True)
class Zones:
    """Polygons per zone; a polygon is a list of rings, a ring (K, 2) metres (the first the outline)."""

    keep_out: list = field(default_factory=list)
    keep_in: list = field(default_factory=list)


def _ring(value, where: str) -> np.ndarray:
    try:
        ring = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        ring = np.zeros((0,))
    if ring.ndim != 2 or ring.shape[1] < 2 or ring.shape[0] < 3 or not np.isfinite(ring).all():
        raise MappingError(f"{where}: a polygon needs at least 3 finite [x, y] points")
    return ring[:, :2]


def _from_yaml(doc, path: Path) -> Zones:
    unknown = sorted(set(doc) - set(ZONES))
    if unknown:
        raise MappingError(f"polygon file {path}: unknown key '{unknown[0]}' (known: keep_out, keep_in)")
    out = {}
    for zone in ZONES:
        polygons = doc.get(zone) or []
        if not isinstance(polygons, list):
            raise MappingError(f"polygon file {path}: '{zone}' must be a list of polygons")
        out[zone] = [[_ring(p, f"polygon file {path}, {zone}[{i}]")] for i, p in enumerate(polygons)]
    return Zones(**out)


def _from_geojson(doc, path: Path) -> Zones:
    features = doc.get("features") if doc.get("type") == "FeatureCollection" else [doc]
    out = {zone: [] for zone in ZONES}
    for i, feature in enumerate(features or []):
        where = f"polygon file {path}, feature {i}"
        geometry = (feature or {}).get("geometry") or {}
        zone = ((feature or {}).get("properties") or {}).get("zone", "keep_out")
        if zone not in ZONES:
            raise MappingError(f"{where}: zone must be keep_out or keep_in, got {zone!r}")
        kind = geometry.get("type")
        if kind == "Polygon":
            polygons = [geometry.get("coordinates")]
        elif kind == "MultiPolygon":
            polygons = geometry.get("coordinates") or []
        else:
            raise MappingError(f"{where}: geometry must be a Polygon or MultiPolygon, got {kind!r}")
        for rings in polygons:
            if not isinstance(rings, list) or not rings:
                raise MappingError(f"{where}: a polygon needs at least 3 finite [x, y] points")
            out[zone].append([_ring(r, where) for r in rings])
    return Zones(**out)


def load_zones(path: str | Path) -> Zones:
    """Read a keep-out / keep-in file (.yaml/.yml or .geojson/.json)."""
    path = Path(path)
    if not path.is_file():
        raise MappingError(f"polygon file not found: {path}")
    text = path.read_text()
    try:
        doc = json.loads(text) if path.suffix.lower() in (".geojson", ".json") else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise MappingError(f"polygon file {path} cannot be parsed: {str(exc).splitlines()[0]}") from None
    if not isinstance(doc, dict):
        raise MappingError(f"polygon file {path} must hold a mapping")
    return _from_geojson(doc, path) if "type" in doc else _from_yaml(doc, path)


def rasterize(polygons: list, grid: OccupancyGrid) -> np.ndarray:
    """(H, W) bool: cells whose centre lies inside any polygon (inner rings are holes)."""
    import cv2

    mask = np.zeros(grid.shape, dtype=np.uint8)
    shift = 4
    for rings in polygons:
        pixels = [np.round(((np.asarray(r) - grid.origin_xy) / grid.resolution_m - 0.5) * (1 << shift))
                  .astype(np.int32).reshape(-1, 1, 2) for r in rings]
        one = np.zeros_like(mask)
        cv2.fillPoly(one, pixels, 1, cv2.LINE_8, shift)
        mask |= one
    return mask.astype(bool)
