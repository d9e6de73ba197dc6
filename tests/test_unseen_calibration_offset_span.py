"""orchard-odometry --calibration whose time_offset_s moves every IMU sample off the scans names the
offset as the cause, not the bag: the bag has IMU messages, the calibration shifted them away."""

import pytest
import yaml

from slam.errors import NoImuDataError
from slam.pipeline import run_odometry


@pytest.fixture(scope="module")
def bag():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)


def _calibration(tmp_path, offset_s):
    path = tmp_path / "cal.yaml"
    path.write_text(yaml.safe_dump({"T_lidar_imu": {"xyz": [0.0, 0.0, 0.0], "q_xyzw": [0.0, 0.0, 0.0, 1.0]},
                                    "time_offset_s": offset_s}))
    return path


def test_an_offset_of_1000_s_is_named_as_what_moved_the_imu_off_the_scans(tmp_path, bag):
    with pytest.raises(NoImuDataError, match=r"^no IMU messages on /imu within the LiDAR scans \([0-9.]+-[0-9.]+ s\) "
                                             r"once the calibration's time_offset_s 1000 s is added to their stamps: "
                                             r"is that offset right\?$"):
        run_odometry(bag / "bag", None, calibration=_calibration(tmp_path, 1000.0), end_s=2.0)
