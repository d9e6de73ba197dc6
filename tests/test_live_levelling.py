"""orchard-localize --live levels its sweeps on the base's tilt from the IMU, as offline does
(slam.live_levelling on slam.base_tilt): the simulated bag of an orchard on a 6 % / 3 % slope
(seed 31, 20 s) delivered message by message in its order (each sweep localised on the IMU that
came before it), and orchard-sim --live's IMU (datasets.sim.live_imu)."""

import numpy as np
import pytest
import yaml

from tests.conftest import FakeSession
from slam.config import LocalizeConfig


@pytest.fixture(scope="module")
def slope():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 31, world={"ground": {"slope_x": 0.06, "slope_y": 0.03}})


def start_of(run) -> np.ndarray:
    world = yaml.safe_load((run / "world.yaml").read_text())
    return np.array([*world["start"]["xy_m"], world["start"]["yaw_rad"]])


def live_run(run, topics=("/points", "/imu", "/odom"), level_sweeps=True, imu_lag_s=0.0, ahead_s=None) -> dict:
    """The live node's levelling figures (as in its summary) and messages, and its RMSE against the
    ground truth (`rmse_m`). imu_lag_s : each IMU sample arrives this much later in the bag's time
    than it is stamped (an IMU driver that lags the LiDAR). ahead_s : level_live_ahead_s."""
    from datasets.bags import BagReader
    from datasets.map_io import load_map
    from datasets.trajectory_io import read_tum
    from slam.live_localize_config import LiveLocalizeConfig
    from slam.live_localizer import LiveLocalizer

    session = FakeSession()
    cfg = LiveLocalizeConfig(localize=LocalizeConfig(level_sweeps=level_sweeps, level_live_ahead_s=ahead_s),
                             scan_source="points", particle_cloud_hz=0)
    node = LiveLocalizer(load_map(run / "ground_truth_map.yaml"), session, cfg, start_of(run))
    late: list = []   # IMU samples on their way
    lag_ns, first_ns = int(imu_lag_s * 1e9), None
    with BagReader(run / "bag") as reader:
        session.deliver("tf_static", reader.static_transforms().transforms)
        for topic, record in reader.records(list(topics)):
            first_ns = record.stamp_ns if first_ns is None else first_ns
            if topic == "/imu":
                late.append(record)
            elif record.stamp_ns - first_ns >= lag_ns:   # the node starts once the IMU flows
                session.deliver(topic.strip("/"), record)
            while late and late[0].stamp_ns + lag_ns <= record.stamp_ns:
                session.deliver("imu", late.pop(0))
                while node.spin_once(0.0):   # a sweep held for the IMU that now reached it
                    pass
            while node.spin_once(0.0):
                pass
    summary = {**node.inputs.levelling.figures(True, node.inputs.imu_waits()),
               "messages": {t: v.as_dict() for t, v in session.stats.items()}}
    rows, truth = node.run_rows, read_tum(run / "ground_truth.tum")
    stamps = np.array(rows.stamps_ns)
    poses = np.array(rows.poses)
    x = np.interp(stamps, truth.stamps_ns, truth.poses[:, 0, 3])
    y = np.interp(stamps, truth.stamps_ns, truth.poses[:, 1, 3])
    summary["rmse_m"] = float(np.sqrt(np.mean((poses[:, 0] - x) ** 2 + (poses[:, 1] - y) ** 2)))
    return summary


@pytest.fixture(scope="module")
def offline_levelled(slope, tmp_path_factory):
    from slam.localize_pipeline import run_localization

    summary = run_localization(slope / "ground_truth_map.yaml", slope / "bag", tmp_path_factory.mktemp("offline"),
                               initial_pose=start_of(slope), ground_truth=slope / "ground_truth.tum")
    assert summary["levelling"] == "IMU /imu (/tf_static), 0.5 s windows"
    return summary["position_rmse_m"]   # measured 0.0133 (0.1071 unlevelled)


def test_live_sweeps_levelled_on_the_imu_match_the_levelled_offline_run_on_a_slope(slope, offline_levelled):
    summary = live_run(slope)
    assert summary["levelling"] == "IMU imu (/tf_static), 0.5 s windows"
    assert summary["levelled_sweeps"] >= 80 and summary["unlevelled_sweeps"] == {}
    assert summary["messages"]["imu"]["processed"] == 4000
    assert abs(summary["rmse_m"] - offline_levelled) <= 0.005


@pytest.fixture
def long_imu_hold(monkeypatch):
    """Holds for the IMU of 5 s: fed in-process, the bag runs slower than its clock on a loaded
    machine, and a 0.5 s hold would run out before the bag's IMU reached the sweep."""
    from slam import live_held_scans

    monkeypatch.setitem(live_held_scans.HOLD_S, "no_imu", 5.0)


def test_sweeps_logged_at_their_start_wait_for_nothing_by_default(slope, offline_levelled, long_imu_hold):
    # A simulated bag logs each sweep at its start, the IMU in step: the IMU has reached its first
    # point (its point times lie up to 0.1 us past the sample at its start: waiting for the next
    # sample held 35 sweeps); waiting for its middle put half a sweep (50 ms at 1x) into every
    # pose's latency.
    summary = live_run(slope)
    assert summary["imu_waits"] == {"sweeps": 0, "given_up": 0}
    assert summary["levelled_sweeps"] >= 80 and summary["unlevelled_sweeps"] == {}
    assert abs(summary["rmse_m"] - offline_levelled) <= 0.005   # measured 0.0161 vs 0.0133


def test_sweeps_ahead_of_their_imu_wait_for_it_and_are_levelled_up_to_their_time(slope, offline_levelled, long_imu_hold):
    # level_live_ahead_s 0: each sweep waits for the IMU to reach its time; without that its window
    # ended 50 ms short of it (in-process 0.0161 m, offline 0.0133).
    summary = live_run(slope, ahead_s=0.0)
    assert summary["imu_waits"]["sweeps"] >= 80 and summary["imu_waits"]["given_up"] == 0
    assert summary["levelled_sweeps"] >= 80 and summary["unlevelled_sweeps"] == {}
    assert summary["rmse_m"] <= 0.0158   # measured 0.0153


def test_sweeps_ahead_of_an_imu_that_lags_by_more_than_a_sweep_wait_and_are_levelled_as_offline(
        slope, offline_levelled, long_imu_hold):
    summary = live_run(slope, imu_lag_s=0.3)   # before: every sweep unlevelled, 0.1071 m
    assert summary["imu_waits"]["sweeps"] >= 80 and summary["imu_waits"]["given_up"] == 0
    assert summary["levelled_sweeps"] >= 80 and summary["unlevelled_sweeps"] == {}
    assert abs(summary["rmse_m"] - offline_levelled) <= 0.005


def test_an_imu_lagging_by_more_than_the_hold_is_not_waited_for(slope):
    summary = live_run(slope, imu_lag_s=0.8)
    assert summary["imu_waits"] == {"sweeps": 0, "given_up": 0}
    assert summary["levelled_sweeps"] == 0 and summary["unlevelled_sweeps"]["no_imu_samples_near"] >= 80
    assert summary["levelling"] == "none (no IMU sample near the sweeps)"
    assert summary["rmse_m"] >= 0.07     # sliced as the robot stands (offline unlevelled: 0.1071 m)


def test_with_the_window_centred_as_offline_live_is_offline(slope, offline_levelled, long_imu_hold):
    summary = live_run(slope, ahead_s=0.25)   # each sweep waits until the IMU is 0.25 s past it
    assert summary["imu_waits"]["sweeps"] >= 80 and summary["imu_waits"]["given_up"] == 0
    assert summary["levelled_sweeps"] >= 80
    assert abs(summary["rmse_m"] - offline_levelled) <= 0.001   # measured 0.0130 vs 0.0133


def test_a_sweep_the_imu_stops_short_of_waits_out_its_hold_and_is_levelled_on_what_came(monkeypatch):
    import time

    from datasets.records import ImuSample
    from slam import live_held_scans
    from test_unseen_live_first_sweep import MOUNT, T0, make_node, odometry, sweep

    monkeypatch.setitem(live_held_scans.HOLD_S, "no_imu", 0.2)
    session = FakeSession(clock=time.monotonic_ns)
    node = make_node(session)
    session.deliver("tf_static", [MOUNT])
    for k in range(11):                           # odometry over 0-200 ms
        session.deliver("odom", odometry(k))
    for k in range(5):                            # IMU over 0-40 ms, standing level; then it stops
        session.deliver("imu", ImuSample(T0 + k * 10_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]), "base_link"))
    session.deliver("points", sweep(1))           # its first point: 100 ms
    node.spin_once(0.0)
    assert session.stats["points"].processed == 0 and node.inputs.held.reasons() == {"no_imu": 1}
    time.sleep(0.3)
    node.spin_once(0.0)
    figures = node.inputs.levelling.figures(True, node.inputs.imu_waits())
    assert session.stats["points"].processed == 1 and session.stats["points"].dropped == {}
    assert figures["imu_waits"] == {"sweeps": 1, "given_up": 1} and figures["levelled_sweeps"] == 1


def test_a_held_sweep_is_tried_again_once_the_imu_reaches_it_not_at_every_sample():
    import time

    from datasets.records import ImuSample
    from test_unseen_live_first_sweep import MOUNT, T0, make_node, odometry, sweep

    session = FakeSession(clock=time.monotonic_ns)
    node = make_node(session)
    session.deliver("tf_static", [MOUNT])
    for k in range(11):
        session.deliver("odom", odometry(k))
    imu = lambda ms: ImuSample(T0 + ms * 1_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]), "base_link")
    session.deliver("imu", imu(0))
    session.deliver("points", sweep(1))           # its first point: 100 ms
    assert node.spin_once(0.0) and node.inputs.held.reasons() == {"no_imu": 1}
    for ms in range(5, 100, 5):                   # samples short of it: nothing to try again
        session.deliver("imu", imu(ms))
        assert not node.spin_once(0.0)
    session.deliver("imu", imu(100))
    assert node.spin_once(0.0) and session.stats["points"].processed == 1
    figures = node.inputs.levelling.figures(True, node.inputs.imu_waits())
    assert figures["imu_waits"] == {"sweeps": 1, "given_up": 0} and figures["levelled_sweeps"] == 1


def test_the_behind_notice_names_sweeps_waiting_for_the_imu():
    from collections import Counter

    from datasets.live_buffer import TopicStats
    from slam.live_stats import BehindNotice

    stats = TopicStats("points")
    for _ in range(4):
        stats.count("received")
    stats.drop("superseded")
    # Before, the held sweep's reason was left out: "... localised): scans wait , the newest wins".
    assert BehindNotice().check("points", stats, held=Counter({"no_imu": 1})) == (
        "1 scan passed over (superseded 1 in all; 0 of 4 localised): scans wait for the IMU over them "
        "(1 held now, 0 given up as no_imu in all), the newest wins")


def test_level_live_ahead_s_beyond_half_the_window_is_refused():
    with pytest.raises(ValueError, match=r"^level_live_ahead_s must lie between 0 and half level_window_s$"):
        LocalizeConfig(level_live_ahead_s=0.3)


def test_without_an_imu_the_sweeps_are_sliced_as_they_stand_and_the_summary_says_so(slope):
    summary = live_run(slope, topics=("/points", "/odom"))
    assert summary["levelling"] == "none (no IMU on imu)"
    assert summary["levelled_sweeps"] == 0 and summary["unlevelled_sweeps"]["no_imu"] >= 80
    assert summary["rmse_m"] >= 0.07      # the slice leaned with the robot (offline unlevelled: 0.1071 m)
    off = live_run(slope, topics=("/points", "/odom"), level_sweeps=False)   # not subscribed to
    assert off["levelling"] == "off (level_sweeps: false)" and off["levelled_sweeps"] == 0


def test_the_live_simulator_imu_reads_gravity_along_the_tilted_base_and_the_turn_rate():
    from datasets.config import from_dict, to_dict
    from datasets.sim import ClosedLoopSim, SimConfig, scenario_config
    from datasets.sim.scenarios import merge_settings
    from datasets.sim.live_imu import LiveImu

    cfg = from_dict(SimConfig, merge_settings(to_dict(scenario_config("orchard-rows", seed=31)), {
        "world": {"ground": {"slope_x": 0.06, "slope_y": 0.03}}, "imu": {"noise": False}}))
    sim = ClosedLoopSim(cfg)
    R_base_imu = sim.mounts["imu_link"][:3, :3]
    imu = LiveImu(cfg.imu, sim.mounts["imu_link"], 50.0)
    standing = [imu.add(k * 20_000_000, sim.pose()) for k in range(3)][-1]
    up = R_base_imu @ standing.accel                      # standing: gravity alone, in base_link
    true_up = sim.pose()[2, :3]                           # the map's z in base_link
    assert np.linalg.norm(up) == pytest.approx(cfg.imu.gravity_mps2, abs=1e-6)
    assert np.degrees(np.arccos(up @ true_up / np.linalg.norm(up))) <= 0.01
    assert np.degrees(np.arccos(true_up[2])) >= 5.0       # the slope tilts the base (measured 6.2 deg)
    rates = []
    for k in range(3, 100):
        sim.step(0.5, 0.4, 0.02)
        sample = imu.add(k * 20_000_000, sim.pose())
        if k > 60:   # the wheels have spun up
            rates.append((R_base_imu @ sample.gyro)[2] - sim.state.omega_radps)
    assert np.max(np.abs(rates)) <= 0.01                  # rad/s about base_link's z (measured 0.0026 of 0.30)


def test_the_levelling_line_names_the_imu_key_under_the_namespace():
    # Before, "IMU imu (...), ..." under --namespace robot1, where every other key read robot1/...
    import time

    from datasets.live_config import LiveConfig
    from datasets.records import ImuSample
    from test_unseen_live_first_sweep import MOUNT, T0, make_node, odometry, sweep

    session = FakeSession(cfg=LiveConfig(namespace="robot1"), clock=time.monotonic_ns)
    node = make_node(session)
    session.deliver("tf_static", [MOUNT])
    for k in range(11):
        session.deliver("odom", odometry(k))
    for ms in range(0, 105, 5):
        session.deliver("imu", ImuSample(T0 + ms * 1_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]), "base_link"))
    session.deliver("points", sweep(1))
    node.spin_once(0.0)
    figures = node.inputs.levelling.figures(True, node.inputs.imu_waits())
    assert figures["levelled_sweeps"] == 1
    assert figures["levelling"] == "IMU robot1/imu (identity (sensor is the base)), 0.5 s windows"
