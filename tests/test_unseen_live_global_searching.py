"""A live global start still searching after starved_notice_s of scans is said to be searching, not
taken for a wrong map. Before, FR079 replayed at 3x from 100 s with no --initial-pose was told at
10 s "the filter was lost on all 49 scans: no pose in the map fits them (is it the map of this
site, ...)" and settled at 17.5 s on that same map."""

import logging

import numpy as np

from datasets.records import LaserScan2D, StaticTransform, WheelOdometry
from datasets.transforms import se2
from slam.live_localize import LiveLocalizeConfig, LiveLocalizer
from test_unseen_live_start import T0, open_grid
from tests.conftest import FakeSession


def drive(node, session, scans: int = 12) -> None:
    """0.5 m/s along x; a 36-beam scan of 2 m every 0.1 s, fitting nowhere in the 10 m room."""
    session.deliver("tf_static", [StaticTransform("base_link", "laser", np.eye(4))])
    for k in range(5 * scans + 5):
        session.deliver("odom", WheelOdometry(T0 + k * 20_000_000, se2(0.01 * k, 0, 0), [0.5, 0, 0], [0, 0, 0]))
    for k in range(scans):
        session.deliver("scan", LaserScan2D(T0 + k * 10**8, -np.pi, np.pi / 18, np.full(36, 2.0), 0.1, 30.0, "laser"))
        node.spin_once(0.0)


def lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "lost on all" in r.getMessage()]


def test_a_global_start_lost_past_the_notice_is_said_to_be_still_searching(caplog):
    session = FakeSession()
    node = LiveLocalizer(open_grid(), session, LiveLocalizeConfig(particle_cloud_hz=0, starved_notice_s=0.5))
    with caplog.at_level(logging.WARNING, logger="orchard.live"):
        drive(node, session)
    assert session.stats["scan"].processed == 12 and node.lost_scans == 12
    assert lines(caplog) == ["warning: the filter has been lost on all 6 scans so far, 0.5 s of them: a global start "
                             "that has not settled yet (if it does not, is it the map of this site, at its resolution? "
                             "--initial-pose or initialpose give it the start)"]


def test_a_start_given_and_lost_past_the_notice_is_a_map_that_fits_nothing(caplog):
    session = FakeSession()
    node = LiveLocalizer(open_grid(), session, LiveLocalizeConfig(particle_cloud_hz=0, starved_notice_s=0.5), np.zeros(3))
    with caplog.at_level(logging.WARNING, logger="orchard.live"):
        drive(node, session)
    assert node.lost_scans == 12
    assert lines(caplog) == ["warning: the filter was lost on all 6 scans: no pose in the map fits them (is it the map "
                             "of this site, at its resolution, and the start right?)"]
