"""Exception types of the odometry and SLAM layer."""

from datasets.errors import DatasetError, OrchardError


class SlamError(OrchardError):
    """Odometry or SLAM cannot run on the given input."""


class NoImuDataError(SlamError):
    """The IMU topic has no messages where the LiDAR scans are."""


class ImuUnitsError(SlamError):
    """The IMU's readings are not in the units sensor_msgs/Imu prescribes (m/s^2, rad/s)."""


class EmptyScanError(SlamError):
    """A LiDAR scan has no usable points."""


class ExtrinsicsError(SlamError):
    """A sensor's mounting transform is neither given nor in the bag."""


class LocalisationError(SlamError):
    """The particle filter cannot start or continue on the given input."""


class PoseOutsideMapError(LocalisationError):
    """A pose given to the filter lies outside the map."""


class PoseInObstacleError(LocalisationError):
    """A pose given to the filter lies in an occupied cell of the map."""


class NoFreeSpaceError(LocalisationError):
    """The map has no free cell to spread particles over."""


class NotInitialisedError(LocalisationError):
    """The filter was updated before it was given an initial pose or told to localise globally."""


class PartialRunError(DatasetError):
    """A bag that stopped reading mid-stream (`cause`), after scans were registered: `result` holds the
    run up to there, written into its results folder when there is one (the message then says where)."""

    def __init__(self, message: str, cause: DatasetError, result):
        super().__init__(message)
        self.cause, self.result = cause, result
