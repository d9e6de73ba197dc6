"""The grid's evidence beside a saved map: per-cell hit counts and the cells occupied through the
hit-share rule alone, so that cleaning a saved map later treats them as the pipeline does.

`map_evidence.npz` beside `map.yaml`: `hits` (H, W) int32 and `weak` (H, W) bool, rows in the
OccupancyGrid's order (row 0 = lowest y), the same shape as the map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.atomic_write import written_atomically
from mapping.errors import MappingError


def evidence_path(map_yaml: Path) -> Path:
    """`DIR/NAME.yaml` -> `DIR/NAME_evidence.npz`."""
    map_yaml = Path(map_yaml)
    return map_yaml.with_name(map_yaml.stem + "_evidence.npz")


_BAND_CELLS = 1 << 21  # cells converted at a time while writing (8 MB of int32)


def write_evidence(path: Path, hits: np.ndarray, weak: np.ndarray) -> None:
    """Whole or not at all (`written_atomically`): a cut file would refuse the next clean of its map.
    The file `numpy.savez_compressed` writes, its arrays converted a band of rows at a time: no
    int32 copy of a fine map's counts beside them."""
    import zipfile

    with written_atomically(path, MappingError) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
            _write_member(archive, "hits", np.asarray(hits), np.int32)
            _write_member(archive, "weak", np.asarray(weak), bool)


def _write_member(archive, name: str, array: np.ndarray, dtype) -> None:
    """`array` (H, W) as NAME.npy of `dtype` in the open zip `archive`, as `numpy.savez` writes a member."""
    from numpy.lib import format

    header = {"descr": format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False, "shape": array.shape}
    rows = max(1, _BAND_CELLS // max(array.shape[1] if array.ndim > 1 else 1, 1))
    with archive.open(name + ".npy", "w", force_zip64=True) as member:
        format.write_array_header_1_0(member, header)
        for start in range(0, array.shape[0], rows):
            member.write(memoryview(np.ascontiguousarray(array[start:start + rows], dtype=dtype)).cast("B"))


def read_evidence(path: Path, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """-> hits (H, W) int32, weak (H, W) bool; refused when they do not fit a map of `shape`."""
    try:
        with np.load(Path(path)) as data:
            hits, weak = data["hits"], data["weak"]
    except (OSError, KeyError, ValueError) as exc:
        raise MappingError(f"{path}: not a map evidence file (hits, weak): {exc}") from None
    if hits.shape != tuple(shape) or weak.shape != tuple(shape):
        raise MappingError(f"{path}: evidence of shape {list(hits.shape)} does not fit the map's {list(shape)}")
    return hits.astype(np.int32, copy=False), weak.astype(bool, copy=False)
