"""Loop closure for LiDAR-inertial runs: keyframes, place recognition, verification, the graph,
several sessions in one frame. Short simulated runs (30 s, cached): a loop around a short row at
2 m/s, the same loop driven the other way from the far corner (a second session), and coverage
of alike alleys. The odometry barely drifts in 30 s, so a heading drift of 0.2 deg/s (an
uncompensated gyro bias) is laid over it where the closures must correct something."""

import numpy as np
import pytest

from datasets.metrics import ate
from datasets.trajectory_io import read_tum
from slam.config import OdometryConfig
from slam.keyframes import Keyframes
from slam.loop_closure import LoopClosureConfig, SessionsDoNotOverlapError, close_loops
from slam.loop_pipeline import Session, close_session_loops
from slam.odometry_drift import with_heading_drift
from slam.place_recognition import PlaceRecognitionConfig, descriptor_distance, scan_context, shift_to_yaw_rad

DRIFT_RADPS = np.radians(0.2)
FAST = {"robot": {"max_speed_mps": 2.0}, "scan2d": {"enabled": False}, "gnss": {"enabled": False}}
SMALL_WORLD = {"rows": 3, "row_length_m": 6.0}
LOOP = [(-2.5, 2.0), (8.5, 2.0), (8.5, 6.0), (-2.5, 6.0), (-2.5, 2.0), (8.5, 2.0)]
LOOP_BACK = [(8.5, 6.0), (8.5, 2.0), (-2.5, 2.0), (-2.5, 6.0), (8.5, 6.0), (8.5, 2.0)]


def _loop_run(waypoints):
    from datasets.sim import cached_run

    return cached_run("waypoints", 30.0, 0, world=SMALL_WORLD, trajectory={
        "waypoints_xy": [list(p) for p in waypoints], "stop_s": 0.2, "cruise_speed_mps": 2.0, "turn_speed_mps": 0.8},
        **FAST)


def _session(run, drift_radps=0.0):
    from slam.pipeline import run_odometry

    result = run_odometry(run / "bag", None, OdometryConfig())
    trajectory = with_heading_drift(result.trajectory, drift_radps) if drift_radps else result.trajectory
    return Session(run / "bag", result.topics["lidar"], trajectory, result.base_frame, run / "ground_truth.tum")


@pytest.fixture(scope="module")
def loop_session():
    return _session(_loop_run(LOOP))


@pytest.fixture(scope="module")
def drifted_loop(loop_session, tmp_path_factory):
    out = tmp_path_factory.mktemp("loop")
    drifted = Session(loop_session.bag, loop_session.lidar, with_heading_drift(loop_session.trajectory, DRIFT_RADPS),
                      loop_session.base_frame, loop_session.ground_truth)
    summary = {}
    closed = close_session_loops([drifted], LoopClosureConfig(), OdometryConfig(), out, summary)
    return drifted, closed[0], summary["loop_closure"], out


def test_scan_context_finds_the_yaw_between_two_views_of_one_cloud():
    rng = np.random.default_rng(0)
    cloud = np.column_stack([rng.uniform(-30, 30, (4000, 2)), rng.uniform(0, 2, 4000)])
    cloud = cloud[np.hypot(cloud[:, 0], cloud[:, 1]) > 1.0]
    yaw = np.radians(42.0)
    c, s = np.cos(yaw), np.sin(yaw)
    # the same points seen from a frame turned by `yaw`: p_b = R(yaw)^T p_a
    turned = cloud @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    config = PlaceRecognitionConfig()
    distance, shift = descriptor_distance(scan_context(cloud, config), scan_context(turned, config))
    found = shift_to_yaw_rad(shift, config.sectors)
    assert distance < 0.2
    assert abs(np.angle(np.exp(1j * (found - yaw)))) <= np.radians(6.0)  # one sector


def test_a_drifting_loop_is_closed_and_its_error_at_least_halved(drifted_loop):
    drifted, closed, lc, out = drifted_loop
    truth = drifted.ground_truth
    before, after = ate(drifted.trajectory, truth)["rmse_m"], ate(closed, truth)["rmse_m"]
    # measured: 0.2 deg/s over 30 s, ATE 0.39 -> 0.03 m
    assert lc["accepted"] >= 1 and lc["false_accepted"] == 0, lc
    assert after <= 0.5 * before, (before, after)
    assert after <= 0.10
    assert (out / "loop_closures.csv").read_text().count("accepted") == lc["accepted"]
    assert (out / "trajectory.png").stat().st_size > 10_000
    # the files hold the closed trajectory and, beside it, the odometry it was closed from
    written, odometry = read_tum(out / "trajectory.tum"), read_tum(out / "trajectory_odometry.tum")
    np.testing.assert_array_equal(written.stamps_ns, drifted.trajectory.stamps_ns)
    np.testing.assert_allclose(written.poses, closed.poses, atol=1e-6)
    np.testing.assert_array_equal(odometry.stamps_ns, drifted.trajectory.stamps_ns)
    np.testing.assert_allclose(odometry.poses, drifted.trajectory.poses, atol=1e-6)


def test_alike_alleys_give_candidates_but_no_false_closure():
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 30.0, 0, world={"rows": 4, "row_length_m": 12.0},
                     trajectory={"cruise_speed_mps": 2.0, "turn_speed_mps": 0.8}, **FAST)
    session = _session(run, DRIFT_RADPS)
    summary = {}
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        close_session_loops([session], LoopClosureConfig(), OdometryConfig(), Path(tmp), summary)
    lc = summary["loop_closure"]
    # the next alley's keyframes, 4 m away, are proposed; any accepted one must match the truth
    assert lc["radius_candidates"] >= 5, lc
    assert lc["false_accepted"] == 0, lc


def test_two_sessions_started_apart_end_in_one_frame(loop_session, tmp_path):
    back = _session(_loop_run(LOOP_BACK))
    summary = {}
    closed = close_session_loops([loop_session, back], LoopClosureConfig(), OdometryConfig(), tmp_path, summary)
    lc = summary["loop_closure"]
    assert lc["false_accepted"] == 0, lc
    # session 1 lands in session 0's frame: one alignment of session 0 onto the truth fits both
    from datasets.metrics import matched_poses, umeyama

    truth0, truth1 = loop_session.ground_truth, back.ground_truth
    est, ref, _ = matched_poses(closed[0], truth0)
    R, t, _ = umeyama(est[:, :3, 3], ref[:, :3, 3], with_scale=False)
    est1, ref1, _ = matched_poses(closed[1], truth1)
    error1 = np.linalg.norm(est1[:, :3, 3] @ R.T + t - ref1[:, :3, 3], axis=1)
    assert np.sqrt(np.mean(error1 ** 2)) <= 0.15, np.sqrt(np.mean(error1 ** 2))
    written = read_tum(tmp_path / "trajectory_session1.tum")  # the closed poses of session 1
    assert written.stamps_ns.tolist() == closed[1].stamps_ns.tolist()
    np.testing.assert_allclose(written.poses, closed[1].poses, atol=1e-6)


def test_sessions_that_never_overlap_are_one_error_naming_them():
    rng = np.random.default_rng(1)

    def keyframes(session, offset):
        poses = np.tile(np.eye(4), (3, 1, 1))
        poses[:, 0, 3] = [0.0, 2.0, 4.0]
        clouds = [(rng.uniform(-20, 20, (3000, 3)) * [1, 1, 0.05] + [0, 0, 1 + offset]).astype(np.float32)
                  for _ in range(3)]
        kf = Keyframes(np.arange(3) * 10**9, poses, np.array([0.0, 2.0, 4.0]), clouds, np.full(3, session),
                       [f"bag{session}"])
        return kf

    joined = Keyframes.joined([keyframes(0, 0.0), keyframes(1, 5.0)])
    with pytest.raises(SessionsDoNotOverlapError, match=r"session\(s\) bag1 share no verified place with the others"):
        close_loops(joined, LoopClosureConfig())


def test_a_prior_map_folder_without_a_run_is_one_line_and_exit_status_1(tmp_path):
    from typer.testing import CliRunner

    from slam.cli import map_app

    bag = tmp_path / "bag"
    bag.mkdir()
    result = CliRunner().invoke(map_app, [str(bag), "--prior-map", str(tmp_path / "old"), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "no summary.json of an orchard-map run there" in lines[0], result.output
