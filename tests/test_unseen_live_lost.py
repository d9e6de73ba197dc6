"""orchard-localize --live on a map no pose of which fits the scans. Offline such a run says so
(test_unseen_localize_map_mistakes); live, before, it said nothing: the 20 s orchard-rows bag (seed 0)
replayed at 4x against its map with the resolution written twice its size, 199 of 199 scans lost,
0 poses published, exit 0, no word why. Now the node says so with the offline wording, rate-limited
while it runs (once every scan has been lost for starved_notice_s of scan time, so that a global
start still converging is not taken for it) and with the whole run's count as it stops."""

import re

import pytest

from test_replay import localize_replayed
from test_unseen_localize_map_mistakes import edited_map

LOST = ("orchard-localize: warning: the filter was lost on all {} scans: no pose in the map fits them (is it the map "
        "of this site, at its resolution, and the start right?)")


@pytest.fixture(scope="module")
def sim_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)  # the bag of the offline test


def localize_live(bag, map_yaml, out, *start):
    """The live node fed the bag's /scan, /odom and /tf_static at 2x: (summary, stderr lines). At 4x
    (40 scans a second, the filter lost on each) a loaded machine's node passed over some for newer
    ones (at load 15: 23 of 200, 79 localised in the first 10 s of scans, under the 80 below)."""
    return localize_replayed(bag, map_yaml, out, *start, rate=2.0, topics=("/scan", "/odom", "/tf_static"))


def test_a_live_run_lost_on_every_scan_says_so_as_it_runs_and_as_it_stops(sim_run, tmp_path):
    doubled = edited_map(sim_run / "ground_truth_map.yaml", tmp_path, resolution=0.1)
    summary, lines = localize_live(sim_run / "bag", doubled, tmp_path / "out", "--initial-pose", "-3,2,0")
    assert summary["lost_scans"] == summary["scans"] >= 150 and summary["published_poses"] == 0
    assert lines[-2:] == [LOST.format(summary["scans"]), f"orchard-localize: stopped; results in {tmp_path / 'out'}"
                                                         f" after {lines[-1].rsplit(' ', 2)[-2]} s"]
    # While it ran: 10 s of scans (about 100 at 10 Hz) in, fewer than the whole run's.
    running = [int(m[1]) for line in lines[:-2] if (m := re.fullmatch(re.escape(LOST).replace(r"\{\}", r"(\d+)"), line))]
    assert len(running) == 1 and 80 <= running[0] < summary["scans"], lines


def test_a_global_start_that_converges_gives_no_warning(sim_run, tmp_path):
    summary, lines = localize_live(sim_run / "bag", sim_run / "ground_truth_map.yaml", tmp_path / "out")
    assert 0 < summary["lost_scans"] < summary["scans"] and summary["converged_at_end"]  # lost, while searching
    assert not [line for line in lines if "lost" in line], lines
