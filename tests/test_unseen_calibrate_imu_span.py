"""orchard-calibrate on a bag whose IMU starts 10 s after the LiDAR or stops 10 s before it (the 40 s
calibration scenario, seed 31, its first or last 10 s of /imu removed): before, 'the IMU on /imu covers
29.9 s of the 39.9 s of /points (75 %, needs 95 %): record the IMU for the whole drive', exit 1, with
30 s of both in the bag and no option to cut it. Now it says so and calibrates on the overlap, as it
does with --trajectory poses that outlast the IMU; only an IMU that covers none of the drive is refused.
On the seed-31 bag, against the truth (rotation deg x/y/z, lever arm cm x/y): whole bag -0.14 / 0.19 / -0.28,
-0.40 / -0.43; IMU from 10 s -0.06 / 0.16 / -0.38, -0.45 / -0.27; IMU to 30 s -0.13 / 0.13 / 0.10, -0.72 / -0.67;
all within 1.5 sigma (0.09-0.35 deg, 1.6-2.5 cm)."""

import numpy as np
import pytest

from calibration.config import CalibrationConfig
from calibration.inputs import load
from test_calibration_inputs import _bag


@pytest.mark.parametrize("imu_s, words", [((1.0, 4.0), "2.9 s of the 3.9 s of /points (74 %): only those (1.0-3.9 s"),
                                          ((0.0, 3.0), "3.0 s of the 3.9 s of /points (77 %): only those (0.0-3.0 s")])
def test_an_imu_that_starts_late_or_stops_early_is_said_and_the_overlap_used(tmp_path, imu_s, words):
    bag = _bag(tmp_path / "b", lidar_s=(0.0, 4.0), imu_s=imu_s)
    with pytest.warns(UserWarning) as caught:
        inputs = load(bag, CalibrationConfig(odometry_processes=1))
    assert [str(w.message) for w in caught if "IMU" in str(w.message)] == [
        f"the IMU on /imu covers {words} after its first pose) are calibrated on"]
    t = inputs.poses.t_s
    assert t[0] >= inputs.imu.t_s[0] and t[-1] <= inputs.imu.t_s[-1] and len(t) < 40

