"""Maps of real CARMEN logs (Intel, FR079) from their SLAM-corrected poses, judged by held-out scans.

Every 10th scan of the corrected log is held out; the rest build the grid. And as `orchard-map LOG
--poses CORRECTED` pairs them: the raw log's scans with the corrected poses, even scans build,
odd scans score, against the naive map that marks every endpoint of the even scans. A held-out
endpoint (a return within the grid's 25 m mapping range) is explained when an occupied cell lies
within one cell of it.
"""

import numpy as np
import pytest
from scipy import ndimage

from conftest import require_file
from datasets.carmen import read_carmen
from datasets.carmen_reference import reference_for_scans
from datasets.records import OccupancyGrid
from mapping.builder import MapBuilder
from mapping.cleanup import clean_map
from mapping.config import MappingConfig

HOLD_OUT_EVERY = 10


def explained_share(grid, scans, poses, max_range_m) -> float:
    near = ndimage.binary_dilation(grid.data == 100, structure=np.ones((3, 3), bool))
    rows = []
    for scan, T in zip(scans, poses):  # one vectorised transform per scan
        keep = scan.valid_mask() & (scan.ranges_m <= max_range_m)
        a, r = scan.angles_rad[keep], scan.ranges_m[keep]
        rows.append(np.column_stack([r * np.cos(a), r * np.sin(a)]) @ T[:2, :2].T + T[:2, 3])
    rc = grid.world_to_grid(np.vstack(rows))
    inside = grid.inside(rc)
    hit = np.zeros(len(rc), bool)
    hit[inside] = near[rc[inside, 0], rc[inside, 1]]
    return float(hit.mean())


@pytest.fixture(scope="module", params=["intel-corrected.log.gz", "freiburg-079-corrected.log.gz"])
def built(request, shared_data):
    log = read_carmen(require_file(shared_data / "carmen" / request.param))
    poses = log.scan_laser_poses.poses
    index = np.arange(len(log.scans))
    held = index % HOLD_OUT_EVERY == HOLD_OUT_EVERY // 2
    config = MappingConfig()
    builder = MapBuilder(config, frame="map")
    for k in index[~held]:
        builder.add_laser_scan(log.scans[k], poses[k])
    grid = builder.grid()
    cleaned, report = clean_map(grid, config.cleanup, trajectory_xy=poses[~held, :2, 3], hits=builder.hit_counts(),
                                weak=builder.weak_cells())
    return request.param, log, poses, held, grid, cleaned, report, config


def test_ninety_percent_of_held_out_endpoints_lie_next_to_an_occupied_cell(built):
    name, log, poses, held, grid, cleaned, _, config = built
    scans = [log.scans[k] for k in np.flatnonzero(held)]
    share = explained_share(grid, scans, poses[held], config.grid.max_range_m)
    assert share >= 0.90, f"{name}: {share:.3f} of held-out endpoints explained"


def test_the_cleaned_map_still_explains_ninety_percent_of_held_out_endpoints(built):
    name, log, poses, held, grid, cleaned, report, config = built
    scans = [log.scans[k] for k in np.flatnonzero(held)]
    share = explained_share(cleaned, scans, poses[held], config.grid.max_range_m)
    assert share >= 0.90, f"{name}: {share:.3f} of held-out endpoints explained after cleanup"
    assert cleaned.shape == grid.shape and report["rounds"] < config.cleanup.max_rounds


def test_a_real_map_is_mostly_free_space_with_thin_walls_and_marks_no_cell_the_scans_did_not_hit(built):
    name, log, poses, held, grid, _, _, config = built
    # the log-odds verdicts: thin walls in free space
    builder = MapBuilder(config, frame="map")
    for k in np.flatnonzero(~held):
        builder.add_laser_scan(log.scans[k], poses[k])
    log_odds = builder.log_odds.to_occupancy_grid(min_hit_share=1.0)
    occupied, free = (log_odds.data == 100).sum(), (log_odds.data == 0).sum()
    assert free > 5 * occupied, f"{name}: {free} free vs {occupied} occupied cells"
    # the hit-share rule adds only cells that were hit (fringes of walls seen from many poses)
    added = (grid.data == 100) & (log_odds.data != 100)
    assert (builder.hit_counts()[added] >= 1).all()
    assert (grid.data == 0).sum() > 2.5 * (grid.data == 100).sum(), name


def endpoints_xy(scans, poses, max_range_m) -> np.ndarray:
    rows = []
    for scan, T in zip(scans, poses):
        keep = scan.valid_mask() & (scan.ranges_m <= max_range_m)
        a, r = scan.angles_rad[keep], scan.ranges_m[keep]
        rows.append(np.column_stack([r * np.cos(a), r * np.sin(a)]) @ T[:2, :2].T + T[:2, 3])
    return np.vstack(rows)


def naive_map(xy, resolution_m):
    """Every endpoint's cell occupied, nothing else."""
    rc = np.floor(xy[:, ::-1] / resolution_m).astype(np.int64)
    lo = rc.min(axis=0) - 10
    data = np.zeros(tuple(rc.max(axis=0) + 11 - lo), np.int8)
    data[rc[:, 0] - lo[0], rc[:, 1] - lo[1]] = 100
    return OccupancyGrid(data, resolution_m, (lo[1] * resolution_m, lo[0] * resolution_m))


@pytest.fixture(scope="module", params=[("intel.clf.bz2", "intel-corrected.log.gz"),
                                        ("fr079.clf.bz2", "freiburg-079-corrected.log.gz")])
def even_odd(request, shared_data):
    raw, corrected = request.param
    log = read_carmen(require_file(shared_data / "carmen" / raw))
    idx, reference = reference_for_scans(log, require_file(shared_data / "carmen" / corrected), body="laser")
    scans, poses = [log.scans[i] for i in idx], reference.poses
    even = np.arange(len(scans)) % 2 == 0
    config = MappingConfig()
    builder = MapBuilder(config, frame="map")
    for k in np.flatnonzero(even):
        builder.add_laser_scan(scans[k], poses[k])
    max_range_m = config.grid.max_range_m
    held_xy = endpoints_xy([scans[k] for k in np.flatnonzero(~even)], poses[~even], max_range_m)
    naive = naive_map(endpoints_xy([scans[k] for k in np.flatnonzero(even)], poses[even], max_range_m),
                      config.grid.resolution_m)
    return raw, builder, held_xy, naive, poses[even, :2, 3], config


def explained_xy(grid, xy) -> float:
    near = ndimage.binary_dilation(grid.data == 100, structure=np.ones((3, 3), bool))
    rc = grid.world_to_grid(xy)
    inside = grid.inside(rc)
    hit = np.zeros(len(rc), bool)
    hit[inside] = near[rc[inside, 0], rc[inside, 1]]
    return float(hit.mean())


def test_odd_scans_land_next_to_an_occupied_cell_of_the_even_scans_map_as_often_as_on_the_naive_map(even_odd):
    name, builder, held_xy, naive, _, _ = even_odd
    share, naive_share = explained_xy(builder.grid(), held_xy), explained_xy(naive, held_xy)
    assert naive_share > 0.99
    assert share >= naive_share - 1e-4, f"{name}: {share:.5f} of odd-scan endpoints explained, naive {naive_share:.5f}"


def test_the_log_odds_alone_explain_fewer_odd_scan_endpoints(even_odd):
    name, builder, held_xy, naive, _, _ = even_odd
    share = explained_xy(builder.log_odds.to_occupancy_grid(min_hit_share=1.0), held_xy)
    assert 0.94 <= share <= explained_xy(naive, held_xy) - 0.01, f"{name}: {share:.4f}"


def test_real_sites_have_no_tree_rows_so_the_lane_rule_leaves_them_alone(built):
    name, _, _, _, _, _, report, _ = built
    assert report["rows"]["rows"] == 0 and report["passes"]["lanes"] == 0, name
    assert report["site"].startswith("generic")


def test_orchard_clean_map_on_the_map_orchard_map_wrote_uses_its_evidence_and_gives_the_same_map(shared_data, tmp_path):
    from datasets.map_io import load_map
    from mapping.clean_files import clean_map_file
    from slam.map_pipeline import build_map

    log = require_file(shared_data / "carmen" / "intel.clf.bz2")
    summary = build_map(log, tmp_path / "map", poses=require_file(shared_data / "carmen" / "intel-corrected.log.gz"))
    assert summary["site"].startswith("generic") and (tmp_path / "map" / "map_evidence.npz").is_file()
    again = clean_map_file(tmp_path / "map" / "map.yaml", tmp_path / "again.yaml", MappingConfig().cleanup,
                           trajectory_path=tmp_path / "map" / "trajectory.tum")
    assert again["evidence"].endswith("map_evidence.npz")
    np.testing.assert_array_equal(load_map(tmp_path / "again.yaml").data, load_map(tmp_path / "map" / "map_clean.yaml").data)
