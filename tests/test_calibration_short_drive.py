"""The lever arm of a short drive, where a few turns decide it (the 15 s calibration scenario, seed 0,
with its noise and biases: still, a spin one way, a reversal). Before, the lever arm along y came
out 0.003 m against a truth of 0.050 with a claimed sigma of 0.008 (5.8 sigma): the spin and the
reversal disagree on it (left out, the last sixth of the windows moves it by 4.4 cm where the
covariance predicts 1.6), which the residuals' sandwich cannot see. Now the sigma is widened by
the parts' disagreement (its squared Birge ratio), and every axis is within 3 of its sigmas or
reported unobservable with that reason."""

import numpy as np
import pytest
import yaml

from calibration.config import CalibrationConfig


@pytest.fixture(scope="module")
def short_drive():
    from calibration.pipeline import calibrate
    from datasets.sim import cached_run

    folder = cached_run("calibration", 15.0, 0)
    ext = yaml.safe_load((folder / "world.yaml").read_text())["extrinsics"]
    T_true = np.linalg.inv(np.array(ext["T_base_lidar_link"])) @ np.array(ext["T_base_imu_link"])
    return calibrate(folder / "bag"), T_true


def test_every_lever_arm_axis_is_within_three_sigmas_or_unobservable(short_drive):
    result, T_true = short_drive
    sigma = result.summary["sigma"]["translation_m"]
    assert sigma[2] == "unobservable"
    for i, s in enumerate(sigma):
        if s != "unobservable":
            assert abs(result.estimate.T_lidar_imu[i, 3] - T_true[i, 3]) <= 3 * s


def test_the_lever_arms_sigma_says_the_parts_disagree(short_drive):
    result, _ = short_drive
    spread = result.estimate.observability.translation_spread_m
    assert spread is not None and np.all(spread[:2] >= 0.012) and np.isnan(spread[2])


def _observability(sigma_m: float):
    from calibration.observability import N_FULL, analyse

    return analyse(np.eye(N_FULL) / sigma_m**2, np.eye(3), CalibrationConfig())


def test_parts_that_agree_change_nothing():
    from calibration.observability import cover_translation

    obs = _observability(0.01)
    assert cover_translation(obs, 0.8, CalibrationConfig()) is obs
    assert cover_translation(obs, None, CalibrationConfig()) is obs


def test_disagreeing_parts_widen_the_observable_axes_only():
    from calibration.observability import N_FULL, analyse, cover_translation

    config = CalibrationConfig()
    H = np.eye(N_FULL) / 0.01**2
    H[9, 9] = 1.0  # the vertical lever arm unseen
    obs = analyse(H, np.eye(3), config)
    assert obs.translation.unobservable_axes == ("z",)
    covered = cover_translation(obs, 4.0, config)
    np.testing.assert_allclose(covered.translation.sigma[:2], [0.02, 0.02], rtol=1e-6)
    assert covered.translation.unobservable_axes == ("z",)
    assert "vertical lever arm" in covered.reasons()["translation_z"]
    too_wide = cover_translation(obs, 16.0, config)
    assert too_wide.translation.unobservable_axes == ("x", "y", "z")
    assert too_wide.reasons()["translation_y"].endswith("(4.0 cm 1-sigma with their disagreement)")
    assert "vertical lever arm" in too_wide.reasons()["translation_z"]
