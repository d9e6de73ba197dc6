"""sensor_msgs/PointField layouts as numpy structured dtypes: what the PointCloud2 reader views onto
a message's bytes and what the bag writer fills. Kept apart from datasets.pointcloud, whose compiled
decoder loads numba, so that writing a bag does not (0.4-0.5 s of the simulator's start-up).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from datasets.errors import DatasetError

_NUMPY_OF = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


@lru_cache(maxsize=64)
def point_dtype(fields: tuple, point_step: int, bigendian: bool) -> np.dtype:
    """Structured dtype of one point (itemsize = point_step) from PointField-like
    ((name, offset, datatype, count), ...); count-0, unnamed and repeated fields are skipped."""
    order = ">" if bigendian else "<"
    names, formats, offsets = [], [], []
    for name, offset, datatype, count in fields:
        if datatype not in _NUMPY_OF:
            raise DatasetError(f"PointCloud2 field '{name}' has unknown datatype {datatype}")
        if count == 0 or name in names or not name:
            continue
        fmt = np.dtype(order + _NUMPY_OF[datatype])
        if count > 1:
            fmt = np.dtype((fmt, (count,)))
        if offset + fmt.itemsize > point_step:
            raise DatasetError(
                f"PointCloud2 field '{name}' (offset {offset}, {fmt.itemsize} bytes) lies outside point_step {point_step}")
        names.append(name)
        formats.append(fmt)
        offsets.append(offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
