"""The raw Intel Research Lab log started in a look-alike place: 3 m back along the corridor it
starts in (the same walls, doors further on). The filter alone tracks that place and is carried
with it through the building; the alternative check (slam.amcl_alternatives) finds the robot once
it has driven, restarts the filter there and says so. Scored against the corrected poses, scan by
scan on the shared logger stamps, in the map orchard-map builds from them.
"""

import dataclasses

import numpy as np
import pytest

from conftest import require_file

WINDOW_S = 80.0              # from the first corrected scan: a turn on the spot, then 6 m down the corridor
BACK_ALONG_CORRIDOR_M = 3.0  # the robot starts heading east along it (yaw -0.35 rad)


@pytest.fixture(scope="module")
def intel(shared_data, tmp_path_factory):
    from datasets.carmen import read_carmen
    from datasets.carmen_reference import reference_for_scans
    from slam.localize_outputs import planar
    from slam.map_pipeline import build_map

    raw = require_file(shared_data / "carmen" / "intel.clf.bz2")
    corrected = require_file(shared_data / "carmen" / "intel-corrected.log.gz")
    map_dir = tmp_path_factory.mktemp("intel-map")
    build_map(raw, map_dir, poses=corrected)
    log = read_carmen(raw)
    idx, reference = reference_for_scans(log, corrected, body="base")
    first_s = (log.scan_stamps_ns[idx[0]] - log.scan_stamps_ns[0]) * 1e-9
    return raw, corrected, map_dir / "map.yaml", first_s, reference.stamps_ns, planar(reference.poses)


def localise(intel, out, check: bool):
    from slam.config import LocalizeConfig
    from slam.localize_pipeline import run_localization

    raw, corrected, map_yaml, first_s, _, reference = intel
    cfg = LocalizeConfig()
    cfg = dataclasses.replace(cfg, amcl=dataclasses.replace(cfg.amcl, alternatives_check=check))
    wrong = reference[0] - np.array([BACK_ALONG_CORRIDOR_M, 0.0, 0.0])
    return run_localization(map_yaml, raw, out, cfg, initial_pose=wrong, ground_truth=corrected,
                            start_s=first_s, end_s=first_s + WINDOW_S)


def matched_errors(intel, out) -> tuple[np.ndarray, np.ndarray]:
    """Seconds after the run's first scan (K,) and position errors (K,) m of the estimates at the
    corrected poses' stamps."""
    from datasets.trajectory_io import read_tum
    from slam.localize_outputs import planar

    _, _, _, _, stamps_ns, reference = intel
    est = read_tum(out / "trajectory.tum")
    common, i_est, i_ref = np.intersect1d(est.stamps_ns, stamps_ns, return_indices=True)
    error_m = np.hypot(*(planar(est.poses[i_est])[:, :2] - reference[i_ref, :2]).T)
    return (common - est.stamps_ns[0]) * 1e-9, error_m


def test_a_start_3_m_back_along_the_intel_corridor_is_relocalised_onto_the_corrected_poses(intel, tmp_path):
    summary = localise(intel, tmp_path, check=True)
    t_s, error_m = matched_errors(intel, tmp_path)
    # Measured: one relocalisation at 34.6 s (after a turn on the spot and 2.3 m of driving), 6.87 m
    # from the tracked pose, 1.01 more log-likelihood per beam; until then 3.9-6.1 m off (the first
    # scan drew it a further metre along), afterwards 0.033 m RMS, 0.079 m at most (11 scans).
    assert len(summary["relocalised"]) == 1
    found = summary["relocalised"][0]
    assert found["at_s"] <= 45.0 and found["gain_per_beam"] >= 0.5
    restart = int(np.searchsorted(t_s, found["at_s"]))
    after = error_m[restart:]
    assert len(after) >= 5
    assert np.sqrt(np.mean(after**2)) <= 0.05 and after.max() <= 0.15
    assert error_m[:restart].min() >= 2.0   # until then it tracked the look-alike place
    assert summary["converged_after_s"] >= found["at_s"] - 0.1 and summary["position_rmse_m"] <= 0.05


def test_without_the_check_the_intel_log_is_tracked_in_the_look_alike_place(intel, tmp_path):
    """What the check is for: measured 3.9-15.1 m off all the way, 8.2 m RMS."""
    summary = localise(intel, tmp_path, check=False)
    _, error_m = matched_errors(intel, tmp_path)
    assert summary["relocalised"] == []
    assert error_m.min() >= 2.0
