"""A localisation whose filter was never judged converged but was not lost on every scan: the Intel
log's first 60 s localised in the map orchard-map built of hokuyo_scan_demo.bag (another site),
from 0,0,0: 306 scans, 69 updates, never converged, lost on the last 89 from 42.9 s. The only line
said that the last 89 poses were guesses, as if the 217 before them were a localisation. The
summary's warning now says that the filter never converged (offline and live)."""

from slam.live_stats import localisation_warning

INTEL_IN_ANOTHER_MAP = {"scans": 306, "updates": 69, "lost_scans": 89, "converged_after_s": None,
                        "lost_at_end_scans": 89, "lost_at_end_from_s": 42.857}


def test_a_filter_that_never_converged_is_said_to_have_guessed_every_pose():
    assert localisation_warning(INTEL_IN_ANOTHER_MAP) == (
        "the filter never converged over the 306 scans (lost on the last 89, from 42.9 s after the first scan on): "
        "their poses are its guesses, not a localisation (covariance.csv's converged column is 0 throughout); the "
        "map of another site, or a wrong start?")


def test_lost_on_every_scan_keeps_its_own_line():
    figures = {**INTEL_IN_ANOTHER_MAP, "lost_scans": 306, "lost_at_end_scans": 306, "lost_at_end_from_s": 0.0}
    assert localisation_warning(figures).startswith("the filter was lost on all 306 scans: no pose in the map")


def test_a_converged_filter_lost_at_the_end_keeps_its_own_line():
    figures = {**INTEL_IN_ANOTHER_MAP, "converged_after_s": 2.2}
    assert localisation_warning(figures).startswith("the filter was lost on the last 89 of the 306 scans (from 42.9 s")


def test_a_filter_that_never_converged_nor_was_lost_says_so_without_a_lost_end():
    figures = {**INTEL_IN_ANOTHER_MAP, "lost_scans": 0, "lost_at_end_scans": 0, "lost_at_end_from_s": None}
    assert localisation_warning(figures).startswith("the filter never converged over the 306 scans: their poses")


def test_a_converged_run_and_one_without_updates_have_no_line():
    assert localisation_warning({**INTEL_IN_ANOTHER_MAP, "converged_after_s": 0.0, "lost_at_end_scans": 0}) is None
    assert localisation_warning({"scans": 40, "updates": 0, "lost_scans": 0, "converged_after_s": None,
                                 "lost_at_end_scans": 0}) is None
