"""Odometry with a LiDAR pitched down (as mounted to see the ground near the robot) or rolled, with
the default settings (no setting a user must know), against the ground truth."""

import numpy as np
import pytest

from slam.pipeline import run_odometry

PITCH_RAD = 0.2
# (roll, pitch, yaw) of the LiDAR on the base and the seed of the simulated orchard bag
MOUNTS = {"pitched": ([0.0, PITCH_RAD, 0.0], 3), "rolled": ([0.2, 0.0, 0.0], 11)}


def _tilted_run(name):
    from datasets.sim import cached_run

    rpy, seed = MOUNTS[name]
    return cached_run("orchard-rows", 25.0, seed, mount={"lidar_rpy_rad": rpy})


@pytest.fixture(scope="module")
def pitched_run():
    return _tilted_run("pitched")


@pytest.fixture(scope="module", params=sorted(MOUNTS))
def tilted_result(request, tmp_path_factory):
    run = _tilted_run(request.param)
    out = tmp_path_factory.mktemp(request.param)
    return run_odometry(run / "bag", out, ground_truth=run / "ground_truth.tum")


def test_the_pitched_lidar_extrinsic_comes_from_the_bag(pitched_run):
    from datasets.bags import BagReader

    with BagReader(pitched_run / "bag") as bag:
        T = bag.static_transforms().lookup("base_link", "lidar_link")
    pitch = np.arctan2(-T[2, 0], T[0, 0])
    assert pitch == pytest.approx(PITCH_RAD, abs=1e-6)


def test_a_tilted_lidar_is_tracked_within_two_and_a_half_centimetres_ate(tilted_result):
    # The rings a tilted LiDAR draws on the ground lie close and steep: their normals, set by the
    # range noise across the beam, pulled the robot back while it sped up from rest (pitched 0.2 rad,
    # seed 3: 0.105 m ATE with the PCA normal, 0.027 m with icp.index_delay_min_m 1.5; rolled 0.2 rad,
    # seed 11: 0.050 m); with the ground's normal on such a line (icp.line_ratio, the default) 0.017 / 0.015 m.
    assert tilted_result.mode == "lio"
    assert tilted_result.extrinsics["T_base_lidar"] == "/tf_static"
    assert tilted_result.metrics["ate"]["rmse_m"] < 0.025
    assert tilted_result.summary["resets"] == 0


def _ring_normal(line_ratio):
    """The normal the map index gives a point of one ring drawn on flat ground by a beam 25 degrees
    down from a sensor 1.15 m up, its 2 cm range noise along the beam."""
    from slam.map_index import MapIndex

    rng = np.random.default_rng(0)
    depression = np.radians(25.0)
    reach = 1.15 / np.tan(depression)
    azimuth = np.radians(np.arange(-10.0, 10.0, 0.5))
    ranges = 1.15 / np.sin(depression) + rng.normal(0.0, 0.02, len(azimuth))
    beam = np.c_[np.cos(depression) * np.cos(azimuth), np.cos(depression) * np.sin(azimuth),
                 -np.full(len(azimuth), np.sin(depression))]
    ring = ranges[:, None] * beam + [0.0, 0.0, 1.15]
    index = MapIndex(0.3, line_ratio=line_ratio)
    index.insert(ring)
    slot = index.nearest(np.array([[reach, 0.0, 0.0]]), 0.5)[1]
    return index.normals(slot, 10)[0]


def test_a_ground_ring_gets_the_ground_normal_with_a_line_ratio_and_its_noise_axis_without():
    def tilt_deg(normal):
        return np.degrees(np.arccos(min(1.0, abs(normal[2]))))

    assert tilt_deg(_ring_normal(0.0)) > 10.0  # across the beam: towards the sensor (16.6 degrees here)
    assert tilt_deg(_ring_normal(0.02)) < 1.0  # nearest the vertical across the ring (0.4: its noise tilts it)
