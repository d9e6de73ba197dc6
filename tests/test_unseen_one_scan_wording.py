"""Messages about a run of one scan read for one: "the one scan", not "none of the 1 scans" or
"lost on all 1 scans" (a --start/--end window, or a live run stopped early, can hold a single scan)."""

import json
import logging
from types import SimpleNamespace

import numpy as np

from slam import live_localize, localize_pipeline
from slam.live_localize import LiveLocalizeConfig, LiveLocalizer
from slam.live_stats import localisation_warning
from tests.conftest import FakeSession
from tests.test_unseen_live_global_searching import drive
from tests.test_localize_cli import localize, room_run
from tests.test_unseen_live_start import open_grid

ONE = {"scans": 1, "updates": 1, "lost_scans": 1, "converged_after_s": None, "lost_at_end_scans": 1,
       "lost_at_end_from_s": 0.0}


def test_a_filter_lost_on_its_one_scan():
    assert localisation_warning(ONE) == ("the filter was lost on the one scan: no pose in the map fits it (is it the "
                                         "map of this site, at its resolution, and the start right?)")


def test_a_filter_that_never_converged_over_its_one_scan():
    assert localisation_warning({**ONE, "lost_scans": 0, "lost_at_end_scans": 0}) == (
        "the filter never converged over the one scan: its pose is the filter's guess, not a localisation "
        "(covariance.csv's converged column is 0 throughout); the map of another site, or a wrong start?")


def test_lost_on_the_last_one_scan_of_several():
    figures = {"scans": 40, "updates": 30, "lost_scans": 1, "lost_at_end_scans": 1, "lost_at_end_from_s": 3.94}
    assert localisation_warning({**figures, "converged_after_s": 1.0}) == (
        "the filter was lost on the last of the 40 scans (from 3.9 s after the first scan on): its pose is the "
        "filter's guess, not a localisation (covariance.csv's converged column is 0 there); a wrong start, a "
        "look-alike place, or a part of the site the map does not show?")
    assert localisation_warning({**figures, "converged_after_s": None}).startswith(
        "the filter never converged over the 40 scans (lost on the last one, from 3.9 s after the first scan on): "
        "their poses are its guesses")


def test_one_scan_away_from_the_ground_truth_is_not_scored():
    reference = SimpleNamespace(stamps_ns=np.array([5_000_000_000, 6_000_000_000]))
    stamps = np.array([1_500_000_000])
    assert localize_pipeline._unscored("truth.tum", reference, stamps, 100_000_000) == (
        "no scan was scored: the one scan (1.500 s) does not lie within 0.1 s of a pose of the ground truth "
        "truth.tum (5.000-6.000 s)")
    assert live_localize._unscored("truth.tum", reference, stamps) == (
        "no scan was scored: the one scan (1.500 s) has no pose of the ground truth truth.tum (5.000-6.000 s) near "
        "it: another clock?")


def test_a_global_start_lost_on_its_one_scan_is_still_searching(caplog):
    session = FakeSession()
    node = LiveLocalizer(open_grid(), session, LiveLocalizeConfig(particle_cloud_hz=0, starved_notice_s=0.0))
    with caplog.at_level(logging.WARNING, logger="orchard.live"):
        drive(node, session, scans=1)
    assert session.stats["scan"].processed == 1 and node.lost_scans == 1
    assert [r.getMessage() for r in caplog.records if "lost on" in r.getMessage()] == [
        "warning: the filter has been lost on the one scan so far: a global start that has not settled yet (if it "
        "does not, is it the map of this site, at its resolution? --initial-pose or initialpose give it the start)"]


def test_one_blind_scan_gives_one_warning_for_one(tmp_path):
    bag, map_yaml, _ = room_run(tmp_path / "blind", blind=True, duration_s=0.1)
    result = localize(bag, "--map", map_yaml, "--initial-pose", "1,2,0", "-o", tmp_path / "out", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["scans"] == 1
    assert result.stderr.strip() == (
        "orchard-localize: warning: the one scan gave the filter no measurement (no beam with a usable range, or no "
        "motion): the pose is the odometry's alone")
