"""How are my sensors mounted: LiDAR-IMU extrinsic rotation, translation and time offset.

    result = calibrate("recording.bag", "out/")        # CalibrationResult; writes calibration.yaml & co.
    result.estimate.T_lidar_imu, result.estimate.time_offset_s, result.summary["sigma"]

Modules in the order of the method: `inputs` (IMU, the other sensor's poses, the prior), `deskew_lag`
(the LiDAR odometry's poses, which trail each change of the turn rate, back at the sweep ends), `time_offset`
(rate-magnitude correlation), `gyro` (integration over intervals), `rotation` (hand-eye with gyro
bias and offset), `translation` (lever arm, accelerometer bias, gravity from second differences),
`joint` (both together), `sandwich` (information from errors that are correlated and largest in the
turns), `observability` (sigmas, unobservable directions, checklist), `estimate`
(the steps), `pipeline` and `outputs` (files), `cli`.
"""

__all__ = ["calibrate", "CalibrationResult"]


def __getattr__(name: str):
    # Imported on first use, so that `orchard-calibrate --help` stays fast.
    if name in __all__:
        from calibration import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'calibration' has no attribute {name!r}")
