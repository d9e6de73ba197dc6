"""The live localiser's defined behaviour, fed record by record through a stand-in transport."""

import dataclasses
import time

import numpy as np
import pytest

from datasets import live_codec as lc
from datasets.live_buffer import RateLimitedLog, TopicStats
from datasets.live_config import LiveConfig
from datasets.records import LaserScan2D, WheelOdometry
from datasets.transforms import se2, yaw_of
from slam.live_localize import LiveLocalizeConfig, LiveLocalizer
from slam.live_odometry import OdometryWindow

EPOCH = 1_800_000_000_000_000_000


class FakePublisher:
    def __init__(self, msgtype):
        self.msgtype = msgtype
        self.messages = []
        self.sent = 0

    def put(self, message):
        self.messages.append(message)
        self.sent += 1

    def put_bytes(self, payload):
        self.put(lc.decode(self.msgtype, payload))


class FakeSession:
    """The subset of datasets.live.LiveSession the localiser uses, without a network."""

    def __init__(self):
        self.cfg = LiveConfig()
        self.stats, self.sinks, self.pubs = {}, {}, {}
        self.problems = RateLimitedLog()

    def subscribe(self, topic, msgtype, sink, convert=None):
        stats = self.stats.setdefault(topic, TopicStats(topic))
        self.sinks[topic] = sink
        return stats

    def publisher(self, topic, msgtype, drop_when_congested=True):
        self.pubs[topic] = FakePublisher(msgtype)
        return self.pubs[topic]

    def deliver(self, topic, record):
        self.stats[topic].count("received")
        self.sinks[topic](record, time.monotonic_ns())


@pytest.fixture(scope="module")
def drive():
    """4 s of the simulated robot: odometry at 50 Hz, planar scans at 10 Hz, the truth at each scan."""
    from datasets.sim import ClosedLoopSim, scenario_config

    sim = ClosedLoopSim(scenario_config("orchard-rows", seed=0))
    grid = sim.ground_truth_map()
    start = np.array([sim.state.x_m, sim.state.y_m, sim.state.yaw_rad])
    odom, scans, truth = [], [], []
    for k in range(200):
        o = sim.wheel_odometry()
        odom.append(WheelOdometry(EPOCH + o.stamp_ns, o.T_odom_base, o.linear_mps, o.angular_radps))
        if k % 5 == 0:
            s = sim.scan2d()
            scans.append(LaserScan2D(EPOCH + s.stamp_ns, s.angle_min_rad, s.angle_increment_rad, s.ranges_m,
                                     s.range_min_m, s.range_max_m, s.frame))
            truth.append([sim.state.x_m, sim.state.y_m, sim.state.yaw_rad])
        sim.step(0.6, 0.05, 0.02)
    return grid, start, odom, scans, np.array(truth)


def make_node(grid, start, **overrides):
    session = FakeSession()
    cfg = LiveLocalizeConfig(scan_source="scan", particle_cloud_hz=0, **overrides)
    return LiveLocalizer(grid, session, cfg, initial_pose=start), session


def feed(node, session, odom, scans, upto_scan, start_scan=0, odom_after_ns=0):
    """Odometry up to (and 20 ms past) each scan, then the scan, then one filter step."""
    k_odom = 0
    for scan in scans[start_scan:upto_scan]:
        while k_odom < len(odom) and odom[k_odom].stamp_ns <= scan.stamp_ns + odom_after_ns:
            newest = node.odometry.newest_ns()
            if newest is None or odom[k_odom].stamp_ns > newest:  # a second feed continues the stream
                session.deliver("odom", odom[k_odom])
            k_odom += 1
        session.deliver("scan", scan)
        node.spin_once(0.0)


def published_poses(session):
    return [lc.message_to_record(lc.POSE_COV_STAMPED, m) for m in session.pubs["amcl_pose"].messages]


def test_it_tracks_the_robot_and_publishes_one_pose_and_transform_per_scan(drive):
    grid, start, odom, scans, truth = drive
    node, session = make_node(grid, start)
    feed(node, session, odom, scans, len(scans), odom_after_ns=20_000_000)
    poses = published_poses(session)
    assert len(poses) == len(scans) == session.stats["scan"].processed
    assert [p.stamp_ns for p in poses] == [s.stamp_ns for s in scans]
    error = np.hypot(*(np.array([p.pose[:2] for p in poses]) - truth[:, :2]).T)
    # The filter is seeded and the session fake: the same figures each run. Measured: max 0.102 m
    # (RMSE 0.081); the bounds of this file are about 1.5 x what each test measures.
    assert error.max() < 0.15
    # map -> odom composed with the odometry at the last scan gives the published pose.
    (tf,) = lc.message_to_record(lc.TFMESSAGE, session.pubs["tf"].messages[-1])
    assert (tf.parent, tf.child) == ("map", "odom")
    T = tf.T_parent_child @ [o for o in odom if o.stamp_ns == scans[-1].stamp_ns][0].T_odom_base
    np.testing.assert_allclose([T[0, 3], T[1, 3], yaw_of(T)], poses[-1].pose, atol=1e-6)
    summary = node.summary()
    assert summary["latency_ms"]["count"] == len(scans)
    # Latency and CPU split by the scans the filter updated on and those posed from the odometry.
    updated = int(node.run_rows.arrays()["updated"].sum())
    assert 0 < updated < len(scans)
    by_update = summary["by_update"]
    assert [by_update[k]["latency_ms"]["count"] for k in ("updated", "odometry_only")] == [updated, len(scans) - updated]
    assert [by_update[k]["cpu_ms"]["count"] for k in ("updated", "odometry_only")] == [updated, len(scans) - updated]
    if summary.get("scan_wait_ms") is not None:   # Linux: what a scan waited on besides its CPU
        assert summary["scan_wait_ms"]["count"] == summary["scan_blocked_ms"]["count"] == len(scans)
    assert summary["scan_queued_ms"]["count"] == len(scans)   # arrival -> start of processing


def kld_count(particles, draw, min_n, max_n, pf_err, pf_z, bin_m, bin_rad):
    """The KLD sample count of a draw (Fox 2003, as Nav2 applies it): the first prefix c of the drawn
    particles (M, 3)[draw] with c above the bound for the k histogram cells it hits,
    (k - 1) / (2 pf_err) (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) pf_z)^3, in [min_n, max_n]."""
    p = particles[draw]
    yaw = (p[:, 2] + np.pi) % (2.0 * np.pi)                  # from -pi, wrapped
    cells = np.stack([np.floor(p[:, 0] / bin_m), np.floor(p[:, 1] / bin_m),
                      np.floor(yaw / bin_rad) % np.ceil(2.0 * np.pi / bin_rad)], axis=1)
    new_cell = np.zeros(len(draw), dtype=np.int64)
    new_cell[np.unique(cells, axis=0, return_index=True)[1]] = 1
    k = np.cumsum(new_cell).astype(np.float64)             # cells hit by each prefix
    b = 2.0 / (9.0 * np.maximum(k - 1.0, 1.0))
    bound = np.where(k <= 1, min_n, np.ceil((k - 1.0) / (2.0 * pf_err) * (1.0 - b + np.sqrt(b) * pf_z) ** 3))
    c = np.arange(1, len(draw) + 1)
    enough = np.flatnonzero(c > np.clip(bound, min_n, max_n))
    return int(np.clip(c[enough[0]] if enough.size else len(draw), min_n, max_n))


# 100: every count is the floor, min_particles + 1; 10: the bound for the cells hit sets the counts
@pytest.mark.parametrize("min_particles", [100, 10])
def test_the_pose_goes_out_before_the_resampling_and_the_rows_count_the_particles_after_it(drive, monkeypatch,
                                                                                            min_particles):
    from slam import amcl_resampling, resampling

    grid, start, odom, scans, _ = drive
    amcl = dataclasses.replace(LiveLocalizeConfig().localize.amcl, min_particles=min_particles)
    node, session = make_node(grid, start, localize=dataclasses.replace(LiveLocalizeConfig().localize, amcl=amcl))
    resample, resampled = node.pf._resample, []

    def resample_after_publishing(hits):
        # this scan's pose is out, its row not yet written
        assert session.pubs["amcl_pose"].sent == len(node.run_rows.stamps_ns) + 1
        resampled.append(len(node.run_rows.stamps_ns))
        resample(hits)

    node.pf._resample = resample_after_publishing
    draws, counts = [], []
    first_enough, sample_count = resampling._first_enough, amcl_resampling.kld_sample_count

    def recording_first_enough(particles, draw, *rest):
        draws.append((particles.copy(), draw.copy()))
        return first_enough(particles, draw, *rest)

    def recording_sample_count(*args):
        counts.append((args[3:], sample_count(*args)))   # (min_n, max_n, pf_err, pf_z, bin_m, bin_rad), n
        return counts[-1][1]

    monkeypatch.setattr(resampling, "_first_enough", recording_first_enough)
    monkeypatch.setattr(amcl_resampling, "kld_sample_count", recording_sample_count)
    for k in range(len(scans)):
        feed(node, session, odom, scans, k + 1, start_scan=k, odom_after_ns=20_000_000)
        assert node.pf._resample_hits is None   # nothing left pending between scans
        assert node.run_rows.particles[-1] == node.pf.particle_count
    assert resampled[0] == 0 and len(resampled) > 1 and not node.lost_scans
    # Each resampling's count is the KLD bound's for the cells its draw hits, the first one's the count
    # the first row gives, below max_particles. Measured over the 19 resamplings: with 100, 101 each
    # (1-4 cells); with 10, 11 (one cell) 15 times, 21 (two cells) 3 times and 53 (four) once.
    assert len(draws) == len(counts) == len(resampled) > 10
    for (particles, draw), (settings, n) in zip(draws, counts):
        assert settings[:2] == (amcl.min_particles, amcl.max_particles)
        assert n == kld_count(particles, draw, *settings)
    assert node.run_rows.particles[0] == counts[0][1] < amcl.max_particles
    if min_particles == 10:   # the bound, not the floor, decided some counts
        assert max(n for _, n in counts) > 2 * min_particles


def test_duplicated_and_out_of_order_scans_are_dropped_and_counted(drive):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start)
    feed(node, session, odom, scans, 10, odom_after_ns=20_000_000)
    for late in (scans[9], scans[4]):
        session.deliver("scan", late)
        node.spin_once(0.0)
    assert session.stats["scan"].dropped == {"duplicate": 1, "out_of_order": 1}
    assert session.pubs["amcl_pose"].sent == 10


def test_scans_the_odometry_does_not_reach_are_dropped_once_their_hold_is_over(drive, monkeypatch):
    from slam import live_held_scans

    monkeypatch.setitem(live_held_scans.HOLD_S, "no_odometry", 0.05)
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start, max_extrapolation_s=0.1)
    for o in odom[:20]:                        # odometry until 0.38 s
        session.deliver("odom", o)
    session.deliver("scan", scans[4])          # 0.4 s: 20 ms ahead, extrapolated
    node.spin_once(0.0)
    session.deliver("scan", scans[9])          # 0.9 s: 0.52 s past the newest odometry, held for it
    node.spin_once(0.0)
    assert session.stats["scan"].dropped == {} and session.stats["scan"].processed == 1
    time.sleep(0.1)                            # no odometry came
    node.spin_once(0.0)
    assert session.stats["scan"].dropped == {"no_odometry": 1}
    assert session.stats["scan"].processed == 1


def test_a_scan_flood_is_processed_newest_first_and_the_rest_counted(drive):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start, scan_buffer=2)
    for o in odom[:30]:
        session.deliver("odom", o)
    for scan in scans[:6]:                     # six scans while the consumer is busy
        session.deliver("scan", scan)
    assert node.spin_once(0.0) and not node.spin_once(0.0)
    assert published_poses(session)[0].stamp_ns == scans[5].stamp_ns
    assert session.stats["scan"].dropped == {"buffer_full": 4, "superseded": 1}


def test_an_odometry_jump_is_bridged_and_map_to_odom_stays_in_the_robot_frame(drive):
    grid, start, odom, scans, truth = drive
    node, session = make_node(grid, start)
    T_jump = se2(10.0, -5.0, 1.0)              # the driver restarts with another origin at 2 s
    jumped = [o if o.stamp_ns < odom[100].stamp_ns else
              WheelOdometry(o.stamp_ns, T_jump @ o.T_odom_base, o.linear_mps, o.angular_radps) for o in odom]
    feed(node, session, jumped, scans, len(scans), odom_after_ns=20_000_000)
    assert node.odometry.jumps == 1
    poses = published_poses(session)
    error = np.hypot(*(np.array([p.pose[:2] for p in poses]) - truth[:, :2]).T)
    assert error.max() < 0.15  # measured 0.105 m
    (tf,) = lc.message_to_record(lc.TFMESSAGE, session.pubs["tf"].messages[-1])
    raw = [o for o in jumped if o.stamp_ns == scans[-1].stamp_ns][0].T_odom_base
    T = tf.T_parent_child @ raw
    np.testing.assert_allclose([T[0, 3], T[1, 3]], poses[-1].pose[:2], atol=1e-6)


def test_a_sensor_that_stops_is_reported_and_its_return_gives_fresh_poses(drive):
    grid, start, odom, scans, truth = drive
    node, session = make_node(grid, start, sensor_timeout_s=0.2)
    feed(node, session, odom, scans, 10, odom_after_ns=20_000_000)
    deadline = time.monotonic() + 0.4
    while time.monotonic() < deadline:         # silence: nothing to process
        assert not node.spin_once(0.05)
    assert node.sensor_gaps == 1
    sent = session.pubs["amcl_pose"].sent
    assert sent == 10
    feed(node, session, odom, scans, 40, start_scan=25, odom_after_ns=20_000_000)  # 1.5 s of scans missed
    poses = published_poses(session)[sent:]
    assert [p.stamp_ns for p in poses] == [s.stamp_ns for s in scans[25:40]]
    assert np.hypot(*(poses[-1].pose[:2] - truth[39, :2])) < 0.2  # measured 0.133 m


def test_initial_poses_in_another_frame_or_inside_obstacles_are_refused(drive):
    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start)
    session.deliver("initialpose", lc.PoseWithCovariance2D(0, np.array([1.0, 1.0, 0.0]), np.eye(3) * 0.01, "odom"))
    occupied = grid.grid_to_world(np.argwhere(grid.data == grid.OCCUPIED)[0])
    session.deliver("initialpose", lc.PoseWithCovariance2D(0, np.array([*occupied, 0.0]), np.zeros((3, 3)), "map"))
    feed(node, session, odom, scans, 2, odom_after_ns=20_000_000)
    assert session.stats["initialpose"].dropped == {"wrong_frame": 1, "rejected": 1}
    assert node.initial_poses == 0


# --- the odometry window on its own -------------------------------------------------------------

def odo(k, x, y=0.0, yaw=0.0):
    return WheelOdometry(EPOCH + k * 20_000_000, se2(x, y, yaw))


def test_the_odometry_window_orders_drops_duplicates_and_forgets_old_poses():
    stats = TopicStats("odom")
    window = OdometryWindow(stats, window_s=1.0)
    for k in (0, 1, 3, 2, 2, 4):
        window.add(odo(k, 0.01 * k))
    window.add(odo(200, 2.0))                  # 4 s later (0.5 m/s): the first poses leave the window
    window.add(odo(1, 0.01))
    assert stats.dropped == {"duplicate": 1, "too_old": 1}
    assert stats.processed == 6
    track = window.track(EPOCH + 200 * 20_000_000 - 10_000_000, EPOCH + 200 * 20_000_000)
    assert track is None                       # one pose left in the window: nothing to interpolate


def test_the_odometry_window_extrapolates_only_as_far_as_allowed():
    window = OdometryWindow(TopicStats("odom"), max_extrapolation_s=0.1)
    for k in range(10):
        window.add(odo(k, 0.01 * k))           # 0.5 m/s along x
    newest = EPOCH + 9 * 20_000_000
    track = window.track(newest - 40_000_000, newest + 60_000_000)
    np.testing.assert_allclose(track.poses_at(np.array([newest + 60_000_000]))[0][:2, 3], [0.12, 0.0], atol=1e-9)
    assert window.track(newest - 40_000_000, newest + 150_000_000) is None
    # before the first pose: extrapolated back with the first poses' motion, as far as allowed
    np.testing.assert_allclose(window.track(EPOCH - 40_000_000, newest).poses_at(np.array([EPOCH - 40_000_000]))[0][:2, 3],
                               [-0.02, 0.0], atol=1e-9)
    assert window.track(EPOCH - 100_000_001, newest) is None


def test_car_speed_odometry_is_motion_and_a_restart_is_a_jump():
    window = OdometryWindow(TopicStats("odom"))
    for k in range(50):
        window.add(odo(k, 0.6 * k))            # 30 m/s at 50 Hz: a car on a highway
    assert window.jumps == 0
    window.add(odo(50, 0.6 * 50 + 5.0))        # the driver restarts 5 m further on
    assert window.jumps == 1
    track = window.track(EPOCH + 49 * 20_000_000, EPOCH + 50 * 20_000_000)
    np.testing.assert_allclose(track.poses_at(np.array([EPOCH + 50 * 20_000_000]))[0][:2, 3], [0.6 * 49, 0.0],
                               atol=1e-9)       # bridged: no motion assumed across the jump


def test_rows_streamed_to_files_give_the_offline_files_and_figures(drive, tmp_path):
    from slam.live_outputs import StreamingRun
    from slam.localize_outputs import LocalizationRun, summary_figures, write_run_files

    grid, start, odom, scans, _ = drive
    streamed = StreamingRun(tmp_path, grid.frame, flush_rows=7)   # several partial chunks
    node, session = make_node(grid, start)
    node.run_rows = streamed
    feed(node, session, odom, scans, len(scans), odom_after_ns=20_000_000)
    figures = streamed.figures()
    streamed.close()
    memory = LocalizationRun()
    again, session2 = make_node(grid, start)                     # the same seed and inputs: the same rows
    again.run_rows = memory
    feed(again, session2, odom, scans, len(scans), odom_after_ns=20_000_000)
    (tmp_path / "offline").mkdir()
    write_run_files(tmp_path / "offline", memory, grid, None)
    for name in ("trajectory.tum", "map_to_odom.tum", "covariance.csv"):
        assert (tmp_path / name).read_text() == (tmp_path / "offline" / name).read_text()
    expected = summary_figures(memory)
    assert figures.keys() == expected.keys()
    for key, value in expected.items():
        if key.endswith("_ms_mean") or key.endswith("_ms_max") or key == "step_ms_mean":
            continue  # wall-clock figures of two runs
        assert figures[key] == pytest.approx(value), key
    back = streamed.full_run().arrays()
    np.testing.assert_allclose(back["poses"], memory.arrays()["poses"], atol=1e-8)
    np.testing.assert_allclose(back["odom_poses"], memory.arrays()["odom_poses"], atol=1e-8)


def test_rows_are_written_once_no_scan_waits_and_never_wait_beyond_four_chunks(drive, tmp_path):
    from slam.live_outputs import FLUSH_AT_LATEST, StreamingRun

    grid, start, odom, scans, _ = drive
    node, session = make_node(grid, start)
    node.run_rows = StreamingRun(tmp_path, grid.frame, flush_rows=5)

    def rows_written(folder=tmp_path):
        return sum(not line.startswith("#") for line in (folder / "trajectory.tum").read_text().splitlines())

    feed(node, session, odom, scans, 4, odom_after_ns=20_000_000)
    assert rows_written() == 0 and not node.run_rows.flush_due
    feed(node, session, odom, scans, 5, start_scan=4, odom_after_ns=20_000_000)
    assert rows_written() == 5          # the fifth scan published, nothing waiting: written
    # A caller that never finds a moment: the rows are written once FLUSH_AT_LATEST chunks wait.
    (tmp_path / "busy").mkdir()
    busy = StreamingRun(tmp_path / "busy", grid.frame, flush_rows=5)
    estimate = node.pf.update(np.zeros(3), None, scans[0].stamp_ns)
    for k in range(5 * FLUSH_AT_LATEST):
        assert rows_written(tmp_path / "busy") == 0
        busy.add(dataclasses.replace(estimate, stamp_ns=scans[0].stamp_ns + k), np.zeros(3), 1.0)
    assert rows_written(tmp_path / "busy") == 5 * FLUSH_AT_LATEST
    busy.close()


def test_the_live_command_reports_bad_input_in_one_line(tmp_path):
    import subprocess
    import sys

    code = "from slam.cli import localize_main; localize_main()"
    run = lambda *args: subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)
    result = run("some.bag", "--map", str(tmp_path / "map.yaml"), "--live")
    assert result.returncode == 1
    assert result.stderr.strip() == ("orchard-localize: error: --live takes no SOURCE (some.bag): "
                                     "scans and odometry come over Zenoh")
    result = run("--map", str(tmp_path / "map.yaml"), "--live", "--connect", "tcp/localhost")
    assert result.returncode == 1
    assert result.stderr.strip() == ("orchard-localize: error: endpoint 'tcp/localhost' is not "
                                     "<protocol>/<address>:<port> (e.g. tcp/127.0.0.1:7447)")
    result = run("--map", str(tmp_path / "map.yaml"))
    assert result.returncode == 1
    assert result.stderr.strip() == "orchard-localize: error: SOURCE is missing: give a bag or CARMEN log, or --live"


def test_a_late_scan_is_posed_with_the_odometry_of_its_own_time(drive):
    grid, start, odom, scans, truth = drive
    node, session = make_node(grid, start)
    feed(node, session, odom, scans, 12, odom_after_ns=20_000_000)
    for o in odom:                                       # odometry runs 0.5 s ahead of the next scan
        if scans[11].stamp_ns + 20_000_000 < o.stamp_ns <= scans[12].stamp_ns + 500_000_000:
            session.deliver("odom", o)
    session.deliver("scan", scans[12])
    assert node.spin_once(0.0)
    pose = published_poses(session)[-1]
    assert pose.stamp_ns == scans[12].stamp_ns
    assert np.hypot(*(pose.pose[:2] - truth[12, :2])) < 0.13  # measured 0.085 m


def test_the_particle_cloud_is_throttled_and_carries_every_particle(drive):
    grid, start, odom, scans, _ = drive
    session = FakeSession()
    node = LiveLocalizer(grid, session, LiveLocalizeConfig(scan_source="scan", particle_cloud_hz=1e6), initial_pose=start)
    feed(node, session, odom, scans, 3, odom_after_ns=20_000_000)
    clouds = [lc.message_to_record(lc.POSE_ARRAY, m) for m in session.pubs["particle_cloud"].messages]
    assert len(clouds) == 3
    np.testing.assert_allclose(clouds[-1], node.pf.particles, atol=1e-9)
    session = FakeSession()                              # the first cloud at once, the next after 1000 s
    slow = LiveLocalizer(grid, session, LiveLocalizeConfig(scan_source="scan", particle_cloud_hz=0.001), initial_pose=start)
    feed(slow, session, odom, scans, 3, odom_after_ns=20_000_000)
    assert session.pubs["particle_cloud"].sent == 1


def test_warming_up_the_filter_leaves_it_as_it_was(drive):
    from slam.particle_filter import ParticleFilter, beam_scan_from_laser

    grid, start, odom, scans, _ = drive
    pf, twin = ParticleFilter(grid), ParticleFilter(grid)
    pf.set_initial_pose(start)
    twin.set_initial_pose(start)
    pf.warm_up(beam_scan_from_laser(scans[0], np.eye(4)))   # compiled passes ready, the copy discarded
    for o, scan in zip(odom[::5][:6], scans[:6]):
        pose = np.array([o.T_odom_base[0, 3], o.T_odom_base[1, 3], yaw_of(o.T_odom_base)])
        a = pf.update(pose, beam_scan_from_laser(scan, np.eye(4)), scan.stamp_ns)
        b = twin.update(pose, beam_scan_from_laser(scan, np.eye(4)), scan.stamp_ns)
        np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(pf.particles, twin.particles)
