"""ROS map_server / Nav2 map files: a YAML description beside a grey-scale image.

YAML keys (Nav2 `map_io`): `image` (relative to the YAML file unless absolute), `resolution`
(m/cell), `origin` [x, y, yaw] of the lower-left pixel, `negate` (0/1 or bool), `occupied_thresh`,
`free_thresh` and the optional `mode` (trinary by default, scale, raw). This project adds an
optional `frame` (the frame the map is in, when not "map"; Nav2 ignores keys it does not know), so
that a map copied or cleaned into another folder keeps it.

Loading follows Nav2's rules pixel for pixel: `shade` is the mean of the colour channels in [0, 1]
(a PGM's values over its own maxval, as Magick reads them; in trinary mode an alpha channel is
averaged in, opaque counting as white), `occ` is `1 - shade` (`shade` when `negate`); trinary:
`occ > occupied_thresh` -> 100, `occ < free_thresh` -> 0, else -1; scale: a pixel that is not
fully opaque -> -1, else the same thresholds with the values between scaled linearly to 0..100;
raw: `round(255 shade)` when in 0..100, else -1.
The origin yaw is read (see `read_map_metadata`) but, as in Nav2, not applied.

Saving writes the trinary pgm of `map_saver`: 0 occupied, 254 free, 205 unknown, the origin at
the lower-left pixel, yaw 0, and `free_thresh: 0.196` (as ROS 1 map_saver) so that the 205 of
unknown cells loads back as unknown rather than free. Files written here load back to the same
grid and are rewritten byte for byte.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from datasets.atomic_write import written_atomically
from datasets.errors import MapFileError
from datasets.records import OccupancyGrid

MODES = ("trinary", "scale", "raw")
SAVE_OCCUPIED_THRESH = 0.65
SAVE_FREE_THRESH = 0.196
FREE_PIXEL, UNKNOWN_PIXEL, OCCUPIED_PIXEL = 254, 205, 0
REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


@dataclass(frozen=True)
class MapMetadata:
    """The YAML half of a map file, validated. `image_path` is resolved against the YAML's folder."""

    image_path: Path
    resolution_m: float
    origin_xy: tuple[float, float]
    origin_yaw_rad: float
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str = "trinary"
    frame: str | None = None


def _number(doc: dict, key: str, where: Path) -> float:
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MapFileError(f"map file {where}: '{key}' must be a finite number, got {value!r}")
    return float(value)


def read_map_metadata(yaml_path: str | Path) -> MapMetadata:
    """Read and check a map YAML file; raises MapFileError naming the problem."""
    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise MapFileError(f"map file not found: {yaml_path}")
    try:
        doc = yaml.safe_load(yaml_path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MapFileError(f"map file {yaml_path} is not valid YAML: {first}") from None
    if not isinstance(doc, dict):
        raise MapFileError(f"map file {yaml_path} must hold a mapping of map_server keys")
    missing = [key for key in REQUIRED_KEYS if key not in doc]
    if missing:
        raise MapFileError(f"map file {yaml_path} lacks {', '.join(repr(k) for k in missing)}")

    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapFileError(f"map file {yaml_path}: 'image' must name an image file, got {image!r}")
    image_path = Path(image) if Path(image).is_absolute() else yaml_path.parent / image

    resolution = _number(doc, "resolution", yaml_path)
    if resolution <= 0:
        raise MapFileError(f"map file {yaml_path}: 'resolution' must be positive, got {resolution}")

    origin = doc["origin"]
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise MapFileError(f"map file {yaml_path}: 'origin' must be [x, y, yaw], got {origin!r}")
    origin_values = [_number({"origin": v}, "origin", yaml_path) for v in origin]

    negate = doc["negate"]
    if isinstance(negate, bool):
        negate_flag = negate
    elif isinstance(negate, int) and negate in (0, 1):
        negate_flag = bool(negate)
    else:
        raise MapFileError(f"map file {yaml_path}: 'negate' must be 0 or 1, got {negate!r}")

    occupied = _number(doc, "occupied_thresh", yaml_path)
    free = _number(doc, "free_thresh", yaml_path)
    if not (0.0 <= free < occupied <= 1.0):
        raise MapFileError(
            f"map file {yaml_path}: thresholds must satisfy 0 <= free_thresh < occupied_thresh <= 1, "
            f"got free_thresh {free} and occupied_thresh {occupied}"
        )

    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise MapFileError(f"map file {yaml_path}: 'mode' must be one of {', '.join(MODES)}, got {mode!r}")

    frame = doc.get("frame")
    if frame is not None and (not isinstance(frame, str) or not frame.strip()):
        raise MapFileError(f"map file {yaml_path}: 'frame' must name a frame, got {frame!r}")

    return MapMetadata(
        image_path=image_path, resolution_m=resolution, origin_xy=(origin_values[0], origin_values[1]),
        origin_yaw_rad=origin_values[2], negate=negate_flag, occupied_thresh=occupied, free_thresh=free,
        mode=mode, frame=frame,
    )


def _pnm_maxval(raw: np.ndarray) -> int | None:
    """The maxval of a grey PGM (P2/P5) header, else None. OpenCV returns a PGM's values as stored,
    so one whose maxval is not 255 or 65535 (100, 1000, ...) would be read on the wrong scale."""
    head = raw[:512].tobytes()
    if head[:2] not in (b"P2", b"P5"):
        return None
    lines = (line.split(b"#", 1)[0] for line in head[2:].splitlines())
    fields = b" ".join(lines).split()
    return int(fields[2]) if len(fields) >= 3 and fields[2].isdigit() else None


def read_image(path: Path) -> tuple[np.ndarray, float]:
    """(H, W) or (H, W, C) image as stored (BGR[A] order from OpenCV), top row first, and the value
    of a white pixel (a PGM's maxval, else the pixel type's largest)."""
    import cv2

    if path.is_dir():
        raise MapFileError(f"map image {path} is a folder, not an image file")
    if not path.is_file():
        raise MapFileError(f"map image not found: {path}")
    raw = np.fromfile(path, dtype=np.uint8)
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # a damaged file is our one-line error
    try:
        image = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED) if raw.size else None
    finally:
        cv2.utils.logging.setLogLevel(level)
    if image is None or image.size == 0:
        raise MapFileError(f"map image {path} cannot be read as an image")
    if image.dtype not in (np.uint8, np.uint16):
        raise MapFileError(f"map image {path} has unsupported pixel type {image.dtype}")
    return image, float(_pnm_maxval(raw) or np.iinfo(image.dtype).max)


def pixels_to_cells(image: np.ndarray, meta: MapMetadata, full_scale: float | None = None) -> np.ndarray:
    """Nav2's pixel rules. image : (H, W[, C]) uint8/uint16, top row first -> (H, W) int8 cells,
    still top row first. full_scale : a white pixel's value (default the pixel type's largest)."""
    full_scale = float(np.iinfo(image.dtype).max) if full_scale is None else full_scale
    pixels = np.minimum(image.astype(np.float64) / full_scale, 1.0)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    channels = pixels.shape[2]
    # Grey images count as three equal colour channels, as Magick reports them.
    colour = pixels[..., :3] if channels >= 3 else np.repeat(pixels[..., :1], 3, axis=2)
    alpha = pixels[..., -1] if channels in (2, 4) else None
    if meta.mode == "trinary" and alpha is not None:
        colour = np.concatenate([colour, alpha[..., None]], axis=2)
    shade = colour.mean(axis=2)
    occ = shade if meta.negate else 1.0 - shade

    cells = np.full(shade.shape, OccupancyGrid.UNKNOWN, dtype=np.int8)
    if meta.mode == "raw":
        percent = np.floor(shade * 255.0 + 0.5)
        inside = (percent >= 0) & (percent <= 100)
        cells[inside] = percent[inside].astype(np.int8)
        return cells
    occupied = occ > meta.occupied_thresh
    free = ~occupied & (occ < meta.free_thresh)
    cells[occupied] = OccupancyGrid.OCCUPIED
    cells[free] = OccupancyGrid.FREE
    if meta.mode == "scale":
        between = ~occupied & ~free
        ratio = (occ - meta.free_thresh) / (meta.occupied_thresh - meta.free_thresh)
        cells[between] = np.rint(ratio[between] * 100.0).astype(np.int8)
        if alpha is not None:
            cells[alpha < 1.0] = OccupancyGrid.UNKNOWN
    return cells


def frame_of_run_beside(yaml_path: Path) -> str | None:
    """The `frame` of the summary.json of the `orchard-map` run whose folder holds the map, if any
    (maps saved before the YAML carried its frame)."""
    import json

    try:
        frame = json.loads((yaml_path.parent / "summary.json").read_text()).get("frame")
    except (OSError, ValueError, AttributeError):
        return None
    return frame if isinstance(frame, str) and frame else None


def load_map(yaml_path: str | Path, frame: str | None = None) -> OccupancyGrid:
    """Load a map_server map (YAML + pgm/png/bmp image) into an OccupancyGrid in `frame`; by default
    the YAML's `frame`, else that of the `orchard-map` run beside it, else "map".

    Row 0 of the grid is the lowest y, so the image (top row first) is flipped. The origin yaw is
    ignored, as Nav2 does; read it with `read_map_metadata` when it matters.
    """
    meta = read_map_metadata(yaml_path)
    if meta.origin_yaw_rad != 0.0:
        warnings.warn(
            f"map {yaml_path}: origin yaw {meta.origin_yaw_rad} rad is ignored, as Nav2 ignores it", stacklevel=2
        )
    image, full_scale = read_image(meta.image_path)
    cells = pixels_to_cells(image, meta, full_scale)
    frame = frame or meta.frame or frame_of_run_beside(Path(yaml_path)) or "map"
    return OccupancyGrid(np.flipud(cells), meta.resolution_m, meta.origin_xy, frame)


def grid_to_pixels(data: np.ndarray) -> np.ndarray:
    """(H, W) int8 cells -> (H, W) uint8 trinary pixels (same row order)."""
    data = np.asarray(data)
    free_max = int(np.rint(SAVE_FREE_THRESH * 100.0))
    occupied_min = int(np.rint(SAVE_OCCUPIED_THRESH * 100.0))
    known = (data >= 0) & (data <= 100)
    pixels = np.full(data.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    pixels[known & (data <= free_max)] = FREE_PIXEL
    pixels[known & (data >= occupied_min)] = OCCUPIED_PIXEL
    return pixels


def map_yaml_text(image_name: str, grid: OccupancyGrid) -> str:
    """The YAML a saved map carries; floats in their shortest exact form; `frame` when not "map"."""
    x, y = grid.origin_xy
    frame = f"frame: {grid.frame}\n" if grid.frame and grid.frame != "map" else ""
    return (
        f"image: {image_name}\n"
        f"mode: trinary\n"
        f"resolution: {float(grid.resolution_m)!r}\n"
        f"origin: [{float(x)!r}, {float(y)!r}, 0.0]\n"
        f"negate: 0\n"
        f"occupied_thresh: {SAVE_OCCUPIED_THRESH!r}\n"
        f"free_thresh: {SAVE_FREE_THRESH!r}\n"
        f"{frame}"
    )


def save_map(grid: OccupancyGrid, yaml_path: str | Path) -> None:
    """Write `grid` as `<yaml_path>` plus a pgm of the same stem beside it (trinary, yaw 0)."""
    import cv2

    yaml_path = Path(yaml_path)
    if yaml_path.suffix.lower() not in (".yaml", ".yml"):
        raise MapFileError(f"map file name must end in .yaml, got {yaml_path}")
    if not yaml_path.parent.is_dir():
        raise MapFileError(f"cannot save map: folder {yaml_path.parent} does not exist")
    if 0 in grid.data.shape:
        raise MapFileError(f"cannot save an empty map of shape {grid.data.shape} to {yaml_path}")
    image_path = yaml_path.with_suffix(".pgm")
    pixels = np.ascontiguousarray(np.flipud(grid_to_pixels(grid.data)))
    ok, encoded = cv2.imencode(".pgm", pixels, [cv2.IMWRITE_PXM_BINARY, 1])
    if not ok:
        raise MapFileError(f"cannot encode map image for {image_path}")
    # each file whole or not at all: a full disk leaves no cut image that loads as a smaller map
    with written_atomically(image_path, MapFileError) as tmp:
        tmp.write_bytes(encoded.tobytes())
    with written_atomically(yaml_path, MapFileError) as tmp:
        tmp.write_text(map_yaml_text(image_path.name, grid))
