"""The LiDAR-only odometry in time segments on several processes: the plan, the join, and errors
of a segment's process raised here as the one line they are, not as a traceback from the process."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.errors import CalibrationError
from calibration.segments import JOIN_MARGIN_S, Segment, SegmentRun, join, plan, run_segments
from datasets.bag_writer import BagWriter
from datasets.records import LidarScan
from datasets.transforms import make_T
from slam.errors import SlamError

T0 = 1_700_000_000_000_000_000


def test_short_recordings_and_one_core_keep_one_process():
    assert plan(0.0, 25.0, 2, 5.0, 30.0) == [Segment(None, None)]
    assert plan(0.1, 300.0, 1, 5.0, 30.0) == [Segment(None, None)]


def test_segments_share_the_sweeps_to_register_and_overlap_by_the_warm_up():
    first, second = plan(0.0, 145.0, 2, 5.0, 30.0)
    assert first.start_s is None and second.end_s is None
    assert second.start_s == pytest.approx(70.0)  # each process registers 75 s: 145 s and one warm-up
    assert first.end_s == pytest.approx(70.0 + 5.0 + JOIN_MARGIN_S)
    many = plan(0.0, 300.0, 16, 5.0, 30.0)
    assert len(many) == 10  # no segment shorter than 30 s
    starts = [s.start_s for s in many[1:]]
    np.testing.assert_allclose(np.diff(starts), np.diff(starts)[0])


def _truth(t_s):
    R = Rotation.from_rotvec(np.column_stack([0.1 * np.sin(t_s), 0.2 * np.cos(0.5 * t_s), 0.7 * t_s])).as_matrix()
    return np.stack([make_T(r, [np.cos(t), np.sin(t), 0.1 * t]) for r, t in zip(R, t_s)])


def _run(stamps_ns, poses):
    return SegmentRun(stamps_ns, poses, "odom", "lidar_link", {}, 0.0)


def test_a_later_segment_is_put_into_the_first_ones_frame_after_its_warm_up():
    stamps = T0 + np.arange(200, dtype=np.int64) * 100_000_000  # 10 Hz, 20 s
    truth = _truth((stamps - T0) * 1e-9)
    first = truth[:120].copy()
    first[101:] = first[101:] @ make_T(np.eye(3), [0.5, 0, 0])  # past the join: never used
    elsewhere = make_T(Rotation.from_rotvec([0.3, -0.2, 2.0]).as_matrix(), [4.0, -3.0, 1.0])
    second = elsewhere @ truth[80:]
    second[:20] = second[:20] @ make_T(Rotation.from_rotvec([0.05, 0, 0]).as_matrix(), [0.2, 0, 0])  # its warm-up
    joined = join([_run(stamps[:120], first), _run(stamps[80:], second)], 2.0)
    np.testing.assert_array_equal(joined.stamps_ns, stamps)
    np.testing.assert_allclose(joined.poses, truth, atol=1e-9)


def test_segments_without_a_shared_sweep_after_the_warm_up_are_refused():
    stamps = T0 + np.arange(100, dtype=np.int64) * 100_000_000
    poses = _truth((stamps - T0) * 1e-9)
    with pytest.raises(CalibrationError, match=r"^the LiDAR odometry's segments share no sweep after 2 s of warm-up "
                                               r"\(from .* s\): the recording has a gap in its sweeps$"):
        join([_run(stamps[:40], poses[:40]), _run(stamps[30:], poses[30:])], 2.0)


def _bag(path, seconds=4.0):
    rng = np.random.default_rng(0)
    walls = np.vstack([np.column_stack([rng.uniform(-5, 5, 400), rng.uniform(-5, 5, 400), np.full(400, z)]) for z in (-1.0, 2.0)]
                      + [np.column_stack([np.full(400, x), rng.uniform(-5, 5, 400), rng.uniform(-1, 2, 400)]) for x in (-5.0, 5.0)]
                      + [np.column_stack([rng.uniform(-5, 5, 400), np.full(400, y), rng.uniform(-1, 2, 400)]) for y in (-5.0, 5.0)])
    with BagWriter(path, fmt="ros2") as writer:
        for t in np.arange(0.0, seconds, 0.1):
            t_ns = T0 + int(t * 1e9)
            writer.write("/points", LidarScan(t_ns, walls, np.full(len(walls), t_ns, np.int64), "lidar_link"))
    return path


def past_end(bag) -> str:
    """The one line of a segment that starts after the bag's 4 s of scans."""
    return f"time range start 50.0 s is past the last message on /points of {bag} (3.900 s after the bag's first)"


def test_an_error_in_a_segments_process_is_raised_here_as_its_one_line(tmp_path):
    from calibration.config import lidar_only_odometry

    bag = _bag(tmp_path / "b")
    with pytest.raises(SlamError) as caught:
        run_segments(bag, lidar_only_odometry(), "/points", [Segment(None, 2.0), Segment(50.0, None)])
    assert str(caught.value) == past_end(bag)
    assert caught.value.__cause__ is None and caught.value.__suppress_context__


def test_the_command_prints_a_segments_error_as_one_line(tmp_path, capsys):
    import typer

    from calibration.config import lidar_only_odometry
    from datasets.cli_common import guarded

    bag = _bag(tmp_path / "b")
    command = guarded("orchard-calibrate")(lambda: run_segments(bag, lidar_only_odometry(), "/points",
                                                                [Segment(None, 2.0), Segment(50.0, None)]))
    with pytest.raises(typer.Exit) as caught:
        command()
    assert caught.value.exit_code == 1
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"orchard-calibrate: error: {past_end(bag)}"]


def _rotation_increments(poses, k=5):
    dR = np.einsum("kji,kjl->kil", poses[:-k, :3, :3], poses[k:, :3, :3])
    return Rotation.from_matrix(dR).as_rotvec()


def _accelerations(poses, h=10):
    """Position second differences over +-h poses, in the sensor frame (independent of the world frame)."""
    p = poses[:, :3, 3]
    return np.einsum("kji,kj->ki", poses[h:-h, :3, :3], p[2 * h:] - 2 * p[h:-h] + p[:-2 * h])


def test_joined_segments_of_a_real_odometry_run_have_no_step_at_the_join(monkeypatch):
    from calibration.config import CalibrationConfig
    from calibration.inputs import _lidar_odometry, _plan
    from calibration.segments import LaterSegments, WarmupMap
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum

    monkeypatch.setattr("calibration.inputs.usable_cores", lambda: 2)  # segments are capped at the usable cores
    folder = cached_run("calibration", 30.0, 0)
    config = CalibrationConfig(odometry_processes=2, min_segment_s=12.0)
    plan = _plan(config, (0.0, 30.0))
    warmup_map = WarmupMap(config.segment_warmup_s, config.segment_map_sweeps)
    with LaterSegments(folder / "bag", config.odometry, "/points", plan[1:], warmup_map) as later:
        traj, summary = _lidar_odometry(folder / "bag", config, "/points", plan, later, None)
    assert summary["processes"] == 2 and summary["scans"] == len(traj)
    assert np.all(np.diff(traj.stamps_ns) > 0)
    gt = read_tum(folder / "ground_truth_lidar_link.tum")
    truth = gt.poses[np.clip(np.searchsorted(gt.stamps_ns, traj.stamps_ns), 0, len(gt) - 1)]
    joined_at = summary["segments_s"][1][0] + config.segment_warmup_s
    t = (traj.stamps_ns - traj.stamps_ns[0]) * 1e-9
    rot = np.linalg.norm(_rotation_increments(traj.poses) - _rotation_increments(truth), axis=1)
    acc = np.linalg.norm(_accelerations(traj.poses) - _accelerations(truth), axis=1)
    near = np.abs(t[:-5] + 0.25 - joined_at) < 1.0
    near_acc = np.abs(t[10:-10] - joined_at) < 1.5
    assert near.sum() >= 15 and near_acc.sum() >= 25
    # no step where the second segment takes over: across the join 3.4 mrad and 0.090 m (second differences
    # over +-1 s) off the truth, against medians of 1.5 mrad and 0.040 m over the whole run
    assert rot[near].max() <= 0.005
    assert acc[near_acc].max() <= 0.12


def _sweeps(count, seed=0):
    """(body points, T_world_body) of a sensor driving along x between walls."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        x = 0.3 * k
        walls = np.vstack([np.column_stack([rng.uniform(-20, 20, 300), np.full(300, y), rng.uniform(-1, 3, 300)]) for y in (-4.0, 4.0)]
                          + [np.column_stack([rng.uniform(-20, 20, 300), rng.uniform(-4, 4, 300), np.full(300, -1.0)])])
        T = make_T(Rotation.from_rotvec([0, 0, 0.01 * k]).as_matrix(), [x, 0.05 * np.sin(k), 0.0])
        out.append(((walls - T[:3, 3]) @ T[:3, :3], T))  # body points of world walls
    return out


def test_a_restarted_map_is_the_map_its_remembered_sweeps_alone_would_build():
    from calibration.config import lidar_only_odometry
    from slam.registration import ScanMatcher

    cfg = lidar_only_odometry()
    sweeps = _sweeps(40)
    kept = 25  # more than the index's delay (20 sweeps): some searchable, the last ones delayed
    restarted, fresh = ScanMatcher(cfg.scan, cfg.icp), ScanMatcher(cfg.scan, cfg.icp)
    for k, (body, T) in enumerate(sweeps):
        warmup = make_T(np.eye(3), [0.0, 0.2, 0.0]) @ T if k < 10 else T  # the warm-up registered off
        restarted.update_map(body, warmup)
        if k == 5:
            restarted.remember_sweeps(kept)
    for body, T in sweeps[-kept:]:
        fresh.update_map(body, T)
    restarted.restart_map()
    np.testing.assert_array_equal(restarted.map_points(), fresh.map_points())
    np.testing.assert_array_equal(restarted._index.points(), fresh._index.points())
    body, T = _sweeps(41)[-1]
    source = restarted.source_of(body)[:800]
    a, b = restarted.register(source, T), fresh.register(source, T)
    np.testing.assert_array_equal(a.T_world_body, b.T_world_body)


class _Matcher:
    def __init__(self):
        self.calls = []

    def remember_sweeps(self, count):
        self.calls.append(("remember", count))

    def restart_map(self):
        self.calls.append(("restart",))


def test_a_later_segments_map_restarts_once_at_its_first_sweep_after_the_warm_up():
    from types import SimpleNamespace

    from calibration.segments import WarmupMap

    odometry = SimpleNamespace(matcher=_Matcher())
    warmup_map = WarmupMap(2.0, 30)
    for t in range(0, 50):  # 10 Hz from 100 s: the warm-up ends at 102 s
        warmup_map(odometry, SimpleNamespace(stamp_ns=T0 + (1000 + t) * 100_000_000))
        if t == 19:
            assert odometry.matcher.calls == [("remember", 30)]
    assert odometry.matcher.calls == [("remember", 30), ("restart",)]
