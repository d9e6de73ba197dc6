"""What the live localiser publishes per processed scan: `amcl_pose` (the pose at the scan's
header stamp), `tf` (map -> odom, in the robot's own odometry frame) and, throttled, `particle_cloud`."""

from __future__ import annotations

import time

import numpy as np

from slam.localize_outputs import planar, se2_matrices


class LivePublisher:
    """The publishers of one live session; `builder` : datasets.live_codec.MessageBuilder."""

    def __init__(self, session, topics, map_frame: str, odom_frame: str, particle_cloud_hz: float, builder):
        from datasets.live_codec import POSE_ARRAY, POSE_COV_STAMPED, TFMESSAGE

        self.map_frame, self.odom_frame = map_frame, odom_frame
        self.particle_cloud_hz = particle_cloud_hz
        self._builder = builder
        self._pose = session.publisher(topics.amcl_pose, POSE_COV_STAMPED)
        self._tf = session.publisher(topics.tf, TFMESSAGE)
        self._cloud = session.publisher(topics.particle_cloud, POSE_ARRAY)
        self._last_cloud_wall = float("-inf")  # the first cloud at once, however recently the clock started

    @property
    def poses_sent(self) -> int:
        return self._pose.sent

    def pose(self, stamp_ns: int, estimate, T_odom_stamp: np.ndarray) -> np.ndarray:
        """amcl_pose of an estimate; returns its (4, 4) T_map_odom.

        T_odom_stamp : (4, 4) the odometry at the scan's header stamp."""
        T_map_odom = se2_matrices(estimate.map_to_odom)[0]
        # The pose at the scan's header stamp (the filter's is at the time the scan stands for).
        pose = planar(T_map_odom @ T_odom_stamp)
        self._pose.put_bytes(self._builder.pose_with_covariance_cdr(stamp_ns, self.map_frame, pose, estimate.covariance))
        return T_map_odom

    def tf(self, stamp_ns: int, T_map_odomraw: np.ndarray) -> None:
        """map -> odom, with odom the robot's own odometry frame (the filter's bridges its jumps)."""
        self._tf.put_bytes(self._builder.transform_cdr(self.map_frame, self.odom_frame, planar(T_map_odomraw), stamp_ns))

    def cloud(self, stamp_ns: int, particles: np.ndarray) -> None:
        """The particles (N, 3), at most `particle_cloud_hz` times a second."""
        now = time.monotonic()
        if self.particle_cloud_hz > 0 and now - self._last_cloud_wall >= 1.0 / self.particle_cloud_hz:
            self._last_cloud_wall = now
            self._cloud.put_bytes(self._builder.pose_array_cdr(stamp_ns, self.map_frame, particles))
