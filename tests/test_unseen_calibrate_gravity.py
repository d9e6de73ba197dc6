"""orchard-calibrate on a planar drive (the 15 s calibration scenario, seed 0, with its noise and
biases), where the IMU's vertical barely turns and its vertical accelerometer bias and gravity are
one unknown. Before, the linear start split them as noise had it: gravity pointed up, the fit (which
keeps g's magnitude) stayed there and calibration.yaml said accel_bias_mps2 z = 19.37 (truth
-0.04). Now the linear start holds the bias towards 0: every axis within 0.15 m/s^2 of the truth,
gravity down."""

import numpy as np
import pytest


@pytest.fixture(scope="module")
def planar():
    from calibration.pipeline import calibrate
    from datasets.sim import cached_run

    folder = cached_run("calibration", 15.0, 0)
    truth = np.loadtxt(folder / "ground_truth_imu_biases.csv", delimiter=",", skiprows=1)[:, 4:7].mean(axis=0)
    return calibrate(folder / "bag").estimate, truth


def test_the_accelerometer_bias_of_a_planar_drive_is_near_the_truth(planar):
    est, truth = planar
    np.testing.assert_allclose(est.accel_bias_mps2, truth, atol=0.15)


def test_gravity_points_down_with_its_magnitude(planar):
    est, _ = planar
    g = est.gravity_mps2
    assert np.linalg.norm(g) == pytest.approx(9.80665, abs=1e-6) and g[2] < -9.7
