"""slam.sensor_model: the likelihood field's compiled look-ups agree with its numpy cells."""

import numpy as np

from datasets.records import OccupancyGrid
from slam.motion_model import compose
from slam.particle_filter import BeamScan, ParticleFilter
from slam.sensor_model import LikelihoodField


def _grid(rng) -> OccupancyGrid:
    data = np.zeros((60, 80), dtype=np.int8)
    data[rng.integers(0, 60, 150), rng.integers(0, 80, 150)] = 100
    return OccupancyGrid(data, 0.05, (-1.3, 0.7))


def test_the_explained_fraction_is_the_share_of_cells_within_the_distance_to_the_bit():
    rng = np.random.default_rng(5)
    field = LikelihoodField(_grid(rng), 0.95, 0.05, 0.2, 2.0, 20.0)
    for _ in range(200):
        pose = np.array([rng.uniform(-2.0, 4.0), rng.uniform(0.0, 4.0), rng.uniform(-np.pi, np.pi)])
        ends = rng.normal(size=(int(rng.integers(1, 90)), 2)) * 2.0   # some off the map: clipped
        dist_m = float(rng.choice([0.1, 0.15, 0.3]))                   # not float32 numbers
        flat = field.cells(pose[None, :], ends)[0]
        assert field.explained_fraction(pose, ends, dist_m) == float(np.mean(field.dist_flat_m[flat] <= dist_m))


def test_the_beams_end_points_are_the_sensor_pose_composed_with_each_beam_to_the_bit():
    rng = np.random.default_rng(6)
    pf = ParticleFilter(_grid(rng))
    for _ in range(50):
        angles = np.sort(rng.uniform(-np.pi, np.pi, 100))
        ranges = np.where(rng.random(100) < 0.1, np.inf, rng.uniform(0.05, 12.0, 100))
        sensor = np.array([rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi)])
        r, a, ends, _ = pf._beams(BeamScan(0, ranges, angles, sensor, 0.1, 10.0))
        want = compose(np.broadcast_to(sensor, (len(r), 3)),
                       np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)]))[:, :2]
        np.testing.assert_array_equal(ends, want)
