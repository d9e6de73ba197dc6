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


def _on_its_side(config: BackendConfig, T_body_base=None) -> Backend:
    backend = Backend(config, None, T_body_base)
    backend.lidar_on_its_side = True
    return backend


def test_with_a_lidar_on_its_side_the_wheel_factor_takes_the_bases_sideways_sigma():
    c = BackendConfig(odom_translation_sigma_m=0.002, odom_translation_sigma_per_m=0.05, odom_rotation_sigma_rad=0.001,
                      odom_rotation_sigma_per_m=0.01, odom_rotation_sigma_per_rad=0.1, odom_lateral_sigma_m=0.0005,
                      odom_lateral_sigma_per_m=0.01)
    step = _on_its_side(c).wheel_sigmas(from_xyz_rpy(x=0.3, y=0.4, yaw=0.2))  # 0.5 m, 0.2 rad
    np.testing.assert_allclose(step[:3], 0.001 + 0.01 * 0.5 + 0.1 * 0.2, rtol=1e-12)
    np.testing.assert_allclose(step[[3, 5]], 0.002 + 0.05 * 0.5, rtol=1e-12)
    assert step[4] == pytest.approx(0.0005 + 0.01 * 0.5, rel=1e-12)  # the base's y: a floor and a share of the distance
    # an upright mount keeps the along-track sigma sideways, unless every mount is asked for
    np.testing.assert_allclose(Backend(c, None).wheel_sigmas(from_xyz_rpy(x=0.3, y=0.4, yaw=0.2))[3:], 0.002 + 0.05 * 0.5)
    every = Backend(BackendConfig(odom_lateral_mounts="all"), None)
    assert every.wheel_sigmas(np.eye(4))[4] == pytest.approx(BackendConfig().odom_lateral_sigma_m, rel=1e-12)


def test_the_sideways_sigma_lies_along_the_bases_y_axis_in_the_body_frame():
    # An IMU yawed 90 deg on the base (the simulator's IMU on an upright LiDAR): its x axis is the
    # base's y, so the body increment's x translation takes the sideways sigma, its y the along-track one.
    c = BackendConfig()
    T_body_base = from_xyz_rpy(yaw=-math.pi / 2)  # the base in the IMU frame
    increment = from_xyz_rpy(y=-0.1)  # 0.1 m forward, seen from the IMU
    sigmas = _on_its_side(c).wheel_sigmas(from_xyz_rpy(x=0.1))
    covariance = _on_its_side(c, T_body_base).wheel_noise(increment).covariance()
    np.testing.assert_allclose(np.diag(covariance)[3:], [sigmas[4] ** 2, sigmas[3] ** 2, sigmas[5] ** 2], rtol=1e-9)
    np.testing.assert_allclose(np.diag(covariance)[:3], sigmas[:3] ** 2, rtol=1e-9)
    assert sigmas[4] == pytest.approx(c.odom_lateral_sigma_m + c.odom_lateral_sigma_per_m * 0.1, rel=1e-12)
    assert sigmas[4] < sigmas[3] / 4
    # an IMU aligned with the base: the sideways sigma on the body's y
    aligned = _on_its_side(c).wheel_noise(from_xyz_rpy(x=0.1)).covariance()
    np.testing.assert_allclose(np.sqrt(np.diag(aligned)[3:]), sigmas[3:], rtol=1e-9)


def test_a_body_above_the_base_moves_sideways_with_the_bases_roll_error():
    # The IMU 0.8 m above the base: a roll error r of the base's increment moves it 0.8 r sideways
    # (the base's y), so its sideways variance is the base's plus (0.8 sigma_roll)^2, tied to the roll.
    c = BackendConfig()
    T_body_base = from_xyz_rpy(z=-0.8)
    sigmas = _on_its_side(c).wheel_sigmas(from_xyz_rpy(x=0.1))
    covariance = _on_its_side(c, T_body_base).wheel_noise(from_xyz_rpy(x=0.1)).covariance()
    assert covariance[4, 4] == pytest.approx(sigmas[4] ** 2 + (0.8 * sigmas[0]) ** 2, rel=1e-9)
    assert covariance[3, 3] == pytest.approx(sigmas[3] ** 2 + (0.8 * sigmas[1]) ** 2, rel=1e-9)
    assert covariance[5, 5] == pytest.approx(sigmas[5] ** 2, rel=1e-9)
    assert abs(covariance[0, 4]) == pytest.approx(0.8 * sigmas[0] ** 2, rel=1e-9)


def test_an_upright_mount_keeps_the_wheel_noise_it_was_tuned_with():
    backend = Backend(BackendConfig(), None, from_xyz_rpy(x=0.1, z=-0.8, yaw=-math.pi / 2))
    increment = from_xyz_rpy(y=-0.1, yaw=0.02)
    np.testing.assert_allclose(np.sqrt(np.diag(backend.wheel_noise(increment).covariance())), backend.wheel_sigmas(increment),
                               rtol=1e-12)
    assert not backend.knows_sideways_motion


@pytest.mark.parametrize("name, value, message", [
    ("odom_lateral_sigma_m", 0.0, "odom_lateral_sigma_m must be positive"),
    ("odom_lateral_sigma_per_m", -0.01, "odom_lateral_sigma_per_m must be >= 0"),
    ("odom_lateral_mounts", "upright", "odom_lateral_mounts must be sideways or all"),
])
def test_the_sideways_settings_are_checked(name, value, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        BackendConfig(**{name: value})
