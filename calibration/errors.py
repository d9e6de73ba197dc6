"""Exception types of the calibration layer (one per failure mode the command reports)."""

from datasets.errors import OrchardError


class CalibrationError(OrchardError):
    """The calibration cannot run on the given input."""


class MissingTopicError(CalibrationError):
    """The recording has no IMU or no LiDAR topic."""


class TooLittleMotionError(CalibrationError):
    """The recording does not move enough to determine anything."""


class ImuCoverageError(CalibrationError):
    """The IMU covers less of the recording than the LiDAR does."""


class ImuUnitsError(CalibrationError):
    """The IMU's accelerations are not in m/s^2 (g, cm/s^2)."""


class InitialGuessError(CalibrationError):
    """The `--initial-guess` is malformed or its rotation is not a rotation."""


class UnknownFrameError(CalibrationError):
    """A frame asked for (`--base-frame`) that /tf_static cannot join to the LiDAR."""
