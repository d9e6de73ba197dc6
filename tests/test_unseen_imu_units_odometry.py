"""orchard-odometry on an IMU whose accelerations are in g instead of m/s^2. Before, the static
start took the missing 8.8 m/s^2 for an accelerometer bias, the smoother reset on it at every scan
(55 resets of 60 scans, 'implausible IMU bias'), and the run ended with exit 0, ATE 11.6 -> 30.3
mm and no warning. Now a static start whose specific force is not within half of g is refused in
one line that names the likely cause."""

import dataclasses

import numpy as np
import pytest
from typer.testing import CliRunner

from slam.config import ImuConfig
from slam.errors import ImuUnitsError
from slam.initialization import initialise
from tests.conftest import copy_sim_bag

rng = np.random.default_rng(0)


def at_rest(accel_mps2):
    return rng.normal(0, 1e-3, (100, 3)), np.asarray(accel_mps2) + rng.normal(0, 1e-2, (100, 3))


@pytest.mark.parametrize("accel", [(0.0, 0.0, 1.0), (0.02, 0.01, 981.0)])
def test_a_static_start_in_other_units_than_m_per_s2_is_refused(accel):
    with pytest.raises(ImuUnitsError) as err:
        initialise(*at_rest(accel), ImuConfig())
    norm = np.linalg.norm(accel)
    assert str(err.value) == (f"the IMU's specific force at rest is {norm:.2f} m/s^2, not about 9.81: accelerations "
                              "in g or another unit instead of m/s^2? (use_imu: false runs LiDAR-only)")


def test_a_static_start_with_an_accelerometer_offset_still_starts():
    init = initialise(*at_rest((0.3, -0.2, 10.4)), ImuConfig())
    assert init.static and np.linalg.norm(init.accel_bias_mps2) == pytest.approx(10.4 - 9.80665, abs=0.05)


def test_orchard_odometry_names_it(tmp_path):
    from datasets.sim import cached_run
    from slam.cli import odometry_app

    def in_g(topic, record):
        if topic == "/imu":
            record = dataclasses.replace(record, accel=record.accel / 9.80665)
        return [(topic, record)]

    bag = copy_sim_bag(cached_run("orchard-rows", 20.0, 0) / "bag", tmp_path / "bag", in_g)
    result = CliRunner().invoke(odometry_app, [str(bag), "--end", "3", "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        "orchard-odometry: error: the IMU's specific force at rest is 1.00 m/s^2, not about 9.81: accelerations "
        "in g or another unit instead of m/s^2? (use_imu: false runs LiDAR-only)")
