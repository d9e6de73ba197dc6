"""2D SLAM (`slam.slam2d`): a simulated laser log with known truth, and slices of the Intel log.

The simulated world is a ring corridor (outer walls 24 x 16 m around a 14 x 6 m block) with
pillars and alcoves so that no stretch of corridor is featureless; the robot drives the ring one
and a half times at 0.1 m per scan; its odometry drifts in heading (0.4 deg per metre) and
scale (2 %). Scans are ray-cast exactly against the wall segments, with 1 cm range noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from datasets.records import LaserScan2D
from slam.pose2d import between, compose, to_matrix4
from slam.slam2d_config import Slam2dConfig
from slam.slam2d_eval import relation_error, relations, se2_alignment, trajectory_error
from slam.slam2d_pipeline import run_slam2d
from tests.conftest import require_file

BEAMS = 181
MAX_RANGE_M = 20.0


def _box(x0, y0, x1, y1):
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


def ring_world() -> np.ndarray:
    """(S, 4) wall segments x0 y0 x1 y1 (m)."""
    segments = _box(0, 0, 24, 16) + _box(5, 5, 19, 11)
    for x, y in [(2.5, 0.6), (9, 0.5), (15.5, 0.7), (21.5, 0.5), (23.3, 8), (21, 15.4), (13, 15.5), (6.5, 15.3),
                 (0.6, 9.5), (0.7, 4), (7, 4.6), (16, 11.4), (18.6, 8)]:
        segments += _box(x - 0.3, y - 0.3, x + 0.3, y + 0.3)
    return np.array(segments, np.float64)


def ray_cast(segments: np.ndarray, pose_xyt: np.ndarray, angles_rad: np.ndarray) -> np.ndarray:
    """(B,) range to the nearest segment along each beam, inf when none within MAX_RANGE_M."""
    d = np.stack([np.cos(pose_xyt[2] + angles_rad), np.sin(pose_xyt[2] + angles_rad)], axis=1)   # (B, 2)
    p, q = segments[:, :2], segments[:, 2:] - segments[:, :2]                                      # (S, 2)
    denom = d[:, None, 0] * q[None, :, 1] - d[:, None, 1] * q[None, :, 0]                         # (B, S)
    w = p - pose_xyt[:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * q[None, :, 1] - w[None, :, 1] * q[None, :, 0]) / denom
        u = (w[None, :, 0] * d[:, None, 1] - w[None, :, 1] * d[:, None, 0]) / denom
    hit = (np.abs(denom) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    r = np.where(hit, t, np.inf).min(axis=1)
    return np.where(r <= MAX_RANGE_M, r, np.inf)


def ring_path(step_m: float = 0.1, laps: float = 1.5, turn_step_rad: float = np.radians(10)) -> np.ndarray:
    """(N, 3) poses along the corridor centre line (2.5 m from the walls), counter-clockwise,
    turning on the spot at the corners in `turn_step_rad` steps."""
    corners = np.array([[2.5, 2.5], [21.5, 2.5], [21.5, 13.5], [2.5, 13.5]])
    poses, travelled, total = [], 0.0, laps * 2 * (19.0 + 11.0)
    leg = 0
    while travelled < total:  # one leg (a handful) per iteration
        a, b = corners[leg % 4], corners[(leg + 1) % 4]
        yaw = np.arctan2(*(b - a)[::-1])
        n = int(round(np.linalg.norm(b - a) / step_m))
        f = np.arange(n) / n
        poses.append(np.column_stack([a + f[:, None] * (b - a), np.full(n, yaw)]))
        turns = yaw + turn_step_rad * np.arange(1, int(round(np.pi / 2 / turn_step_rad)))
        poses.append(np.column_stack([np.tile(b, (len(turns), 1)), turns]))
        travelled += np.linalg.norm(b - a)
        leg += 1
    path = np.vstack(poses)
    path[:, 2] = np.arctan2(np.sin(path[:, 2]), np.cos(path[:, 2]))
    return path


def simulated_log(seed: int = 0):
    """(scans, true poses (N, 3), odometry poses (N, 3))."""
    rng = np.random.default_rng(seed)
    truth = ring_path()
    segments = ring_world()
    angles = np.linspace(-np.pi / 2, np.pi / 2, BEAMS)
    scans = []
    for k, pose in enumerate(truth):  # one vectorised ray cast per scan
        r = ray_cast(segments, pose, angles)
        r = r + rng.normal(0, 0.01, r.shape)
        scans.append(LaserScan2D(int(k * 2e8), -np.pi / 2, np.pi / (BEAMS - 1), r, 0.01, MAX_RANGE_M))
    steps = between(truth[:-1], truth[1:])
    dist = np.linalg.norm(steps[:, :2], axis=1)
    noisy = steps.copy()
    noisy[:, :2] *= 1.02
    noisy[:, 2] += np.radians(0.4) * dist + rng.normal(0, np.radians(0.1), len(dist))
    noisy[:, :2] += rng.normal(0, 0.005, (len(dist), 2))
    odom = [truth[0]]
    for step in noisy:  # composing the odometry chain, one step per scan
        odom.append(compose(odom[-1], step))
    return scans, truth, np.array(odom)


@pytest.fixture(scope="module")
def ring_runs():
    scans, truth, odom = simulated_log()
    with_loops = run_slam2d(scans, to_matrix4(odom), Slam2dConfig())
    without = run_slam2d(scans, to_matrix4(odom), Slam2dConfig(loop_closure=False))
    return truth, odom, with_loops, without


def _end_error_m(est_xyt, truth_xyt):
    """End-point error after aligning the first pose (the start is where it was)."""
    start = compose(truth_xyt[0], between(est_xyt[0], est_xyt[-1]))
    return float(np.hypot(*(start[:2] - truth_xyt[-1, :2])))


def test_loop_closure_brings_the_end_point_error_below_a_tenth_of_the_odometrys(ring_runs):
    truth, odom, with_loops, without = ring_runs
    odom_end = _end_error_m(odom, truth)
    slam_end = _end_error_m(with_loops.poses_xyt, truth)
    assert odom_end > 2.0   # the odometry drifts metres over the 90 m
    assert slam_end < 0.1 * odom_end
    assert slam_end < 0.10
    assert with_loops.summary["loop_closures_accepted"] >= 5


def test_loop_closure_beats_the_front_end_alone_on_trajectory_error(ring_runs):
    truth, odom, with_loops, without = ring_runs
    ate_loops = trajectory_error(with_loops.poses_xyt, truth)["ate_rmse_m"]
    ate_front = trajectory_error(without.poses_xyt, truth)["ate_rmse_m"]
    ate_odom = trajectory_error(odom, truth)["ate_rmse_m"]
    assert ate_loops < 0.05
    assert ate_loops < ate_front < ate_odom


def test_no_false_loop_closure_is_accepted_in_the_ring(ring_runs):
    truth, _, with_loops, _ = ring_runs
    kf = with_loops.keyframe_scans
    for c in with_loops.closures:
        if c.status != "accepted":
            continue
        true_rel = between(truth[kf[c.old]], truth[kf[c.new]])
        assert np.hypot(*(true_rel[:2] - c.measured_xyt[:2])) < 0.1


def test_relation_error_on_the_ring_is_centimetres(ring_runs):
    truth, _, with_loops, _ = ring_runs
    stamps = np.arange(len(truth)) * 200_000_000
    i, j = relations(truth, stamps, window_s=10.0, near_m=1.0)
    err = relation_error(with_loops.poses_xyt, truth, i, j)
    assert err["trans_mean_m"] < 0.02


def test_se2_alignment_recovers_a_known_motion():
    rng = np.random.default_rng(1)
    ref = np.column_stack([rng.uniform(-5, 5, (50, 2)), rng.uniform(-3, 3, 50)])
    A = np.array([1.5, -2.0, 0.7])
    est = compose(between(A, np.zeros(3)), ref)      # est = A^-1 * ref
    np.testing.assert_allclose(se2_alignment(est, ref), A, atol=1e-9)
    assert trajectory_error(est, ref)["ate_rmse_m"] < 1e-9


def test_a_bad_setting_is_refused_with_its_name():
    with pytest.raises(ValueError, match="slam2d.loop_min_score must be in"):
        Slam2dConfig(loop_min_score=1.5)
    with pytest.raises(ValueError, match="slam2d.robust_loops must be one of huber, cauchy, none"):
        Slam2dConfig(robust_loops="tukey")


# --- real data: the first minutes of Intel ------------------------------------------------------
INTEL_MINUTES = 8.0


@pytest.fixture(scope="module")
def intel_slice(shared_data):
    from datasets.carmen import read_carmen
    from datasets.carmen_reference import reference_for_scans
    from slam.pose2d import from_matrix

    log = read_carmen(require_file(shared_data / "carmen" / "intel.clf.bz2"))
    stamps = log.scan_stamps_ns
    n = int(np.searchsorted(stamps, stamps[0] + INTEL_MINUTES * 60e9))
    result = run_slam2d(log.scans[:n], log.scan_laser_poses.poses[:n])
    idx, ref = reference_for_scans(log, require_file(shared_data / "carmen" / "intel-corrected.log.gz"))
    keep = idx < n
    return result, idx[keep], from_matrix(ref.poses[keep]), ref.stamps_ns[keep], from_matrix(log.scan_laser_poses.poses)


def test_intel_first_minutes_relation_error_is_a_few_centimetres(intel_slice):
    result, idx, ref_xyt, stamps, odom_all = intel_slice
    i, j = relations(ref_xyt, stamps)
    slam = relation_error(result.poses_xyt[idx], ref_xyt, i, j)
    odom = relation_error(odom_all[idx], ref_xyt, i, j)
    assert slam["trans_mean_m"] < 0.06           # measured 0.045 +- 0.043 m over 485 relations
    assert slam["trans_mean_m"] < 0.05 * odom["trans_mean_m"]
    assert slam["rot_mean_deg"] < 0.6            # measured 0.38 deg


def test_intel_first_minutes_rotation_error_falls_with_the_scans_refined_on_the_final_map(intel_slice):
    result, idx, ref_xyt, stamps, _ = intel_slice
    i, j = relations(ref_xyt, stamps)
    # measured 0.393 deg with each scan where the front end left it, 0.328 refined on the final map
    assert relation_error(result.poses_xyt[idx], ref_xyt, i, j)["rot_mean_deg"] < 0.35


@pytest.mark.xfail(strict=True, reason="Intel, first 8 minutes: relation error 0.045 +- 0.043 m against the published "
                                       "graph-mapping 0.031 +- 0.026 m (whole log: 0.037 +- 0.028 m, benchmarks/slam2d.py); "
                                       "pairwise ICP of well-overlapping relation scans differs from the corrected "
                                       "poses by 0.035 m (median 0.024), from the SLAM by 0.018 (0.008); relations "
                                       "turning 90-180 deg (39 %) average 0.042 m, and across such turns ICP bridged "
                                       "through the scan halfway differs from the corrected poses by 0.037 m, from the "
                                       "SLAM by 0.015 m; on the 52 of 134 consecutive reference poses whose pairwise ICP is "
                                       "well conditioned, ICP differs from the reference by 0.023 m and from the SLAM by "
                                       "0.007 m. The slice's error lies in its first minute (0.058 m, 140 relations) and "
                                       "at 300-360 s (0.057 m, 108), whose relations ICP cannot arbitrate (turns, corridors); "
                                       "tighter edge floors or odometry prior leave it at 0.0449-0.0454 m; an odometry "
                                       "calibration learnt from the matches (Intel: distance x 0.96-0.97, turns x 0.97, "
                                       "1.9-2.6 deg/m heading drift, laser 6-10 cm ahead of the turning centre) at "
                                       "0.0439-0.0448 m (whole log 0.0357 -> 0.0358-0.0364). Where ICP can arbitrate, the error "
                                       "is the reference's own")
def test_intel_first_minutes_relation_error_equals_the_published_graph_mapping(intel_slice):
    result, idx, ref_xyt, stamps, _ = intel_slice
    i, j = relations(ref_xyt, stamps)
    assert relation_error(result.poses_xyt[idx], ref_xyt, i, j)["trans_mean_m"] <= 0.031


def test_intel_first_minutes_trajectory_error_is_under_a_decimetre(intel_slice):
    result, idx, ref_xyt, _, odom_all = intel_slice
    slam = trajectory_error(result.poses_xyt[idx], ref_xyt)
    odom = trajectory_error(odom_all[idx], ref_xyt)
    assert slam["ate_rmse_m"] < 0.10
    assert slam["ate_rmse_m"] < 0.05 * odom["ate_rmse_m"]


def write_carmen_log(path, scans, odom_xyt) -> None:
    """A CARMEN log of FLASER lines (the odometry pose as laser and robot pose; no return = 81.83 m)
    and an ODOM line at each scan."""
    lines = ["PARAM robot_front_laser_max 80.0 nohost 0.0", "PARAM robot_frontlaser_offset 0.0 nohost 0.0"]
    for scan, pose in zip(scans, odom_xyt):  # one line per scan
        r = np.where(np.isfinite(scan.ranges_m), scan.ranges_m, 81.83)
        t = scan.stamp_ns * 1e-9
        p = " ".join(f"{v:.6f}" for v in pose)
        lines.append(f"FLASER {len(r)} {' '.join(f'{v:.4f}' for v in r)} {p} {p} {t:.6f} sim {t:.6f}")
        lines.append(f"ODOM {p} 0.5 0.0 0.0 {t:.6f} sim {t:.6f}")
    path.write_text("\n".join(lines) + "\n")


def test_orchard_map_maps_a_laser_log_without_poses_by_slam(tmp_path):
    from datasets.trajectory_io import read_tum
    from slam.map_pipeline import build_map
    from slam.pose2d import from_matrix

    scans, truth, odom = simulated_log(seed=3)
    write_carmen_log(tmp_path / "ring.clf", scans, odom)
    summary = build_map(tmp_path / "ring.clf", tmp_path / "out")
    out = tmp_path / "out"
    for name in ("map.yaml", "map_clean.yaml", "trajectory.tum", "trajectory.png", "loop_closures.csv", "map.png"):
        assert (out / name).exists(), name
    assert summary["poses"] == "2D SLAM on the log's scans and odometry"
    est = from_matrix(read_tum(out / "trajectory.tum").poses)
    assert trajectory_error(est, truth)["ate_rmse_m"] < 0.03
    rows = (out / "loop_closures.csv").read_text().splitlines()
    assert rows[0].startswith("old_keyframe,new_keyframe,old_scan,new_scan,status")
    assert sum(",accepted," in r for r in rows) == summary["slam2d"]["loop_closures_accepted"] >= 5


def test_orchard_map_maps_a_laserscan_bag_with_wheel_odometry_by_slam(tmp_path):
    from datasets.carmen_bag import carmen_to_bag
    from datasets.trajectory_io import read_tum
    from slam.map_pipeline import build_map
    from slam.pose2d import from_matrix

    scans, truth, odom = simulated_log(seed=4)
    scans, truth, odom = scans[:300], truth[:300], odom[:300]   # 30 m of corridor, two corners
    write_carmen_log(tmp_path / "ring.clf", scans, odom)
    carmen_to_bag(tmp_path / "ring.clf", tmp_path / "bag")
    summary = build_map(tmp_path / "bag", tmp_path / "out")
    assert summary["poses"].startswith("2D SLAM on the scans and wheel odometry")
    est = from_matrix(read_tum(tmp_path / "out" / "trajectory.tum").poses)
    assert len(est) == len(truth)
    assert trajectory_error(est, truth)["ate_rmse_m"] < 0.03
    assert trajectory_error(odom, truth)["ate_rmse_m"] > 0.1


def test_a_bad_slam2d_setting_in_the_config_is_one_line_and_exit_status_1(tmp_path):
    from typer.testing import CliRunner

    from slam.cli import map_app

    scans, _, odom = simulated_log()
    write_carmen_log(tmp_path / "ring.clf", scans[:20], odom[:20])
    (tmp_path / "bad.yaml").write_text("slam2d:\n  loop_min_score: 1.5\n")
    result = CliRunner().invoke(map_app, [str(tmp_path / "ring.clf"), "--config", str(tmp_path / "bad.yaml"),
                                          "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip() == "orchard-map: error: slam2d: slam2d.loop_min_score must be in [0, 1], got 1.5"


def test_a_submap_leaves_out_returns_that_travel_with_the_sensor():
    """Three keyframes 0.25 m apart along x see a static wall at x = 5 m and, each, an arc of the
    ground 4 m around itself (a planar scan cut from a 3D sweep's height band): only the wall
    stays; a keyframe alone keeps all its points (nothing can confirm them yet)."""
    from slam.submap2d import build_submap

    poses = np.array([[0.25 * k, 0.0, 0.0] for k in range(3)])
    wall = np.column_stack([np.full(81, 5.0), np.linspace(-2.0, 2.0, 81)])
    arc = np.linspace(-0.6, 0.6, 100)                                           # across the motion
    ground = 4.0 * np.column_stack([np.cos(arc + np.pi), np.sin(arc + np.pi)])   # behind the sensor
    scans = [np.vstack([wall - pose[:2], ground]) for pose in poses]
    submap = build_submap(scans, poses, np.arange(3), 0.05, 0.07, 1.0, 5, 0.05, 0.1, 0.2)
    points = submap.points.points_xy
    assert np.abs(points[:, 0] - 5.0).max() < 1e-9 and len(points) >= 78 and np.ptp(points[:, 1]) >= 3.95
    alone = build_submap(scans, poses, np.arange(1), 0.05, 0.07, 1.0, 5, 0.05, 0.1, 0.2)
    unfiltered = build_submap(scans, poses, np.arange(1), 0.05, 0.07, 1.0, 5, 0.05)
    np.testing.assert_array_equal(alone.points.points_xy, unfiltered.points.points_xy)
