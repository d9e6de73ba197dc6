"""`run_localization` on the real Intel Research Lab and FR079 logs: the raw log (scans + odometry)
localised in the map `orchard-map` builds from the corrected poses, scored against those corrected
poses (matched scan by scan on the shared logger stamps).

Windows of 200 s (100 s for global localisation) from the first corrected scan keep the test short,
and FR079 is run over 280..400 s only, through a reversal; benchmarks/localization.py runs the
whole of Intel and FR079.
"""

import numpy as np
import pytest

from conftest import require_file

WINDOW_S = 200.0
GLOBAL_WINDOW_S = 100.0
FR079_WINDOW_S = (280.0, 400.0)   # seconds from the log's first scan


@pytest.fixture(scope="module")
def intel(shared_data, tmp_path_factory):
    from datasets.carmen import read_carmen
    from datasets.carmen_reference import reference_for_scans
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


def test_the_raw_intel_log_tracks_the_corrected_poses_within_5_cm(tracked):
    # 0.033 m measured (0.031 m over the whole log); the particle cloud's mean alone was 0.056 m.
    assert tracked["position_rmse_m"] <= 0.05


def test_the_raw_intel_log_stays_within_a_quarter_metre_of_the_corrected_poses(tracked):
    assert tracked["odometry"] == "CARMEN odometry of the laser lines"
    assert tracked["matched"] >= 50
    # measured 0.077 m at most, yaw 0.50 deg RMSE over 59 matched scans
    assert tracked["position_max_m"] <= 0.15 and tracked["yaw_rmse_deg"] <= 1.0
    assert tracked["position_rmse_m"] <= 0.09


@pytest.fixture(scope="module")
def fr079(shared_data, tmp_path_factory):
    from datasets.carmen import read_carmen
    from datasets.carmen_reference import reference_for_scans
    from slam.map_pipeline import build_map

    raw = require_file(shared_data / "carmen" / "fr079.clf.bz2")
    corrected = require_file(shared_data / "carmen" / "freiburg-079-corrected.log.gz")
    map_dir = tmp_path_factory.mktemp("fr079-map")
    build_map(raw, map_dir, poses=corrected)
    log = read_carmen(raw)
    idx, reference = reference_for_scans(log, corrected, body="base")
    return raw, corrected, map_dir / "map.yaml", log.scan_stamps_ns[0], reference


def test_the_raw_fr079_log_follows_the_robot_through_a_reversal_its_odometry_drives_forwards(fr079, tmp_path):
    """At 301.6 s the robot backs up at 0.5 m/s while the log's odometry pose moves forwards (the
    robot integrated |v|): read as it is, the filter slid 4.4 m off (2.47 m RMSE over 280..400 s)."""
    from slam.localize_outputs import planar
    from slam.localize_pipeline import run_localization

    raw, corrected, map_yaml, first_ns, reference = fr079
    k = int(np.searchsorted(reference.stamps_ns, first_ns + int(FR079_WINDOW_S[0] * 1e9)))
    start_s = (reference.stamps_ns[k] - first_ns) * 1e-9
    summary = run_localization(map_yaml, raw, tmp_path, initial_pose=planar(reference.poses[k]), ground_truth=corrected,
                               start_s=start_s, end_s=FR079_WINDOW_S[1])
    assert "reversing steps mirrored" in summary["odometry"]
    assert summary["matched"] >= 400
    assert summary["position_max_m"] <= 0.25 and summary["position_rmse_m"] <= 0.08   # 0.171, 0.048 measured


def test_global_localisation_finds_itself_in_the_intel_map(intel, tmp_path):
    from slam.localize_pipeline import run_localization

    raw, corrected, map_yaml, first_s, _ = intel
    summary = run_localization(map_yaml, raw, tmp_path, ground_truth=corrected, start_s=first_s,
                               end_s=first_s + GLOBAL_WINDOW_S)
    assert summary["start"] == "global"
    # measured 3.6 s, RMSE afterwards 0.066 m
    assert summary["within_bound_after_s"] is not None and summary["within_bound_after_s"] <= 10.0
    assert summary["position_rmse_within_bound_m"] <= 0.1


@pytest.mark.parametrize("seed", range(5))
def test_global_localisation_finds_itself_in_the_fr079_map_on_every_filter_seed(fr079, tmp_path, seed):
    """FR079's corridors look alike: the first scan over 2000 uniform particles crowned a place
    5.5 m (seed 0) or 13 m (seed 3) off, trusted it at once and held it until 472 s / 136 s.
    Measured over the whole log (benchmarks/localization.py): within 0.25 m to stay after
    4.1-5.1 s (1.1-2.1 s of driving) on seeds 0-4, RMSE afterwards 0.047-0.048 m."""
    import dataclasses

    from slam.config import LocalizeConfig
    from slam.localize_pipeline import run_localization

    raw, corrected, map_yaml, first_ns, reference = fr079
    cfg = LocalizeConfig()
    cfg = dataclasses.replace(cfg, amcl=dataclasses.replace(cfg.amcl, seed=seed))
    start_s = (reference.stamps_ns[0] - first_ns) * 1e-9
    summary = run_localization(map_yaml, raw, tmp_path, cfg, ground_truth=corrected, start_s=start_s - 1e-6,
                               end_s=start_s + GLOBAL_WINDOW_S)
    assert summary["start"] == "global"
    # measured on this window 1.1-2.1 s of driving, RMSE afterwards 0.041-0.051 m (seeds 0-4)
    assert summary["within_bound_after_driving_s"] is not None and summary["within_bound_after_driving_s"] <= 5.0
    assert summary["position_rmse_within_bound_m"] <= 0.08
