"""orchard-odometry --calibration FILE whose time offset is missing or misspelt. Before, a file
with only T_lidar_imu, or with `time_offset: 0.01`, was read with an offset of 0 s without a word
(exit 0, the summary naming the file as the IMU's source). Now the file is refused by name: the
offset is one of the two things orchard-calibrate measures, and 0 s must be said, not assumed."""

import pytest

from slam.errors import ExtrinsicsError
from slam.extrinsics import read_calibration

POSE = "T_lidar_imu:\n  xyz: [-0.12, 0.05, -0.35]\n  q_xyzw: [0, 0, 0.7071068, 0.7071068]\n"


@pytest.mark.parametrize("extra", ["", "time_offset: 0.01\n"])
def test_a_calibration_without_time_offset_s_is_refused_by_name(tmp_path, extra):
    path = tmp_path / "cal.yaml"
    path.write_text(POSE + extra)
    with pytest.raises(ExtrinsicsError) as err:
        read_calibration(path)
    assert str(err.value) == (f"{path}: no time_offset_s (the IMU clock offset in s, added to IMU stamps; "
                              "write 0.0 where the clocks agree)")


def test_a_calibration_with_its_offset_is_read(tmp_path):
    path = tmp_path / "cal.yaml"
    path.write_text(POSE + "time_offset_s: -0.0125\n")
    cal = read_calibration(path)
    assert cal.time_offset_s == -0.0125 and abs(cal.T_lidar_imu[0, 3] + 0.12) < 1e-12
    path.write_text(POSE + "time_offset_s: 0.0\n")
    assert read_calibration(path).time_offset_s == 0.0
