"""Map files of fine maps (a 1 mm map of a 50 m block holds 2.5e9 cells) read and written in
blocks of rows, and the check that one fits in memory before it is read.

`datasets.map_io` converts a whole image through float64 colour channels (some 40 bytes a cell)
and encodes a whole copy to write one; here the same per-pixel rules run block by block, so a
map takes its int8 cells and one image's bytes. The files are those of `datasets.map_io`, to the byte.
"""

from __future__ import annotations

import math
import struct
import warnings
from pathlib import Path

import numpy as np

from datasets import map_io
from datasets.atomic_write import written_atomically
from datasets.errors import MapFileError
from datasets.memory import available_bytes
from datasets.records import OccupancyGrid
from mapping.errors import MappingError

BLOCK_ROWS = 512
# Maps above this many cells are read and written in blocks (smaller ones as always): map_io's
# whole-image conversion holds some 40 bytes a cell (a 16M-cell map peaked at 913 MB, 340 MB in blocks).
LARGE_MAP_CELLS = 1 << 22
# Peak bytes per cell of cleaning a map (the cells read, those cleaned, their copy returned, masks):
# 3.0 measured on a 0.001 m map of 1.8e9 cells (5.3 GB); evidence beside it (hit counts) adds its own.
CLEAN_BYTES_PER_CELL = 3.5
EVIDENCE_BYTES_PER_CELL = 5.0
FIXED_BYTES = 600 << 20  # the interpreter, its libraries and the tiles' labels
DECODER_MAX_PIXELS = 1 << 30  # OpenCV's CV_IO_MAX_IMAGE_PIXELS


def image_size_px(path: Path) -> tuple[int, int] | None:
    """(height, width) from a PGM/PPM or PNG header without decoding the image; None for other
    formats or a header that does not read."""
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError:
        return None
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        width, height = struct.unpack(">II", head[16:24])
        return int(height), int(width)
    if head[:2] in (b"P5", b"P6", b"P2", b"P3"):
        fields = b" ".join(line.split(b"#", 1)[0] for line in head[2:].splitlines()).split()
        if len(fields) >= 2 and fields[0].isdigit() and fields[1].isdigit():
            return int(fields[1]), int(fields[0])
    return None


def _gb(n: float) -> str:
    return f"{n / 1e9:.1f} GB"


def refuse_map_too_large(map_yaml: Path, with_evidence: bool) -> None:
    """A map whose cleaning would not fit in memory is refused before its image is read, with its
    size and the resolution that would fit."""
    meta = map_io.read_map_metadata(map_yaml)
    size = image_size_px(meta.image_path)
    room = available_bytes()
    if size is None:
        return
    cells = size[0] * size[1]
    per_cell = CLEAN_BYTES_PER_CELL + (EVIDENCE_BYTES_PER_CELL if with_evidence else 0.0)
    need = per_cell * cells + FIXED_BYTES
    if need <= room:
        return
    fits = meta.resolution_m * math.sqrt(need / max(room - FIXED_BYTES, 1))
    raise MappingError(f"map {map_yaml}: {size[1]} x {size[0]} cells at {meta.resolution_m:g} m ({cells:.2g} cells) "
                       f"needs about {_gb(need)} to clean, {_gb(room)} available: resample it to "
                       f"{_coarser(fits)} m or coarser")


def _coarser(resolution_m: float) -> str:
    """A round resolution at least `resolution_m`: 1, 2 or 5 times a power of ten."""
    power = 10.0 ** math.floor(math.log10(resolution_m))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= resolution_m * (1 - 1e-9))
    return f"{step:g}"


def _binary_pgm(path: Path) -> tuple[np.ndarray, float] | None:
    """The pixels of a binary PGM (P5) mapped from the file as they are stored (OpenCV decodes no
    more than 2^30 pixels and would hold a decoded copy), and its maxval; None for other files."""
    with open(path, "rb") as f:
        head = f.read(4096)
    if head[:2] != b"P5":
        return None
    fields, i = [], 2
    while len(fields) < 3 and i < len(head):  # width, height, maxval; '#' comments to the line's end
        if head[i:i + 1].isspace():
            i += 1
        elif head[i:i + 1] == b"#":
            i = head.find(b"\n", i) if head.find(b"\n", i) >= 0 else len(head)
        else:
            j = i
            while j < len(head) and not head[j:j + 1].isspace() and head[j:j + 1] != b"#":
                j += 1
            fields.append(head[i:j])
            i = j
    if len(fields) < 3 or not all(f.isdigit() for f in fields) or i >= len(head):
        return None
    width, height, maxval = (int(f) for f in fields)
    dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
    if not 0 < maxval < 65536 or path.stat().st_size < i + 1 + width * height * dtype.itemsize:
        return None
    return np.memmap(path, dtype, "r", offset=i + 1, shape=(height, width)), float(maxval)


def load_map_in_blocks(yaml_path: Path) -> OccupancyGrid:
    """`datasets.map_io.load_map`, the pixels converted BLOCK_ROWS rows at a time."""
    meta = map_io.read_map_metadata(yaml_path)
    if meta.origin_yaw_rad != 0.0:
        warnings.warn(f"map {yaml_path}: origin yaw {meta.origin_yaw_rad} rad is ignored, as Nav2 ignores it",
                      stacklevel=2)
    pgm = _binary_pgm(meta.image_path) if meta.image_path.is_file() else None
    size = image_size_px(meta.image_path)
    if pgm is None and size is not None and size[0] * size[1] > DECODER_MAX_PIXELS:
        raise MappingError(f"map image {meta.image_path}: {size[1]} x {size[0]} pixels, more than OpenCV decodes "
                           f"({DECODER_MAX_PIXELS:.3g}): save it as a binary PGM (P5), which is read as stored")
    image, full_scale = pgm or map_io.read_image(meta.image_path)
    h = image.shape[0]
    cells = np.empty(image.shape[:2], np.int8)
    # A grey pixel's cell depends on its value alone: the rules run once per value, then a look-up.
    values = np.dtype(image.dtype).newbyteorder("=")
    lut = None if image.ndim != 2 else map_io.pixels_to_cells(
        np.arange(np.iinfo(values).max + 1, dtype=values)[None, :], meta, full_scale)[0]
    for r0 in range(0, h, BLOCK_ROWS):  # image rows r0..r1 are grid rows h - r1 .. h - r0, flipped
        r1 = min(r0 + BLOCK_ROWS, h)
        block = map_io.pixels_to_cells(image[r0:r1], meta, full_scale) if lut is None else lut[image[r0:r1]]
        cells[h - r1:h - r0] = block[::-1]
    del image, pgm  # the file's pages go before the grid takes its copy
    frame = meta.frame or map_io.frame_of_run_beside(Path(yaml_path)) or "map"
    return OccupancyGrid(cells, meta.resolution_m, meta.origin_xy, frame)


def save_map_in_blocks(grid: OccupancyGrid, yaml_path: Path) -> None:
    """`datasets.map_io.save_map`, the image encoded and written BLOCK_ROWS rows at a time (the
    binary PGM that OpenCV writes: its header, then the rows top first)."""
    yaml_path = Path(yaml_path)
    if yaml_path.suffix.lower() not in (".yaml", ".yml"):
        raise MapFileError(f"map file name must end in .yaml, got {yaml_path}")
    if not yaml_path.parent.is_dir():
        raise MapFileError(f"cannot save map: folder {yaml_path.parent} does not exist")
    h, w = grid.shape
    if h == 0 or w == 0:
        raise MapFileError(f"cannot save an empty map of shape {grid.data.shape} to {yaml_path}")
    image_path = yaml_path.with_suffix(".pgm")
    with written_atomically(image_path, MapFileError) as tmp:
        with open(tmp, "wb") as f:
            f.write(f"P5\n{w} {h}\n255\n".encode())
            for r1 in range(h, 0, -BLOCK_ROWS):  # the top image row is the last grid row
                r0 = max(r1 - BLOCK_ROWS, 0)
                f.write(np.ascontiguousarray(map_io.grid_to_pixels(grid.data[r0:r1])[::-1]).data)
    with written_atomically(yaml_path, MapFileError) as tmp:
        tmp.write_text(map_io.map_yaml_text(image_path.name, grid))


def thumbnail(grid: OccupancyGrid, max_side_px: int) -> OccupancyGrid:
    """The grid at whole multiples of its resolution, at most `max_side_px` cells a side, each cell
    occupied where any of its cells is, else free where any is (thin walls stay in sight);
    the grid itself when it is that small."""
    k = -(-max(grid.shape) // max_side_px)
    if k <= 1:
        return grid
    from mapping.working_grid import WorkingGrid

    work = WorkingGrid(np.ascontiguousarray(grid.data), k, grid)
    return work.as_grid(work.classes())
