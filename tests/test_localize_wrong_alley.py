"""A localiser given an initial pose one alley over (the world's row spacing to the side) on the
simulated orchard: the scans fit there too, only worse, and nothing else moves the filter over.
The alternative check (slam.amcl_alternatives) finds the right alley, restarts the filter there
and says so; a start in the right alley runs as without the check.

30 s runs of the orchard-rows scenario (the first alley, after 2 s standing still), the
simulator's ground-truth map; worlds of 4 m rows (seeds 0, 1, 2) and of 3 m rows (seed 0).
"""

import dataclasses

import numpy as np
import pytest
import yaml

from datasets.trajectory_io import read_tum
from slam.config import LocalizeConfig
from slam.localize_outputs import planar
from slam.amcl_alternatives import relocalised_message
from slam.localize_pipeline import run_localization

WORLDS = [(0, None), (1, None), (2, None), (0, 3.0)]   # (seed, row spacing in m: None the scenario's 4 m)


def sim_run(seed, row_spacing_m):
    from datasets.sim import cached_run

    overrides = {"world": {"row_spacing_m": row_spacing_m}} if row_spacing_m is not None else {}
    return cached_run("orchard-rows", 30.0, seed, **overrides)


def starts(run) -> tuple[np.ndarray, float]:
    """The true start (3,) and the world's row spacing (m), from its rows."""
    world = yaml.safe_load((run / "world.yaml").read_text())
    x, y = world["start"]["xy_m"]
    return np.array([x, y, world["start"]["yaw_rad"]]), float(np.diff(world["world"]["rows_y_m"]).mean())


def position_errors(out, run) -> tuple[np.ndarray, np.ndarray]:
    """Seconds after the first scan (N,) and the position error (N,) m of each pose against the truth."""
    est, truth = read_tum(out / "trajectory.tum"), read_tum(run / "ground_truth.tum")
    xy = planar(est.poses)[:, :2]
    true_xy = np.column_stack([np.interp(est.stamps_ns, truth.stamps_ns, truth.poses[:, i, 3]) for i in (0, 1)])
    return (est.stamps_ns - est.stamps_ns[0]) * 1e-9, np.hypot(*(xy - true_xy).T)


def without_check() -> LocalizeConfig:
    cfg = LocalizeConfig()
    return dataclasses.replace(cfg, amcl=dataclasses.replace(cfg.amcl, alternatives_check=False))


@pytest.mark.parametrize("seed,row_spacing_m", WORLDS)
def test_a_start_one_alley_over_is_relocalised_in_the_right_alley_within_10_s(seed, row_spacing_m, tmp_path):
    run = sim_run(seed, row_spacing_m)
    true_start, spacing = starts(run)
    if row_spacing_m is not None:
        assert spacing == pytest.approx(row_spacing_m)
    wrong = true_start + np.array([0.0, spacing, 0.0])   # the alley on the far side of the next row
    summary = run_localization(run / "ground_truth_map.yaml", run / "bag", tmp_path, initial_pose=wrong,
                               ground_truth=run / "ground_truth.tum")
    # Measured (4 m rows, seeds 0-4; 3 m rows, seeds 0-2; filter seed 0): one relocalisation at 6.0-8.4 s
    # and at 10.0 s on 3 m rows seed 0 (whose right-alley pose joins the pool only at the 6th check),
    # 1.07-1.48 more log-likelihood per beam, the row spacing to within 0.2 m.
    assert len(summary["relocalised"]) == 1
    found = summary["relocalised"][0]
    assert found["at_s"] <= 10.0
    assert found["moved_m"] == pytest.approx(spacing, abs=0.3)
    assert found["gain_per_beam"] >= 0.5
    t_s, error_m = position_errors(tmp_path, run)
    assert error_m[0] == pytest.approx(spacing, abs=0.3)   # it did start in the wrong alley
    # measured after 10 s: RMSE 0.013-0.022 m, max 0.030-0.053 m
    after = error_m[t_s >= 10.0]
    assert np.sqrt(np.mean(after**2)) <= 0.06 and after.max() <= 0.2
    assert relocalised_message(found).startswith(f"at {found['at_s']:.1f} s the scans fit a place ")
    # The summary's convergence and its figures count from the restart: a convergence in the wrong
    # alley before it is not the localisation's (the summary read 0.72 m "after convergence" there).
    assert summary["converged_after_s"] >= found["at_s"] - 0.1
    assert summary["position_rmse_m"] <= 0.1


@pytest.mark.parametrize("seed,row_spacing_m", WORLDS[:2])
def test_without_the_check_the_start_one_alley_over_is_tracked_in_the_wrong_alley(seed, row_spacing_m, tmp_path):
    """What the check is for: the filter alone stays one alley over, here for at least twice the
    10 s the check takes. Measured with levelled sweeps: seed 0 3.9-4.2 m off all run; seed 1 as
    far until 26.2 s, when it loses track and its search ends in the right alley (all run before)."""
    run = sim_run(seed, row_spacing_m)
    true_start, spacing = starts(run)
    summary = run_localization(run / "ground_truth_map.yaml", run / "bag", tmp_path, without_check(),
                               initial_pose=true_start + np.array([0.0, spacing, 0.0]),
                               ground_truth=run / "ground_truth.tum")
    assert summary["relocalised"] == []
    t_s, error_m = position_errors(tmp_path, run)
    assert t_s.max() >= 25.0
    assert np.all(np.abs(error_m[t_s < 20.0] - spacing) <= 0.4)


@pytest.mark.parametrize("seed,row_spacing_m", WORLDS)
def test_a_start_in_the_right_alley_runs_as_without_the_check(seed, row_spacing_m, tmp_path):
    run = sim_run(seed, row_spacing_m)
    true_start, _ = starts(run)
    start = true_start + np.array([0.2, -0.2, np.radians(5.0)])
    checked = run_localization(run / "ground_truth_map.yaml", run / "bag", tmp_path / "checked", initial_pose=start,
                               ground_truth=run / "ground_truth.tum")
    plain = run_localization(run / "ground_truth_map.yaml", run / "bag", tmp_path / "plain", without_check(),
                             initial_pose=start, ground_truth=run / "ground_truth.tum")
    assert checked["relocalised"] == []
    assert (tmp_path / "checked" / "trajectory.tum").read_bytes() == (tmp_path / "plain" / "trajectory.tum").read_bytes()
    assert checked["position_rmse_m"] == plain["position_rmse_m"] <= 0.05
