"""`orchard-sim --live`: the robot drives from cmd_vel, stops without it, publishes at its rates."""

import threading
import time

import numpy as np
import pytest

from datasets import live_codec as lc
from datasets.live_buffer import RateLimitedLog, TopicStats
from datasets.live_config import LiveConfig
from datasets.sim.errors import SimError
from datasets.sim.live_node import LiveSimConfig, run_live_sim


class Publisher:
    def __init__(self):
        self.messages = []

    def put(self, message):
        self.messages.append(message)


class Session:
    def __init__(self):
        self.cfg = LiveConfig()
        self.sinks, self.pubs = {}, {}
        self.problems = RateLimitedLog()

    def subscribe(self, topic, msgtype, sink, convert=None):
        self.sinks[topic] = sink
        return TopicStats(topic)

    def publisher(self, topic, msgtype, drop_when_congested=True):
        self.pubs[topic] = Publisher()
        return self.pubs[topic]


def test_the_live_robot_follows_cmd_vel_then_stops_when_commands_cease(tmp_path):
    from datasets.sim import scenario_config
    from datasets.trajectory_io import read_tum

    session, ready, stop = Session(), threading.Event(), threading.Event()
    live = LiveSimConfig(sensor="scan", duration_s=3.0, real_time_factor=2.0)
    result = {}
    node = threading.Thread(target=lambda: result.update(
        run_live_sim(scenario_config("orchard-rows"), session, live, tmp_path, stop=stop, ready=ready)))
    node.start()
    assert ready.wait(60)
    # 1 s of simulated time at 0.5 m/s (counted in published odometry, 50 Hz, so a loaded machine
    # that runs the simulation slower than asked does not shorten it), then silence.
    t0, first = time.monotonic(), len(session.pubs["odom"].messages)
    while len(session.pubs["odom"].messages) - first < 50 and time.monotonic() - t0 < 30:
        session.sinks["cmd_vel"](lc.VelocityCommand(0.5, 0.0), 0)
        time.sleep(0.01)
    node.join(60)
    assert result["sim_s"] == pytest.approx(3.0)
    assert result["odometry_messages"] == 150 and result["scan_messages"] == 30
    odom = [lc.message_to_record(lc.ODOMETRY, m) for m in session.pubs["odom"].messages]
    stamps = np.array([o.stamp_ns for o in odom])
    assert np.all(np.diff(stamps) == 20_000_000)
    truth = read_tum(tmp_path / "ground_truth.tum")
    moved = np.hypot(*(truth.positions_xyz[-1, :2] - truth.positions_xyz[0, :2]))
    # 0.5 m/s for 1 s, then until the 0.5 s timeout (simulated time): at most 0.75 m, less the ramps.
    # Measured 0.59, 0.64 m (load 13 on 2 cores). Estimated: a stop with the last command (no
    # timeout) about 0.5 m, a timeout in wall-clock time (1 s simulated at 2x) up to 1.0 m.
    assert 0.5 < moved < 0.8
    tail = truth.positions_xyz[-50:, :2]       # the last simulated second: standing
    assert np.hypot(*(tail[-1] - tail[0])) < 1e-3
    (tf,) = [lc.message_to_record(lc.TFMESSAGE, session.pubs["tf_static"].messages[0])]
    assert {t.child for t in tf} == {"lidar_link", "imu_link", "gnss_link"}
    assert (tmp_path / "ground_truth_map.yaml").is_file()


def test_bad_live_settings_are_refused():
    with pytest.raises(SimError, match="live sensor must be points or scan, got 'radar'"):
        LiveSimConfig(sensor="radar")
    with pytest.raises(SimError, match="duration must be positive, got 0"):
        LiveSimConfig(duration_s=0)


class CommandedOdometry(Publisher):
    """The odometry publisher of a driver that answers each of the first `count` odometry messages
    with a command: commands on the robot's own clock, however fast the simulation runs."""

    def __init__(self, session, count):
        super().__init__()
        self.session, self.count = session, count

    def put(self, message):
        super().put(message)
        if len(self.messages) <= self.count:
            self.session.sinks["cmd_vel"](lc.VelocityCommand(0.5, 0.0), 0)


def drive_on_the_robots_clock(tmp_path, real_time_factor: float) -> tuple[float, dict]:
    from datasets.sim import scenario_config
    from datasets.trajectory_io import read_tum

    session = Session()
    publisher = session.publisher
    session.publisher = lambda topic, msgtype, drop_when_congested=True: (
        session.pubs.setdefault(topic, CommandedOdometry(session, 50)) if topic == "odom" else publisher(topic, msgtype))
    live = LiveSimConfig(sensor="scan", duration_s=2.5, real_time_factor=real_time_factor)
    summary = run_live_sim(scenario_config("orchard-rows"), session, live, tmp_path)
    truth = read_tum(tmp_path / "ground_truth.tum")
    return float(np.hypot(*(truth.positions_xyz[-1, :2] - truth.positions_xyz[0, :2]))), summary


def test_the_command_timeout_is_simulated_time_so_a_slower_simulation_drives_the_same(tmp_path):
    # 1 s of commands (50 odometry messages at 50 Hz), then the 0.5 s timeout: the same drive at
    # real time and asked to run 50x, which the machine cannot (it runs as fast as it can).
    # Before, the timeout was 0.5 s / real_time_factor of wall time: at 50x 10 ms, a few ticks.
    moved_1x, at_1x = drive_on_the_robots_clock(tmp_path / "1x", 1.0)
    moved_50x, at_50x = drive_on_the_robots_clock(tmp_path / "50x", 50.0)
    assert at_50x["sim_s"] == at_1x["sim_s"] == pytest.approx(2.5)
    assert at_50x["wall_s"] > 2.5 / 50  # it did run slower than asked
    assert at_1x["commands_received"] == at_50x["commands_received"] == 50
    assert moved_50x == pytest.approx(moved_1x, abs=1e-9)
    assert 0.6 < moved_1x < 0.75  # 0.5 m/s for 1.5 s, less the ramps
