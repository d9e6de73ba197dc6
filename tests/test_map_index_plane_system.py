"""MapIndex.plane_system, the registration's one-pass point-to-plane system, against the same
system assembled from the index's separate searches (nearest, normals) with numpy."""

import numpy as np

from datasets.transforms import exp_so3
from slam.map_index import MapIndex


def _wavy_ground_and_posts(rng):
    ground = rng.uniform(-6, 6, (30000, 3))
    ground[:, 2] = 0.1 * np.sin(ground[:, 0]) + 0.01 * rng.standard_normal(len(ground))
    posts = np.repeat(rng.uniform(-5, 5, (20, 3)) * [1, 1, 0], 200, axis=0)
    th = rng.uniform(0, 2 * np.pi, len(posts))
    posts += np.column_stack([0.1 * np.cos(th), 0.1 * np.sin(th), rng.uniform(0, 1.5, len(posts))])
    return np.vstack([ground, posts])


def test_the_one_pass_system_equals_the_one_assembled_from_the_separate_searches():
    rng = np.random.default_rng(4)
    stored = _wavy_ground_and_posts(rng)
    index = MapIndex(0.3)
    index.insert(stored)
    body = stored[rng.choice(len(stored), 1500, replace=False)] + 0.04 * rng.standard_normal((1500, 3))
    body = np.vstack([body, [[50.0, 50.0, 50.0]]])  # one without a partner
    T = np.eye(4)
    T[:3, :3] = exp_so3(np.array([0.01, -0.02, 0.03]))
    T[:3, 3] = [0.05, -0.03, 0.02]
    sigma, radius, k = 0.2, 0.6, 10

    H, g, count, match = index.plane_system(body, T, radius, sigma, k)

    world = body @ T[:3, :3].T + T[:3, 3]
    dist, slots = index.nearest(world, radius)
    ok = np.isfinite(dist)
    normals = index.normals(slots[ok], k)
    residual = np.einsum("ij,ij->i", normals, world[ok] - index.point(slots[ok]))
    m = normals @ T[:3, :3]
    J = np.hstack([np.cross(body[ok], m), m])
    w = sigma**2 / (sigma + residual**2) ** 2
    assert count == ok.sum() == len(body) - 1
    np.testing.assert_array_equal(match, slots)
    assert match[-1] == index.none
    np.testing.assert_allclose(H, (J * w[:, None]).T @ J, rtol=1e-12, atol=1e-12 * np.abs(H).max())
    np.testing.assert_allclose(g, (J * w[:, None]).T @ residual, rtol=1e-10, atol=1e-12 * np.abs(g).max())
    # the matches as a hint give the same system
    H2, g2, count2, match2 = index.plane_system(body, T, radius, sigma, k, match)
    np.testing.assert_array_equal(match2, match)
    np.testing.assert_allclose(H2, H, rtol=1e-12, atol=0)
    assert count2 == count



def test_a_clearance_spares_searches_without_changing_any_system_of_a_converging_registration():
    from slam.map_index import Clearance

    rng = np.random.default_rng(7)
    stored = _wavy_ground_and_posts(rng)
    plain, cleared = MapIndex(0.3), MapIndex(0.3)
    plain.insert(stored)
    cleared.insert(stored)
    body = stored[rng.choice(len(stored), 1500, replace=False)] + 0.04 * rng.standard_normal((1500, 3))
    clearance = Clearance(len(body))
    hint_plain = hint_cleared = None
    # steps as a registration takes them: a large first one, then ever smaller ones, one back again
    for step in (0.0, 0.08, 0.02, 0.005, 0.001, -0.02, 0.0005):
        T = np.eye(4)
        T[:3, :3] = exp_so3(np.array([0.1, -0.2, 0.3]) * step)
        T[:3, 3] = np.array([0.5, -0.3, 0.2]) * step
        a = plain.plane_system(body, T, 0.6, 0.2, 10, hint_plain)
        b = cleared.plane_system(body, T, 0.6, 0.2, 10, hint_cleared, clearance)
        np.testing.assert_array_equal(a[3], b[3])
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        assert a[2] == b[2]
        hint_plain, hint_cleared = a[3], b[3]
    assert clearance.filled
    matched = clearance.first < cleared.none
    room = clearance.clear[matched] - np.linalg.norm(clearance.anchor[matched] - cleared.point(clearance.first[matched]), axis=1)
    assert matched.mean() > 0.9 and np.mean(room > 0.01) > 0.5  # most could move a centimetre before a search is due
