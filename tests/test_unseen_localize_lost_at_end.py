"""orchard-localize started one alley off (the 20 s orchard-rows bag, seed 0, --initial-pose 4 m to
the side of the truth with a 0.1 m spread) loses track 9.4 s in (9.8 s before the sweeps were
levelled on the base's tilt) and searches until it has held a place over 5 m of driving; a run
that ends before that (--end 15, 150 scans) ended with its last 56 lost, their poses the filter's guesses, and said nothing (only lost_scans in the summary; the
warning came only when every scan was lost). Now it says so, with the count and from when.

The alternative check (slam.amcl_alternatives) finds the right place of this start before the filter
is lost (relocalised at 6.0 s, no scan lost; tests/test_localize_wrong_alley.py): it is off here, so
that the runs reach the lost stretch these tests are about."""

import json

import pytest
import yaml

from test_unseen_localize_map_mistakes import localize

SMALL_SPREAD = {"amcl": {"initial_cov_xx": 0.01, "initial_cov_yy": 0.01, "initial_cov_aa": 0.003,
                         "alternatives_check": False}}


@pytest.fixture(scope="module")
def sim_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)


def run(sim_run, tmp_path, *options):
    config = tmp_path / "small_spread.yaml"
    config.write_text(yaml.safe_dump(SMALL_SPREAD))
    done = localize(sim_run / "bag", "--map", sim_run / "ground_truth_map.yaml", "--config", config,
                    "-o", tmp_path / "out", "--json", *options)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), done.stderr.strip().splitlines()


def test_a_run_that_ends_lost_says_from_when(sim_run, tmp_path):
    summary, lines = run(sim_run, tmp_path, "--initial-pose", "-3,-2,0", "--end", "15")
    # levelled sweeps (the tilt from each sweep's nearest IMU window): lost from 9.8 s on, 52 scans
    assert summary["scans"] == 150 and summary["lost_at_end_scans"] == summary["lost_scans"] == 52
    # one alley off, the filter was never judged converged: its poses before the lost end were guesses too
    assert summary["converged_after_s"] is None
    assert lines == [
        "orchard-localize: warning: the filter never converged over the 150 scans (lost on the last 52, from 9.8 s "
        "after the first scan on): their poses are its guesses, not a localisation (covariance.csv's converged "
        "column is 0 throughout); the map of another site, or a wrong start?"]


def test_a_run_that_found_its_place_again_says_nothing(sim_run, tmp_path):
    summary, lines = run(sim_run, tmp_path, "--initial-pose", "-3,-2,0", "--ground-truth", sim_run / "ground_truth.tum")
    assert summary["lost_scans"] > 0 and summary["lost_at_end_scans"] == 0 and summary["converged_at_end"]
    assert summary["position_rmse_m"] < 0.1 and lines == []


@pytest.mark.parametrize("pattern", ["..LLL.LLLLLLLL", "LLLLLLL", "......", "L......LL", ".LLL.."])
def test_the_live_rows_streamed_in_chunks_count_the_lost_end_as_offline(tmp_path, pattern):
    import numpy as np

    from slam.live_outputs import StreamingRun
    from slam.localize_outputs import LocalizationRun, summary_figures
    from slam.particle_filter import PoseEstimate

    streamed, memory = StreamingRun(tmp_path, "map", flush_rows=3), LocalizationRun()
    for k, row in enumerate(pattern):
        estimate = PoseEstimate(10**18 + k * 10**8, np.zeros(3), np.eye(3), np.zeros(3), 10, True, row == ".", row == "L")
        for rows in (streamed, memory):
            rows.add(estimate, np.array([0.1 * k, 0.0, 0.0]), 1.0)
        if k % 2:
            streamed.flush()       # chunks of one and two rows besides the full ones
    figures, expected = streamed.figures(), summary_figures(memory)
    streamed.close()
    tail = len(pattern) - len(pattern.rstrip("L"))
    assert expected["lost_at_end_scans"] == figures["lost_at_end_scans"] == tail
    assert figures["lost_at_end_from_s"] == pytest.approx(expected["lost_at_end_from_s"]) if tail else \
        figures["lost_at_end_from_s"] is expected["lost_at_end_from_s"] is None
