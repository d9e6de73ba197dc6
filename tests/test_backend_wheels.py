"""The wheel factor's noise model: a floor per interval plus shares of the distance and the turn."""

import math

import numpy as np
import pytest

from datasets.transforms import from_xyz_rpy
from slam.backend import Backend
from slam.config import BackendConfig


def test_wheel_sigmas_grow_with_the_distance_and_the_turn_of_the_increment():
    c = BackendConfig(odom_translation_sigma_m=0.002, odom_translation_sigma_per_m=0.05, odom_rotation_sigma_rad=0.001,
                      odom_rotation_sigma_per_m=0.01, odom_rotation_sigma_per_rad=0.1)
    backend = Backend(c, None)
    np.testing.assert_allclose(backend.wheel_sigmas(np.eye(4)), [0.001] * 3 + [0.002] * 3)
    step = backend.wheel_sigmas(from_xyz_rpy(x=0.3, y=0.4, yaw=0.2))  # 0.5 m, 0.2 rad
    np.testing.assert_allclose(step[:3], 0.001 + 0.01 * 0.5 + 0.1 * 0.2, rtol=1e-12)
    np.testing.assert_allclose(step[3:], 0.002 + 0.05 * 0.5, rtol=1e-12)
    # the turn is the rotation's angle, whichever its axis
    tilted = backend.wheel_sigmas(from_xyz_rpy(roll=0.1, pitch=0.1))
    angle = math.acos((np.trace(from_xyz_rpy(roll=0.1, pitch=0.1)[:3, :3]) - 1) / 2)
    assert tilted[0] == pytest.approx(0.001 + 0.1 * angle, rel=1e-12)


def test_the_wheel_noise_shares_must_not_be_negative():
    with pytest.raises(ValueError, match="odom_translation_sigma_per_m"):
        BackendConfig(odom_translation_sigma_per_m=-0.01)
