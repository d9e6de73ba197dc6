"""Maps of real CARMEN logs (Intel, FR079) from their SLAM-corrected poses, judged by held-out scans.

Every 10th scan is held out; the rest build the grid. A held-out endpoint (a return within the
grid's 25 m mapping range) is explained when an occupied cell lies within one cell of it.
"""

import numpy as np
import pytest
from scipy import ndimage

from conftest import require_file
from datasets.carmen import read_carmen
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
    cleaned, report = clean_map(grid, config.cleanup, trajectory_xy=poses[~held, :2, 3])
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


def test_a_real_map_is_mostly_free_space_with_thin_walls(built):
    name, _, _, _, grid, _, _, _ = built
    occupied, free = (grid.data == 100).sum(), (grid.data == 0).sum()
    assert free > 5 * occupied, f"{name}: {free} free vs {occupied} occupied cells"
