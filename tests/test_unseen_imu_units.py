"""An IMU whose accelerations are in g instead of m/s^2 (some drivers publish them so). Before,
orchard-info said 'gravity on +z (1.00 m/s^2), as REP-145 expects', as if all were well. Now the
gravity line says the magnitude is not g's and names the likely cause."""

import numpy as np
import pytest

from datasets.messages import gravity_check


@pytest.mark.parametrize("accel, line", [
    ((0.0, 0.0, 1.0), "gravity on +z (1.00 m/s^2), not about 9.81 m/s^2: accelerations in g or another unit "
                      "instead of m/s^2?"),
    ((-1.0, 0.0, 0.0), "gravity on -x (1.00 m/s^2), not about 9.81 m/s^2: accelerations in g or another unit "
                       "instead of m/s^2?; not +z as REP-145 expects: pass the IMU rotation explicitly"),
    ((0.0, 0.0, 981.0), "gravity on +z (981.00 m/s^2), not about 9.81 m/s^2: accelerations in g or another unit "
                        "instead of m/s^2?"),
])
def test_an_accelerometer_in_other_units_is_said_to_be(accel, line):
    check = gravity_check(np.tile(accel, (50, 1)))
    assert check.describe() == line and not check.si_units


@pytest.mark.parametrize("accel, line", [
    ((0.0, 0.0, 10.62), "gravity on +z (10.62 m/s^2), as REP-145 expects"),  # the shared Ouster bag's
    ((0.0, 9.79, 0.0), "gravity on +y (9.79 m/s^2), not +z as REP-145 expects: pass the IMU rotation explicitly"),
])
def test_an_accelerometer_in_m_per_s2_reads_as_before(accel, line):
    check = gravity_check(np.tile(accel, (50, 1)))
    assert check.describe() == line and check.si_units


def test_orchard_info_prints_it(tmp_path):
    from tests.test_info import run_info_plain, write_sensor_bag

    path = write_sensor_bag(tmp_path / "run.bag", fmt="ros1", accel=(0.0, 0.0, 1.0))
    words = " ".join(run_info_plain(path, "200").split())
    assert "gravity on +z (1.00 m/s^2), not about 9.81 m/s^2: accelerations in g or another unit instead of m/s^2?" in words
