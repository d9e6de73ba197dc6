"""A CARMEN log written as a ROS bag (LaserScan, Odometry and the transforms between them)."""

from __future__ import annotations

import numpy as np

from datasets.carmen import read_carmen
from datasets.errors import DatasetError

REAR_SCAN_TOPIC = "/rear_scan"


def carmen_to_bag(log_path, bag_path, fmt: str = "ros2", storage: str = "sqlite3") -> dict:
    """Convert a CARMEN log into a bag: `/scan` (LaserScan of the front laser, frame laser),
    `/rear_scan` (the rear laser's, frame rear_laser: RLASER, ROBOTLASER2, RAWLASER2), `/odom`
    (Odometry), `/tf` (odom -> base_link at each odometry message) and `/tf_static` (base_link ->
    each laser). Returns counts."""
    from datasets.bag_writer import BagWriter
    from datasets.records import StaticTransform

    log = read_carmen(log_path)
    if not log.scans and not log.rear_scans and not log.odometry:
        raise DatasetError(f"{log_path}: nothing to convert")
    streams = (log.scans, log.rear_scans, log.odometry)  # written in this order at equal stamps
    stamps = np.concatenate([np.array([r.stamp_ns for r in records], np.int64) for records in streams])
    kinds = np.concatenate([np.full(len(records), k, np.int8) for k, records in enumerate(streams)])
    index = np.concatenate([np.arange(len(records)) for records in streams])
    order = np.lexsort((kinds, stamps))
    with BagWriter(bag_path, fmt=fmt, storage=storage) as bag:
        static = [StaticTransform("base_link", "laser", log.T_base_laser)] if log.scans or not log.rear_scans else []
        if log.rear_scans:
            static.append(StaticTransform("base_link", "rear_laser", log.T_base_rear_laser))
        bag.write_static_transforms(static, int(stamps[order[0]]))
        for kind, i in zip(kinds[order].tolist(), index[order].tolist()):  # one message each
            if kind < 2:
                bag.write(REAR_SCAN_TOPIC if kind else "/scan", streams[kind][i])
            else:
                odom = log.odometry[i]
                bag.write("/odom", odom)
                bag.write_transforms([StaticTransform("odom", "base_link", odom.T_odom_base)], odom.stamp_ns)
    return {"scans": len(log.scans), "rear_scans": len(log.rear_scans), "odometry": len(log.odometry),
            "tf": len(log.odometry), "start_ns": int(stamps.min()), "end_ns": int(stamps.max())}
