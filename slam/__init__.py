"""Where am I: IMU preintegration, LiDAR-inertial odometry, factor-graph backend, localisation,
and the map-building pipeline that chains odometry and mapping."""

from slam.pipeline import OdometryResult, run_odometry

__all__ = ["run_odometry", "OdometryResult"]
