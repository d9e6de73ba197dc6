"""`--lidar-header-stamp auto` live, on a robot whose clock runs seconds from the localiser's
machine: the sweeps' arrival is read on the sensors' clock, which the odometry's stamps against its
arrival give (offset and rate). Before, the arrival was read on this machine's clock: sensors 0.1-30 s
behind made an end-stamped sweep look late (read from its start, one sweep late, without a word),
sensors ahead made every sweep look early ('cannot tell', the warning, and an end-stamped one late)."""

import logging

import numpy as np
import pytest

from datasets.live_codec import POINTCLOUD2, MessageBuilder
from datasets.records import LidarScan
from slam.live_sweep_stamps import LiveSweepStamps

W0 = 1_800_000_000_000_000_000    # this machine's clock at the start, ns
SWEEP_NS, SPAN_NS, ODOM_NS = 100_000_000, 99_000_000, 20_000_000


class Clock:
    now_ns = W0

    def __call__(self) -> int:
        return self.now_ns


@pytest.fixture(autouse=True, scope="module")
def decoders_ready():
    from datasets.live_codec import warm_up

    warm_up([POINTCLOUD2])


def sweep_message(header_ns: int, first_ns: int):
    stamps = first_ns + np.linspace(0, SPAN_NS, 64).astype(np.int64)
    points = np.column_stack([np.linspace(1, 5, 64), np.zeros(64), np.zeros(64)])
    return MessageBuilder("humble", "ouster").record(LidarScan(header_ns, points, stamps, "lidar_link"))[1]


def stream(at: str, offset_s: float, rate: float = 1.0, sweep_lag_ns: int = 10_000_000, sweeps: int = 10,
           logged_at_header: bool = False):
    """What a node on this machine receives from a robot whose clock is `offset_s` ahead of it (a
    replay at `rate`): Ouster sweeps stamped at their start or end, each arriving `sweep_lag_ns` after
    its last point (or, `logged_at_header`, after the sensors' clock reads its header stamp), and
    50 Hz odometry arriving 1 ms after its stamp. (arrival_ns, 'odom' or 'points', stamp or message)."""
    T0 = W0 + round(offset_s * 1e9)
    machine = lambda sensor_ns: W0 + round((sensor_ns - T0) / rate)
    events = [(machine(T0 + k * ODOM_NS) + 1_000_000, "odom", T0 + k * ODOM_NS) for k in range(5 * sweeps + 5)]
    for k in range(sweeps):
        first = T0 + k * SWEEP_NS
        header = first if at == "start" else first + SPAN_NS
        arrival = (machine(header) if logged_at_header else machine(first + SPAN_NS)) + sweep_lag_ns
        events.append((arrival, "points", sweep_message(header, first)))
    return sorted(events, key=lambda e: (e[0], e[1]))


def receive(at: str, offset_s: float, caplog, setting: str = "auto", **options):
    clock = Clock()
    stamps = LiveSweepStamps("points", setting, clock=clock)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        for arrival, kind, payload in stream(at, offset_s, **options):
            clock.now_ns = arrival
            if kind == "odom":
                stamps.odometry_came(payload)
            else:
                stamps.convert(POINTCLOUD2, payload)
    assert stamps.decided
    return stamps.position, list(caplog.messages)


OFFSETS_S = (-30.0, -0.5, -0.1, 0.1, 0.5, 30.0)


@pytest.mark.parametrize("offset_s", OFFSETS_S)
def test_end_stamped_sweeps_are_told_whatever_the_robots_clock_offset(offset_s, caplog):
    position, said = receive("end", offset_s, caplog)
    assert position == "end"
    assert len(said) == 1
    # 10 ms after their last point, 9 ms after the odometry of that time; the clock less the odometry's 1 ms
    assert said[0].startswith("warning: points: header stamps lie at the sweep's end (sweeps arrive 9.0 ms after the "
                              f"odometry of their stamp, whose clock runs {offset_s - 0.001:+.3f} s from this machine's, "
                              "before their last point at +99.0 ms)")


@pytest.mark.parametrize("offset_s", OFFSETS_S)
def test_start_stamped_sweeps_are_read_from_their_start_without_a_word_whatever_the_offset(offset_s, caplog):
    assert receive("start", offset_s, caplog) == ("start", [])


def untold(lag_ms: float, offset_s: float) -> str:
    return ("warning: points: Ouster point times 't' read from a header stamp at the sweep's start; their arrival "
            f"cannot tell (on the odometry's clock, which runs {offset_s:+.3f} s from this machine's, they arrive "
            f"{lag_ms:+.1f} to {lag_ms:+.1f} ms after their stamp, their last point at +99.0 ms: a replayed bag, whose "
            "sweeps may have been logged at their header stamps): a driver that stamps the sweep's end needs "
            "--lidar-header-stamp end")


def test_a_replay_at_three_times_real_time_tells_sweeps_that_arrive_after_their_span_on_the_bags_clock(caplog):
    # 4 ms after their last point, 3 ms after the odometry of that time: 9 ms of the bag's time
    assert receive("start", -86_400.0, caplog, rate=3.0, sweep_lag_ns=4_000_000) == ("start", [])
    assert receive("end", -86_400.0, caplog, rate=3.0, sweep_lag_ns=4_000_000) == ("start", [untold(9.0, -86_400.001)])


@pytest.mark.parametrize("at", ["start", "end"])
def test_sweeps_of_a_bag_logged_at_their_header_stamps_cannot_tell_and_say_so(at, caplog):
    position, said = receive(at, -86_400.0, caplog, logged_at_header=True, sweep_lag_ns=3_000_000)
    assert (position, said) == ("start", [untold(2.0, -86_400.001)])


def test_the_setting_wins_over_the_arrival(caplog):
    assert receive("start", 0.5, caplog, setting="end") == ("end", [])


def test_the_odometry_on_this_machines_clock_reads_the_arrival_as_before(caplog):
    position, said = receive("end", 0.0, caplog, sweep_lag_ns=2_000_000)   # 2 ms: told on one clock
    assert position == "end"
    assert said[0].startswith("warning: points: header stamps lie at the sweep's end (sweeps arrive 2.0 ms after "
                              "their stamp, before their last point at +99.0 ms)")
