"""`orchard-sim --live` on a loaded machine ran at 1/2-1/5 of real time (late_ticks 1044,
slipped_s 28.75) and said so only in its closing summary: a user saw a slow robot. Now it says so
once it has fallen a second behind, then at most every 10 s with the pace over that interval."""

import logging
import re
import time

import pytest

from datasets.sim.live_node import LiveSimConfig, run_live_sim
from datasets.sim.live_pace import PaceNotice
from test_live_sim import Publisher, Session


def half_speed_then_real_time(notice: PaceNotice, tick_s: float = 0.02) -> list[tuple[float, str]]:
    """A run at 0.5x real time for 20 s of wall time, then at 1x for 30 s: (wall_s, line) said."""
    lines = []
    for n in range(1, round(50.0 / tick_s) + 1):
        wall_s = n * tick_s
        slipped_s = 0.5 * min(wall_s, 20.0)
        if line := notice.check(wall_s - slipped_s, wall_s, slipped_s):
            lines.append((round(wall_s, 6), line))
    return lines


def test_a_run_at_half_real_time_is_said_at_one_second_behind_then_every_ten_seconds():
    assert half_speed_then_real_time(PaceNotice()) == [
        (2.0, "falling behind real time (a loaded machine?): 1.0 s simulated in the first 2.0 s, 0.50x real time "
              "(asked 1x); 1.0 s behind in all, its stamps as far behind this machine's clock"),
        (12.0, "still behind real time: 5.0 s simulated in the last 10.0 s, 0.50x real time (asked 1x); 6.0 s "
               "behind in all, its stamps as far behind this machine's clock"),
        # 12 -> 22 s: 4 s at 0.5x, then 2 s at 1x; from 22 s on it keeps pace: nothing more
        (22.0, "still behind real time: 6.0 s simulated in the last 10.0 s, 0.60x real time (asked 1x); 10.0 s "
               "behind in all, its stamps as far behind this machine's clock")]


def test_the_pace_is_against_the_asked_factor():
    notice = PaceNotice(real_time_factor=4.0)
    assert notice.check(0.9, 0.5, 0.24) is None          # 0.96 s behind the asked pace
    assert notice.check(1.0, 0.525, 0.2625) == (
        "falling behind real time (a loaded machine?): 1.0 s simulated in the first 0.5 s, 1.90x real time "
        "(asked 4x); 1.1 s behind in all")


class SlowPublisher(Publisher):
    """Each scan takes `delay_s` to send: a node starved of CPU by a loaded machine."""

    def __init__(self, delay_s: float):
        super().__init__()
        self.delay_s = delay_s

    def put(self, message):
        time.sleep(self.delay_s)
        super().put(message)


def test_the_live_robot_says_while_it_runs_that_it_falls_behind(tmp_path, caplog):
    from datasets.sim import scenario_config

    session = Session()
    publisher = session.publisher
    session.publisher = lambda topic, msgtype, drop_when_congested=True: (
        session.pubs.setdefault(topic, SlowPublisher(0.05)) if topic == "scan" else publisher(topic, msgtype))
    with caplog.at_level(logging.INFO, logger="orchard.sim"):
        summary = run_live_sim(scenario_config("orchard-rows"), session, LiveSimConfig(sensor="scan", duration_s=3.0),
                               tmp_path)
    lines = [r.getMessage() for r in caplog.records if r.name == "orchard.sim" and r.levelno == logging.WARNING]
    assert len(lines) == 1, lines   # 50 ms more on each of the 30 scans of 3 s: 1.5 s behind by the end
    figures = re.fullmatch(r"falling behind real time \(a loaded machine\?\): ([\d.]+) s simulated in the first "
                           r"([\d.]+) s, ([\d.]+)x real time \(asked 1x\); ([\d.]+) s behind in all, its stamps as "
                           r"far behind this machine's clock", lines[0])
    assert figures, lines[0]
    sim_s, wall_s, pace, behind_s = map(float, figures.groups())
    assert sim_s < summary["sim_s"] and 1.0 <= behind_s <= summary["slipped_s"]
    assert pace == pytest.approx(sim_s / wall_s, abs=0.06) and pace < 1.0
    # at 1x: what ran plus what was given up, plus up to a tick's lateness not given up, to the figures' 0.1 s
    assert wall_s == pytest.approx(sim_s + behind_s, abs=0.2)
