"""The map's spatial hash finds what a KD-tree finds."""

import numpy as np
from scipy.spatial import cKDTree

from slam.point_grid import PointGrid


def _cloud(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-15.0, 15.0, (n, 3))
    pts[:, 2] *= 0.1
    return pts, rng


def test_nearest_matches_a_kd_tree_within_the_radius_and_reports_none_beyond():
    pts, rng = _cloud()
    queries = rng.uniform(-16.0, 16.0, (2000, 3))
    grid, tree = PointGrid(pts, 0.3), cKDTree(pts)
    for radius_m in (0.1, 0.5, 1.2):
        dist, idx = grid.nearest(queries, radius_m)
        ref_dist, ref_idx = tree.query(queries, k=1, distance_upper_bound=radius_m)
        found = np.isfinite(ref_dist)
        np.testing.assert_array_equal(np.isfinite(dist), found)
        np.testing.assert_array_equal(idx, ref_idx)
        np.testing.assert_allclose(dist[found], ref_dist[found], atol=1e-12)
        assert 0 < found.sum() < len(queries)


def test_k_nearest_matches_a_kd_tree_when_the_neighbours_lie_within_reach():
    pts, _ = _cloud(60000)
    which = np.arange(0, len(pts), 13)
    grid = PointGrid(pts, 0.3)
    dist, ref = cKDTree(pts).query(pts[which], k=10)
    within = dist[:, -1] < 0.6
    got = grid.k_nearest(which, 10, 0.6)
    assert within.mean() > 0.9
    np.testing.assert_array_equal(np.sort(got[within], axis=1), np.sort(ref[within], axis=1))


def test_normals_of_a_tilted_plane_are_its_normal():
    rng = np.random.default_rng(1)
    uv = rng.uniform(-3.0, 3.0, (5000, 2))
    normal = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    u = np.cross(normal, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    pts = uv[:, :1] * u + uv[:, 1:] * v + np.array([2.0, -1.0, 0.5])
    normals = PointGrid(pts, 0.3).normals(np.arange(0, 5000, 50), 10, 0.3)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    assert np.abs(normals @ normal).min() > 0.999


def test_normals_are_the_smallest_principal_axes_lapack_finds_even_for_lines_and_noise():
    rng = np.random.default_rng(2)
    line = np.column_stack([rng.uniform(-2, 2, 300), np.zeros(300), np.zeros(300)]) + rng.normal(0, 1e-3, (300, 3))
    blob = rng.normal(0, 0.2, (3000, 3))
    for pts, angle_tol_deg in ((blob, 0.01), (line, None)):
        grid = PointGrid(pts, 0.3)
        which = np.arange(0, len(pts), 7)
        got = grid.normals(which, 10, 0.3)
        nn = grid.k_nearest(which, 10, 0.3)
        cov = np.einsum("qki,qkj->qij", pts[nn] - pts[nn].mean(axis=1, keepdims=True),
                        pts[nn] - pts[nn].mean(axis=1, keepdims=True))
        w, v = np.linalg.eigh(cov)
        np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-9)
        # got is an eigenvector of the smallest eigenvalue: its Rayleigh quotient is that eigenvalue.
        rayleigh = np.einsum("qi,qij,qj->q", got, cov, got)
        np.testing.assert_allclose(rayleigh, w[:, 0], atol=1e-9 * w[:, 2].max())
        if angle_tol_deg is not None:  # distinct eigenvalues: the same axis up to sign
            cos = np.abs(np.einsum("qi,qi->q", got, v[:, :, 0]))
            assert np.degrees(np.arccos(np.clip(cos.min(), -1, 1))) < angle_tol_deg


def test_voxel_subsample_keeps_the_first_point_of_each_voxel_as_kiss_icp_does():
    from kiss_icp.pybind import kiss_icp_pybind as kp

    from slam.point_grid import voxel_subsample

    pts, _ = _cloud(30000, seed=3)
    keep = voxel_subsample(pts, 0.5)
    ref = np.asarray(kp._voxel_down_sample(kp._Vector3dVector(pts), 0.5))
    assert np.all(np.diff(keep) > 0)
    np.testing.assert_array_equal(np.sort(pts[keep].view("f8,f8,f8"), axis=0), np.sort(ref.view("f8,f8,f8"), axis=0))
    assert len(np.unique(np.floor(pts[keep] / 0.5), axis=0)) == len(keep)
