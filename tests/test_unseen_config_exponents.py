"""Numbers written with an exponent but no decimal point (1e-4, 5E3) are numbers in a config file.

YAML 1.1, which PyYAML reads, only takes `1.0e-4` as a float and hands `1e-4` over as a string;
YAML 1.2 and every person writing a noise density read both as the same number.
"""

import pytest

from datasets.config import load_config
from datasets.errors import ConfigError
from datasets.sim.config import SimConfig
from slam.config import OdometryConfig


def _write(tmp_path, text):
    path = tmp_path / "config.yaml"
    path.write_text(text)
    return path


def test_a_sim_noise_density_written_1e_minus_4_is_read_as_the_number(tmp_path):
    cfg = load_config(SimConfig, _write(tmp_path, "imu:\n  gyro_noise_density: 1e-4\n  accel_noise_density: 2E-3\n"))
    assert cfg.imu.gyro_noise_density == pytest.approx(1e-4, rel=0, abs=0)
    assert cfg.imu.accel_noise_density == pytest.approx(2e-3, rel=0, abs=0)


def test_an_odometry_setting_written_with_an_exponent_is_read_as_the_number(tmp_path):
    cfg = load_config(OdometryConfig, _write(tmp_path, "imu:\n  gyro_noise: 5e-3\n  gravity_mps2: 98e-1\n"))
    assert cfg.imu.gyro_noise == 5e-3
    assert cfg.imu.gravity_mps2 == 9.8


def test_words_are_still_refused_where_a_number_belongs(tmp_path):
    with pytest.raises(ConfigError, match=r"setting 'imu.gyro_noise_density' must be a number, got 'e-4'"):
        load_config(SimConfig, _write(tmp_path, "imu:\n  gyro_noise_density: e-4\n"))
