"""slam.map_index.in_range, the odometry's range filter, against the mask it replaced."""

import numpy as np

from slam.map_index import in_range


def test_in_range_keeps_the_finite_points_within_the_ranges_with_their_stamps_in_order():
    rng = np.random.default_rng(5)
    points = rng.normal(0, 30, (5000, 3))
    points[:10] = np.nan
    points[10:20, 1] = np.inf
    points[20] = [1.0, 0.0, 0.0]   # on the lower bound: kept
    points[21] = [0.0, 60.0, 0.0]  # on the upper bound: kept
    stamps = np.arange(5000, dtype=np.int64) * 1000
    kept, kept_stamps = in_range(points, stamps, 1.0, 60.0)
    r2 = np.einsum("ij,ij->i", points, points)
    ok = np.isfinite(r2) & (r2 >= 1.0) & (r2 <= 3600.0)
    np.testing.assert_array_equal(kept, points[ok])
    np.testing.assert_array_equal(kept_stamps, stamps[ok])
    assert 20 * 1000 in kept_stamps and 21 * 1000 in kept_stamps
    assert 0 < len(kept) < len(points) - 20
