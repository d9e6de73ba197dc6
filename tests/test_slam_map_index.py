"""The map's incremental index holds what KISS-ICP's voxel map holds, finds what a KD-tree over its
points finds, and its cached normals are the ones computed afresh (with a refresh share: once that
share of their neighbours has arrived)."""

import numpy as np
from scipy.spatial import cKDTree

from slam.map_index import MapIndex, voxel_subsample


def _cloud(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-15.0, 15.0, (n, 3))
    pts[:, 2] *= 0.1
    return pts, rng


def _fresh_normals(points, queries, k=10, cell_m=0.3):
    """Reference: smallest principal axis (LAPACK) of the k nearest among the points in the 27 cells around each query."""
    tree = cKDTree(points)
    out = np.empty((len(queries), 3))
    for q, x in enumerate(queries):
        near = np.array(tree.query_ball_point(x, 2 * cell_m * np.sqrt(3)))
        c = np.floor(x / cell_m)
        near = near[np.all(np.abs(np.floor(points[near] / cell_m) - c) <= 1, axis=1)]
        d = np.linalg.norm(points[near] - x, axis=1)
        nn = points[near[np.argsort(d)[:k]]]
        out[q] = np.linalg.eigh(np.cov(nn.T))[1][:, 0]
    return out


def assert_nearest_matches_kdtree(index, stored, tree, queries, radius_m):
    """index.nearest against a KD-tree of the stored points: same hits, distances, points -> (slots, found)."""
    dist, slots = index.nearest(queries, radius_m)
    ref_dist, ref_idx = tree.query(queries, k=1, distance_upper_bound=radius_m)
    found = np.isfinite(ref_dist)
    np.testing.assert_array_equal(np.isfinite(dist), found)
    np.testing.assert_allclose(dist[found], ref_dist[found], atol=1e-12)
    np.testing.assert_array_equal(index.point(slots[found]), stored[ref_idx[found]])
    return slots, found

def test_the_index_holds_what_kiss_icps_voxel_map_holds_and_searches_one_point_per_octant():
    from kiss_icp.pybind import kiss_icp_pybind as kp

    pts, _ = _cloud()
    index = MapIndex(0.3, 8, size=16, rows=8)  # small on purpose: the table and the rows must grow several times
    kiss = kp._VoxelHashMap(voxel_size=0.3, max_distance=1e6, max_points_per_voxel=8)
    for chunk in np.array_split(pts, 7):
        index.insert(chunk)
        kiss._add_points(kp._Vector3dVector(chunk))
    theirs = np.asarray(kiss._point_cloud())
    as_rows = lambda a: np.sort(np.ascontiguousarray(a).view("f8,f8,f8"), axis=0)
    np.testing.assert_array_equal(as_rows(index.voxel_points()), as_rows(theirs))
    searchable = theirs[voxel_subsample(theirs, 0.15)]  # octants of 0.3 m cells are the 0.15 m voxels
    np.testing.assert_array_equal(as_rows(index.points()), as_rows(searchable))
    assert 10000 < len(searchable) < len(theirs)


def test_nearest_matches_a_kd_tree_within_the_radius_and_hints_change_nothing():
    pts, rng = _cloud()
    index = MapIndex(0.3)
    index.insert(pts)
    stored = index.points()
    tree = cKDTree(stored)
    queries = rng.uniform(-16.0, 16.0, (2000, 3))
    for radius_m in (0.1, 0.5, 1.2):
        slots, found = assert_nearest_matches_kdtree(index, stored, tree, queries, radius_m)
        assert np.all(slots[~found] == index.none) and 0 < found.sum() < len(queries)
        wrong_hint = np.roll(slots, 1)  # hints are only a head start, even when they are bad
        dist_h, slots_h = index.nearest(queries, radius_m, wrong_hint)
        np.testing.assert_array_equal(slots_h, slots)


def test_cached_normals_equal_fresh_ones_after_points_arrive_around_them():
    rng = np.random.default_rng(1)
    uv = rng.uniform(-3.0, 3.0, (6000, 2))
    normal = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    u = np.cross(normal, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    plane = uv[:, :1] * u + uv[:, 1:] * v + rng.normal(0, 0.01, (6000, 1)) * normal
    index = MapIndex(0.3)
    index.insert(plane[:3000])
    probe = index.points()[::40]
    slots = index.nearest(probe, 1e-9)[1]
    first = index.normals(slots, 10)
    assert np.abs(first @ normal).min() > 0.95
    index.insert(plane[3000:])  # densifies every neighbourhood: most cached normals must be recomputed
    slots = index.nearest(probe, 1e-9)[1]
    cached = index.normals(slots, 10)
    fresh = _fresh_normals(index.points(), probe)
    np.testing.assert_allclose(np.abs(np.einsum("qi,qi->q", cached, fresh)), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(cached, axis=1), 1.0, atol=1e-9)


def test_with_a_refresh_share_a_cached_normal_is_recomputed_at_the_arrival_that_completes_the_share():
    # 25 points on the plane z = 0.075, one an octant (all searchable), normals of k = 10: with
    # refresh_share 0.3 the centre point's normal absorbs 2 points arriving within its reach (above
    # the plane, on one side: they turn the fresh normal) and is recomputed, from the 10 nearest, at the 3rd.
    octants = (0.075, 0.225, 0.375, 0.525, 0.675)
    grid = np.array([[x, y, 0.075] for x in octants for y in octants])
    centre = np.array([[0.375, 0.375, 0.075]])
    tilted = np.array([[0.525, 0.375, 0.2], [0.375, 0.525, 0.2], [0.525, 0.525, 0.22]])
    index, exact = MapIndex(0.3, refresh_share=0.3), MapIndex(0.3)
    for m in (index, exact):
        m.insert(grid)
    slot = index.nearest(centre, 1e-9)[1]
    np.testing.assert_allclose(np.abs(index.normals(slot, 10)[0]), [0.0, 0.0, 1.0], atol=1e-12)
    for arrived in range(1, 4):
        for m in (index, exact):
            m.insert(tilted[arrived - 1:arrived])
        cached = index.normals(slot, 10)[0]
        fresh = exact.normals(exact.nearest(centre, 1e-9)[1], 10)[0]
        assert abs(fresh[2]) < 0.999  # the fresh normal has turned with the tilted points
        if arrived < 3:
            np.testing.assert_allclose(np.abs(cached), [0.0, 0.0, 1.0], atol=1e-12)
        else:
            np.testing.assert_array_equal(cached, fresh)


def test_with_a_refresh_share_kept_normals_stay_within_degrees_of_fresh_ones_and_as_near_the_surface():
    # A plane of 0.01 m noise: normals of 10 neighbours; 2000 points, then 2000 and 4000 more (the
    # neighbourhoods grow by about 1x and then 2x their points). With refresh_share 0.3 some cached
    # normals are kept a neighbour or two behind: within a few degrees of the fresh ones, and on
    # average as near the plane's normal as they are (the noise of 10 neighbours: ~2 degrees).
    rng = np.random.default_rng(3)
    normal = np.array([0.2, 0.1, 1.0]) / np.linalg.norm([0.2, 0.1, 1.0])
    u = np.cross(normal, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    uv = rng.uniform(-3.0, 3.0, (8000, 2))
    plane = uv[:, :1] * u + uv[:, 1:] * v + rng.normal(0, 0.01, (8000, 1)) * normal
    shared, exact = MapIndex(0.3, refresh_share=0.3), MapIndex(0.3)
    for index in (shared, exact):
        index.insert(plane[:2000])
    probe = exact.points()[::10]
    for index in (shared, exact):
        index.normals(index.nearest(probe, 1e-9)[1], 10)
    for chunk in (plane[2000:4000], plane[4000:]):
        for index in (shared, exact):
            index.insert(chunk)
        np.testing.assert_array_equal(shared.points(), exact.points())
        cached = shared.normals(shared.nearest(probe, 1e-9)[1], 10)
        fresh = exact.normals(exact.nearest(probe, 1e-9)[1], 10)
        apart_deg = np.degrees(np.arccos(np.clip(np.abs(np.einsum("qi,qi->q", cached, fresh)), 0.0, 1.0)))
        assert np.any(apart_deg > 0.1)  # some kept
        assert np.percentile(apart_deg, 95) < 3.0 and apart_deg.max() < 6.0
        off_deg = lambda n: np.degrees(np.arccos(np.clip(np.abs(n @ normal), 0.0, 1.0))).mean()
        assert off_deg(cached) < 1.1 * off_deg(fresh)
    np.testing.assert_allclose(np.abs(fresh), np.abs(_fresh_normals(exact.points(), probe)), atol=1e-9)


def test_with_a_refresh_share_a_normal_of_fewer_than_k_neighbours_is_recomputed_at_the_next_point():
    # Three points on the x axis (normal across the line), then a fourth above the middle one: the
    # neighbourhood had fewer than k = 10 points, so the one point turns the normal of the (x, z) plane
    # they now span onto its axis, y.
    index = MapIndex(0.3, refresh_share=0.5)
    index.insert(np.array([[0.05, 0.05, 0.05], [0.2, 0.05, 0.05], [0.35, 0.05, 0.05]]))
    slots = index.nearest(np.array([[0.2, 0.05, 0.05]]), 1e-9)[1]
    assert abs(index.normals(slots, 10)[0, 0]) < 1e-9
    index.insert(np.array([[0.2, 0.05, 0.25]]))
    np.testing.assert_allclose(np.abs(index.normals(slots, 10)[0]), [0.0, 1.0, 0.0], atol=1e-9)


def test_closed_form_normals_match_lapack_for_blobs_and_take_an_axis_across_lines():
    rng = np.random.default_rng(2)
    blob = rng.normal(0, 0.2, (3000, 3))
    index = MapIndex(0.3)
    index.insert(blob)
    probe = index.points()[::7]
    got = index.normals(index.nearest(probe, 1e-9)[1], 10)
    fresh = _fresh_normals(index.points(), probe)
    assert np.abs(np.einsum("qi,qi->q", got, fresh)).min() > 1 - 1e-9
    line = np.column_stack([np.linspace(-2, 2, 200), np.zeros(200), np.zeros(200)])
    index = MapIndex(0.3)
    index.insert(line)
    probe = index.points()
    got = index.normals(index.nearest(probe, 1e-9)[1], 10)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-9)
    assert np.abs(got[:, 0]).max() < 1e-9  # perpendicular to the line


def test_prune_keeps_the_cells_around_the_robot_and_their_normals():
    pts, _ = _cloud()
    index = MapIndex(0.3)
    index.insert(pts)
    probe = np.array([[1.0, 1.0, 0.0]])
    slot = index.nearest(probe, 1.0)[1]
    before = index.normals(slot, 10)
    kept = index.points()
    index.prune(np.zeros(3), 5.0)
    centres = np.floor(kept / 0.3) * 0.3 + 0.15
    inside = kept[np.linalg.norm(centres, axis=1) <= 5.0]
    assert len(index.points()) == len(inside) < len(kept)
    after = index.normals(index.nearest(probe, 1.0)[1], 10)
    np.testing.assert_array_equal(after, before)


def test_voxel_subsample_keeps_the_first_point_of_each_voxel_as_kiss_icp_does():
    from kiss_icp.pybind import kiss_icp_pybind as kp

    pts, _ = _cloud(30000, seed=3)
    keep = voxel_subsample(pts, 0.5)
    ref = np.asarray(kp._voxel_down_sample(kp._Vector3dVector(pts), 0.5))
    assert np.all(np.diff(keep) > 0)
    np.testing.assert_array_equal(np.sort(pts[keep].view("f8,f8,f8"), axis=0), np.sort(ref.view("f8,f8,f8"), axis=0))
    assert len(np.unique(np.floor(pts[keep] / 0.5), axis=0)) == len(keep)


def test_added_points_are_in_the_map_at_once_and_searchable_once_published():
    pts, _ = _cloud(5000)
    index = MapIndex(0.3)
    taken = index.add(pts)
    assert len(index.voxel_points()) == len(taken) > 0 and len(index.points()) == index.searchable == 0
    assert np.all(np.isinf(index.nearest(pts[:10], 0.5)[0]))
    index.publish(taken)
    assert index.searchable == len(index.points()) > 0
    np.testing.assert_array_equal(index.nearest(pts[:1], 1e-9)[0], [0.0])


def test_nearest_in_sparse_clusters_far_apart_matches_a_kd_tree_after_pruning():
    # Clusters with empty space between them and copies 153.6 m away (the same occupancy bits):
    # wide searches that skip empty cells must still find what a KD-tree finds.
    rng = np.random.default_rng(4)
    centres = rng.uniform(-20.0, 20.0, (12, 3))
    blobs = centres[rng.integers(0, 12, 8000)] + rng.normal(0, 0.4, (8000, 3))
    far = blobs[:2000] + [153.6, -153.6, 19.2]
    index = MapIndex(0.3, 8, size=16, rows=8)
    for chunk in (blobs[:4000], far, blobs[4000:]):
        index.insert(chunk)
    index.prune(np.zeros(3), 60.0)  # the copies go, their occupancy with them
    index.insert(blobs[:500] + [153.6, 0.0, 0.0])
    stored = index.points()
    tree = cKDTree(stored)
    queries = np.vstack([rng.uniform(-25.0, 25.0, (3000, 3)), blobs[::8] + rng.normal(0, 0.8, (1000, 3))])
    for radius_m in (0.3, 1.5, 4.0):
        slots, found = assert_nearest_matches_kdtree(index, stored, tree, queries, radius_m)
        assert 0.1 < found.mean() < 0.9



def _inside_cells(points, centre, radius_m, cell_m=0.3):
    """Whether each point's cell centre lies within radius_m of centre (the prune's rule)."""
    centres = (np.floor(points / cell_m) + 0.5) * cell_m
    return ((centres - centre) ** 2).sum(axis=1) <= radius_m * radius_m


def test_prunes_keep_exactly_the_cells_within_the_radius_and_search_as_an_index_of_those_cells():
    # Chunks arrive as the robot moves; the last one is published only after the prune (as the
    # odometry's delayed scans are); normals are cached before the prunes (by `normals` and by the
    # searches), away from where any later prune cuts (a neighbourhood cut there keeps its normal).
    # After each prune the index must hold and find what an index built afresh from the points of
    # the kept cells, in their order, holds and finds.
    rng = np.random.default_rng(7)
    index = MapIndex(0.3, 8, size=16, rows=8)
    as_rows = lambda a: np.sort(np.ascontiguousarray(a).view("f8,f8,f8"), axis=0)
    prunes = [(np.array([3.0 * step, 0.5 * step, 0.0]), 9.0 - 0.5 * step) for step in range(7)]

    def clear_of_cuts(points, first, margin_m):
        """Whether each point lies farther than margin_m from the spheres of prunes[first:]."""
        clear = np.ones(len(points), dtype=bool)
        for c, r in prunes[first:]:
            clear &= np.abs(np.linalg.norm(points - c, axis=1) - r) > margin_m
        return clear

    arrived, pending = [], np.empty((0, 3))
    for step, (centre, radius_m) in enumerate(prunes):
        index.publish(pending)
        pending = index.add(centre + rng.uniform(-8.0, 8.0, (6000, 3)) * [1.0, 1.0, 0.2])
        arrived.append(pending)
        probe = index.points()[::5]
        index.normals(index.nearest(probe[clear_of_cuts(probe, step, 1.5)], 1e-9)[1], 10)
        index.prune(centre, radius_m)
        arrived = [c[_inside_cells(c, centre, radius_m)] for c in arrived]

        fresh = MapIndex(0.3)
        for c in arrived[:-1]:
            fresh.insert(c)
        fresh.add(arrived[-1])
        np.testing.assert_array_equal(as_rows(index.voxel_points()), as_rows(fresh.voxel_points()))
        np.testing.assert_array_equal(as_rows(index.points()), as_rows(fresh.points()))
        assert index.searchable == fresh.searchable == len(fresh.points())
        assert np.all(_inside_cells(index.voxel_points(), centre, radius_m))
        if step == 0:  # nothing searchable yet
            continue

        queries = centre + rng.uniform(-10.0, 10.0, (3000, 3)) * [1.0, 1.0, 0.3]
        dist, slots = index.nearest(queries, 0.6)
        fresh_dist, fresh_slots = fresh.nearest(queries, 0.6)
        found = np.isfinite(dist)
        np.testing.assert_array_equal(dist, fresh_dist)
        np.testing.assert_array_equal(index.point(slots[found]), fresh.point(fresh_slots[found]))
        queries = queries[clear_of_cuts(queries, step + 1, 2.1)]  # their matches' normals stay cached
        T = np.eye(4)
        T[:3, 3] = [0.02, -0.01, 0.01]
        H, g, count, match = index.plane_system(queries, T, 0.6, 0.2, 10)
        fresh_H, fresh_g, fresh_count, fresh_match = fresh.plane_system(queries, T, 0.6, 0.2, 10)
        assert count == fresh_count > 50
        np.testing.assert_array_equal(index.point(match[match != index.none]),
                                      fresh.point(fresh_match[fresh_match != fresh.none]))
        np.testing.assert_array_equal(H, fresh_H)
        np.testing.assert_array_equal(g, fresh_g)
