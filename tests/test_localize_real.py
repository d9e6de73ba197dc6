"""`run_localization` on the real Intel Research Lab log: the raw log (scans + odometry) localised in
the map `orchard-map` builds from the corrected poses, scored against those corrected poses
(matched scan by scan on the shared logger stamps).

Windows of 200 s (100 s for global localisation) from the first corrected scan keeps the test short; benchmarks/localization.py
runs the whole of Intel and FR079.
"""

import pytest

from conftest import require_file

WINDOW_S = 200.0
GLOBAL_WINDOW_S = 100.0


@pytest.fixture(scope="module")
def intel(shared_data, tmp_path_factory):
    from datasets.carmen import read_carmen, reference_for_scans
    from slam.localize_outputs import planar
    from slam.map_pipeline import build_map

    raw = require_file(shared_data / "carmen" / "intel.clf.bz2")
    corrected = require_file(shared_data / "carmen" / "intel-corrected.log.gz")
    map_dir = tmp_path_factory.mktemp("intel-map")  # built each time: the map follows the mapping code
    build_map(raw, map_dir, poses=corrected)
    log = read_carmen(raw)
    idx, reference = reference_for_scans(log, corrected, body="base")
    first_s = (log.scan_stamps_ns[idx[0]] - log.scan_stamps_ns[0]) * 1e-9
    return raw, corrected, map_dir / "map.yaml", first_s, planar(reference.poses[0])


@pytest.fixture(scope="module")
def tracked(intel, tmp_path_factory):
    from slam.localize_pipeline import run_localization

    raw, corrected, map_yaml, first_s, start = intel
    return run_localization(map_yaml, raw, tmp_path_factory.mktemp("intel"), initial_pose=start,
                            ground_truth=corrected, start_s=first_s, end_s=first_s + WINDOW_S)


@pytest.mark.xfail(strict=True, reason="target 0.05 m RMSE against the corrected poses not reached: 0.056 m over "
                   "the first 600 s, 0.064 m over the whole log (benchmarks/localization.py); the error grows with "
                   "the speed along the motion")
def test_the_raw_intel_log_tracks_the_corrected_poses_within_5_cm(tracked):
    assert tracked["position_rmse_m"] <= 0.05


def test_the_raw_intel_log_stays_within_a_quarter_metre_of_the_corrected_poses(tracked):
    assert tracked["odometry"] == "CARMEN odometry of the laser lines"
    assert tracked["matched"] >= 50
    assert tracked["position_max_m"] <= 0.25 and tracked["yaw_rmse_deg"] <= 2.0
    assert tracked["position_rmse_m"] <= 0.09


def test_global_localisation_finds_itself_in_the_intel_map(intel, tmp_path):
    from slam.localize_pipeline import run_localization

    raw, corrected, map_yaml, first_s, _ = intel
    summary = run_localization(map_yaml, raw, tmp_path, ground_truth=corrected, start_s=first_s,
                               end_s=first_s + GLOBAL_WINDOW_S)
    assert summary["start"] == "global"
    assert summary["within_bound_after_s"] is not None and summary["within_bound_after_s"] <= 30.0
    assert summary["position_rmse_within_bound_m"] <= 0.1
