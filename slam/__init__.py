"""Where am I: IMU preintegration, LiDAR-inertial odometry, factor-graph backend, localisation,
and the map-building pipeline that chains odometry and mapping."""

__all__ = ["run_odometry", "OdometryResult"]


def __getattr__(name: str):
    # Imported on first use, so that `orchard-odometry --help` does not load numpy and scipy.
    if name in __all__:
        from slam import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'slam' has no attribute {name!r}")
