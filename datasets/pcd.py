"""PCD point-cloud files (PCL's format): read ascii and binary (binary_compressed through Open3D),
write binary float32 x y z.

Writing is a header and the points in blocks; doing it here spares a command Open3D's import (about 0.6 s,
most of it the plotly/dash stack its visualisation module pulls in) just to save a map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.atomic_write import written_atomically
from datasets.errors import DatasetError

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
              ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def _pcd_header(path: Path, data: bytes) -> tuple[dict[str, list[str]], int]:
    """Header fields and the byte offset where the data start."""
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = data.find(b"\n", offset)
        if end < 0:
            raise DatasetError(f"{path}: not a PCD file (no DATA line in the header)")
        line = data[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            return header, offset
        if len(header) > 20:
            raise DatasetError(f"{path}: not a PCD file (no DATA line in the header)")


def read_pcd(path) -> np.ndarray:
    """A PCD file (ascii, binary; binary_compressed through Open3D) -> structured array (N,).

    Field names as in the file; fields with COUNT > 1 become sub-arrays.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"PCD file not found: {path}")
    data = path.read_bytes()
    header, offset = _pcd_header(path, data)
    try:
        names = header["FIELDS"]
        sizes = [int(v) for v in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(v) for v in header.get("COUNT", ["1"] * len(names))]
        points = int(header["POINTS"][0]) if "POINTS" in header else int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
        mode = header["DATA"][0].lower()
    except (KeyError, IndexError, ValueError):
        raise DatasetError(f"{path}: PCD header lacks FIELDS/SIZE/TYPE/POINTS") from None
    if not len(names) == len(sizes) == len(types) == len(counts):
        raise DatasetError(f"{path}: PCD header FIELDS, SIZE, TYPE and COUNT differ in length")
    try:
        dtype = np.dtype([(name, "<" + _PCD_TYPES[(t.upper(), s)], (c,) if c > 1 else ())
                          for name, s, t, c in zip(names, sizes, types, counts)])
    except KeyError:
        raise DatasetError(f"{path}: unsupported PCD field type in TYPE {types} SIZE {sizes}") from None
    if mode == "binary":
        need = points * dtype.itemsize
        if len(data) - offset < need:
            raise DatasetError(f"{path}: truncated PCD ({len(data) - offset} data bytes, {need} expected for {points} points)")
        return np.frombuffer(data, dtype=dtype, count=points, offset=offset).copy()
    if mode == "ascii":
        try:
            table = np.loadtxt(data[offset:].decode("ascii").splitlines(), ndmin=2)
        except ValueError as exc:
            raise DatasetError(f"{path}: bad ascii PCD data ({exc})") from None
        if table.shape[0] != points or table.shape[1] != sum(counts):
            raise DatasetError(f"{path}: ascii PCD has {table.shape[0]}x{table.shape[1]} values, header says "
                               f"{points}x{sum(counts)}")
        out = np.zeros(points, dtype)
        column = 0
        for name, count in zip(names, counts):
            out[name] = table[:, column:column + count].reshape(out[name].shape)
            column += count
        return out
    if mode == "binary_compressed":
        return _read_pcd_open3d(path)
    raise DatasetError(f"{path}: unknown PCD DATA mode '{mode}'")


def _read_pcd_open3d(path: Path) -> np.ndarray:
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(str(path))
    xyz = np.asarray(cloud.points)
    if xyz.shape[0] == 0:
        raise DatasetError(f"{path}: Open3D read no points from this compressed PCD")
    out = np.zeros(xyz.shape[0], [("x", "f8"), ("y", "f8"), ("z", "f8")])
    out["x"], out["y"], out["z"] = xyz.T
    return out


def write_pcd(path, points: np.ndarray, block: int = 65536) -> None:
    """(N, 3) points -> binary PCD with float32 fields x y z (what PCL, Open3D and CloudCompare read).

    Converted and written `block` points at a time, so that a map of any size costs the file's
    buffer and one block's float32 copy beyond the points themselves. Written whole or not at all
    (`written_atomically`): a full disk leaves no cut map and says 'cannot write PATH: CAUSE'."""
    points = np.asarray(points).reshape(-1, 3)
    n = len(points)
    header = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
              f"COUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n")
    with written_atomically(path) as tmp, open(tmp, "wb") as f:
        f.write(header.encode("ascii"))
        for start in range(0, n, block):
            # through float64 as a whole-array conversion would go: the same rounding for any input type
            f.write(np.asarray(points[start:start + block], dtype=np.float64).astype("<f4").tobytes())
