"""Metrics against ground truth and cross-checked against evo on the same inputs.

Where the definitions match, agreement is within 1e-6. Where they differ (documented per test):
- association: ours is one-to-one, evo's may pair one reference pose twice (the inputs here make
  both one-to-one, so they agree);
- RPE over a distance: ours takes pairs from the reference, evo from the estimate unless
  `pairs_from_reference=True` (used here); with all_pairs evo takes, from each pose, the pose whose
  distance is closest to delta within a tolerance, ours the first that reaches delta;
- KITTI segment errors: evo has no such metric; the segments are checked against a literal port
  of the devkit loop, and each segment's error against evo's `relative_se3` / `so3_log_angle`.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets.errors import DatasetError
from datasets.metrics import ate, kitti_errors, kitti_segment_errors, rpe, travelled_m, umeyama
from datasets.records import Trajectory
from datasets.transforms import from_xyz_rpy, invert


def wandering_reference(n=1500, seed=0, step_m=0.7):
    """A 3D path with turning, pitching and rolling, 10 Hz, about n * step_m metres long."""
    rng = np.random.default_rng(seed)
    rates = np.cumsum(rng.normal(scale=[0.002, 0.002, 0.01], size=(n, 3)), axis=0)
    rates = np.clip(rates, -0.05, 0.05)
    poses = np.tile(np.eye(4), (n, 1, 1))
    for k in range(1, n):  # building the test input, not a metric
        step = from_xyz_rpy(step_m, 0, 0, *rates[k])
        poses[k] = poses[k - 1] @ step
    stamps = 1_600_000_000_000_000_000 + np.arange(n) * 100_000_000
    return Trajectory(stamps, poses, "map")


def drifting_estimate(ref, seed=1, scale=1.0, T_offset=None, jitter_ns=2_000_000):
    """ref with random-walk drift in translation and rotation, an optional scale and rigid offset."""
    rng = np.random.default_rng(seed)
    n = len(ref)
    drift = np.tile(np.eye(4), (n, 1, 1))
    drift[:, :3, 3] = np.cumsum(rng.normal(scale=0.01, size=(n, 3)), axis=0)
    drift[:, :3, :3] = Rotation.from_rotvec(np.cumsum(rng.normal(scale=2e-4, size=(n, 3)), axis=0)).as_matrix()
    poses = ref.poses @ drift
    poses[:, :3, 3] *= scale
    if T_offset is not None:
        poses = T_offset @ poses
    stamps = ref.stamps_ns + rng.integers(-jitter_ns, jitter_ns + 1, n)
    return Trajectory(stamps, poses, "odom")


def evo_pair(est, ref):
    from evo.core import sync
    from evo.core.trajectory import PoseTrajectory3D

    evo_ref = PoseTrajectory3D(timestamps=ref.stamps_ns * 1e-9, poses_se3=list(ref.poses))
    evo_est = PoseTrajectory3D(timestamps=est.stamps_ns * 1e-9, poses_se3=list(est.poses))
    return sync.associate_trajectories(evo_ref, evo_est, max_diff=0.01)


@pytest.fixture(scope="module")
def ref():
    return wandering_reference()


OFFSET = from_xyz_rpy(12.0, -5.0, 3.0, 0.1, -0.2, 1.3)


def test_umeyama_recovers_a_known_similarity_and_matches_evo():
    from evo.core.geometry import umeyama_alignment

    rng = np.random.default_rng(0)
    src = rng.normal(size=(200, 3)) * [10, 5, 1]
    R_true = Rotation.from_euler("zyx", [40, -10, 5], degrees=True).as_matrix()
    dst = 1.7 * src @ R_true.T + [1.0, -2.0, 3.0] + rng.normal(scale=1e-3, size=(200, 3))
    R, t, s = umeyama(src, dst, with_scale=True)
    np.testing.assert_allclose(R, R_true, atol=1e-4)
    assert s == pytest.approx(1.7, abs=1e-4)
    np.testing.assert_allclose(t, [1.0, -2.0, 3.0], atol=1e-3)
    R_e, t_e, s_e = umeyama_alignment(src.T, dst.T, True)
    np.testing.assert_allclose(R, R_e, atol=1e-12)
    np.testing.assert_allclose(t, t_e, atol=1e-10)
    assert s == pytest.approx(s_e, abs=1e-12)
    with pytest.raises(DatasetError, match=r"umeyama: degenerate point set \(5 points, all on one point or line\)"):
        umeyama(np.ones((5, 3)), np.ones((5, 3)), with_scale=False)


@pytest.mark.parametrize("poses", [1, 2, "line"])
def test_a_run_too_short_for_umeyama_is_aligned_by_its_first_pose(ref, poses):
    # One scan (an Ouster capture), two, or a straight drive: before, ATE failed the whole command
    # with "umeyama: degenerate point set".
    if poses == "line":
        line = np.tile(np.eye(4), (5, 1, 1))
        line[:, 0, 3] = np.arange(5.0)
        ref = Trajectory(ref.stamps_ns[:5], line, "map")
        poses = 5
    part = Trajectory(ref.stamps_ns[:poses], ref.poses[:poses], "map")
    moved = Trajectory(part.stamps_ns, OFFSET @ part.poses, "odom")
    moved_poses = moved.poses.copy()
    moved_poses[-1, :3, 3] += [0.0, 0.03, 0.04]  # the last pose 5 cm off
    result = ate(Trajectory(part.stamps_ns, moved_poses, "odom"), part, align="se3")
    assert result["n"] == poses and result["max_m"] == pytest.approx(0.05 if poses > 1 else 0.0, abs=1e-9)


def test_ate_of_a_rigidly_moved_copy_is_zero_after_se3_alignment_and_the_offset_without(ref):
    moved = Trajectory(ref.stamps_ns, OFFSET @ ref.poses, "odom")
    result = ate(moved, ref, align="se3")
    assert result["rmse_m"] < 1e-9 and result["rot_rmse_deg"] < 1e-6 and result["n"] == len(ref)
    shifted = Trajectory(ref.stamps_ns, from_xyz_rpy(3.0, 4.0, 0.0) @ ref.poses, "odom")
    result = ate(shifted, ref, align="none")
    assert result["rmse_m"] == pytest.approx(5.0, abs=1e-9)
    assert result["max_m"] == pytest.approx(5.0, abs=1e-9)


def test_ate_sim3_recovers_the_scale_of_a_scaled_copy(ref):
    poses = ref.poses.copy()
    poses[:, :3, 3] *= 0.5
    result = ate(Trajectory(ref.stamps_ns, OFFSET @ poses), ref, align="sim3")
    assert result["scale"] == pytest.approx(2.0, abs=1e-9)
    assert result["rmse_m"] < 1e-8
    assert ate(Trajectory(ref.stamps_ns, OFFSET @ poses), ref, align="se3")["scale"] == 1.0


@pytest.mark.parametrize("align", ["se3", "sim3", "none"])
def test_ate_matches_evo_ape(ref, align):
    from evo.core.metrics import APE, PoseRelation, StatisticsType

    est = drifting_estimate(ref, scale=1.1 if align == "sim3" else 1.0, T_offset=OFFSET if align != "none" else None)
    ours = ate(est, ref, align=align)
    evo_ref, evo_est = evo_pair(est, ref)
    if align != "none":
        evo_est.align(evo_ref, correct_scale=align == "sim3")
    ape = APE(PoseRelation.translation_part)
    ape.process_data((evo_ref, evo_est))
    assert ours["n"] == evo_ref.num_poses == len(ref)
    for key, stat in (("rmse_m", StatisticsType.rmse), ("mean_m", StatisticsType.mean),
                      ("median_m", StatisticsType.median), ("max_m", StatisticsType.max)):
        assert ours[key] == pytest.approx(ape.get_statistic(stat), abs=1e-6)
    ape_rot = APE(PoseRelation.rotation_angle_deg)
    ape_rot.process_data((evo_ref, evo_est))
    assert ours["rot_rmse_deg"] == pytest.approx(ape_rot.get_statistic(StatisticsType.rmse), abs=1e-6)
    assert ours["rmse_m"] > 0.1  # the drift is really measured


@pytest.mark.parametrize("delta, unit, all_pairs", [(10, "frames", False), (10, "frames", True), (1, "frames", False),
                                                    (10.0, "m", False), (50.0, "m", False)])
def test_rpe_matches_evo_rpe(ref, delta, unit, all_pairs):
    from evo.core.metrics import RPE, PoseRelation, StatisticsType, Unit

    est = drifting_estimate(ref, T_offset=OFFSET)
    ours = rpe(est, ref, delta=delta, unit=unit, all_pairs=all_pairs)
    evo_ref, evo_est = evo_pair(est, ref)
    evo_unit = Unit.frames if unit == "frames" else Unit.meters
    for relation, prefix, suffix in ((PoseRelation.translation_part, "trans_", "_m"),
                                     (PoseRelation.rotation_angle_deg, "rot_", "_deg")):
        metric = RPE(relation, delta=delta, delta_unit=evo_unit, all_pairs=all_pairs, pairs_from_reference=True)
        metric.process_data((evo_ref, evo_est))
        assert ours["n"] == len(metric.error)
        for name, stat in (("rmse", StatisticsType.rmse), ("mean", StatisticsType.mean), ("max", StatisticsType.max)):
            assert ours[f"{prefix}{name}{suffix}"] == pytest.approx(metric.get_statistic(stat), abs=1e-6)
    assert ours["trans_rmse_m"] > 0.01


def test_rpe_over_distance_from_every_pose_reaches_delta_on_the_reference(ref):
    est = drifting_estimate(ref)
    ours = rpe(est, ref, delta=20.0, unit="m", all_pairs=True)
    dist = travelled_m(ref.poses)
    # A segment from every pose that still has 20 m of path ahead of it.
    assert ours["n"] == int(np.count_nonzero(dist[-1] - dist >= 20.0))
    frames = rpe(est, ref, delta=29, unit="frames", all_pairs=True)  # 29 frames * 0.7 m ~ 20 m
    assert ours["trans_rmse_m"] == pytest.approx(frames["trans_rmse_m"], rel=0.1)


def test_rpe_rejects_bad_deltas(ref):
    with pytest.raises(DatasetError, match="RPE: a frame delta must be a positive integer, got 2.5"):
        rpe(ref, ref, delta=2.5, unit="frames")
    with pytest.raises(DatasetError, match="RPE: unknown delta unit 'deg' \\(expected m or frames\\)"):
        rpe(ref, ref, delta=1, unit="deg")
    with pytest.raises(DatasetError, match="RPE: no pose pairs 5000.0 m apart among 1500 matched poses"):
        rpe(ref, ref, delta=5000.0, unit="m")


def devkit_segments(ref_poses, lengths, step):
    """A literal port of the KITTI devkit's segment search (trajectoryDistances + lastFrameFromSegmentLength)."""
    dist = [0.0]
    for k in range(1, len(ref_poses)):
        dist.append(dist[-1] + float(np.linalg.norm(ref_poses[k, :3, 3] - ref_poses[k - 1, :3, 3])))
    pairs = []
    for first in range(0, len(ref_poses), step):
        for length in lengths:
            last = next((k for k in range(first, len(dist)) if dist[k] > dist[first] + length), -1)
            if last != -1:
                pairs.append((first, last, length))
    return pairs


def test_kitti_errors_match_the_devkit_segments_and_evo_relative_errors(ref):
    from evo.core import lie_algebra as lie

    est = drifting_estimate(ref, T_offset=OFFSET, jitter_ns=0)
    lengths = (100.0, 200.0, 400.0, 800.0)
    ours = kitti_errors(est, ref, lengths_m=lengths)
    pairs = devkit_segments(ref.poses, lengths, 10)
    t_err, r_err = [], []
    for i, j, length in pairs:
        E = lie.relative_se3(lie.relative_se3(est.poses[i], est.poses[j]), lie.relative_se3(ref.poses[i], ref.poses[j]))
        t_err.append(np.linalg.norm(E[:3, 3]) / length)
        r_err.append(lie.so3_log_angle(E[:3, :3]) / length)
    assert ours["n_segments"] == len(pairs)
    assert ours["t_err_pct"] == pytest.approx(100 * np.mean(t_err), abs=1e-6)
    assert ours["r_err_deg_per_m"] == pytest.approx(np.degrees(np.mean(r_err)), abs=1e-6)
    per_length = kitti_segment_errors(est, ref, lengths_m=lengths)
    assert sum(t.size for t, _ in per_length.values()) == len(pairs)
    assert set(ours["by_length"]) == set(lengths)


def test_kitti_error_of_a_two_percent_stretched_straight_run_is_two_percent():
    n = 3000
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = 0.1 * np.arange(n)  # 300 m straight
    ref = Trajectory(np.arange(n) * 100_000_000, poses)
    stretched = poses.copy()
    stretched[:, 0, 3] *= 1.02
    result = kitti_errors(Trajectory(ref.stamps_ns, stretched), ref, lengths_m=(50.0, 100.0, 200.0))
    # A segment ends at the first pose beyond L: chord L + 0.1 m, so 2 % * (1 + 0.1 / L).
    assert result["t_err_pct"] == pytest.approx(2.0, abs=0.005)
    assert result["r_err_deg_per_m"] == pytest.approx(0.0, abs=1e-9)


def test_kitti_errors_on_a_short_run_say_to_pass_shorter_lengths(ref):
    short = Trajectory(ref.stamps_ns[:100], ref.poses[:100])
    with pytest.raises(DatasetError, match=r"KITTI errors: the reference is 69.3 m long, shorter than every segment "
                                           r"length \(100..800 m\); pass shorter lengths_m"):
        kitti_errors(short, short)


def test_metrics_without_common_stamps_name_both_trajectories(ref):
    late = Trajectory(ref.stamps_ns + 10**12, ref.poses)
    with pytest.raises(DatasetError, match=r"no matching stamps between estimate \(1500 poses\) and reference "
                                           r"\(1500 poses\) within 0.01 s"):
        ate(late, ref)
    with pytest.raises(DatasetError, match="unknown alignment 'se2' \\(expected se3, sim3 or none\\)"):
        ate(ref, ref, align="se2")
