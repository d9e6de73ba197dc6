"""std_msgs/Header fields as the records carry them: frame names as tf knows them, stamps in
nanoseconds. Kept apart from datasets.pointcloud, whose compiled decoder loads numba, so that the
CDR encoders of the bag writer do not (0.15-0.3 s of the simulator's start-up)."""

from __future__ import annotations


def frame_name(frame_id: str) -> str:
    """A message's frame id as tf knows it: without the leading '/' of ROS 1 era names (tf2 strips it,
    as the static transforms read here are)."""
    return frame_id.lstrip("/")


def stamp_ns(header) -> int:
    """header.stamp as integer nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
