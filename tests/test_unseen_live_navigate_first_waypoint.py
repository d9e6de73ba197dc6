"""orchard-navigate --live with a mission without `start` whose first waypoint is not where the
robot stands: as offline, the first waypoint stood for the mission's start and was left out, so
the live robot drove past it to the second without a word, its dwell lost (orchard-sim --live on a
custom 5-row world: robot at (-3.00, 2.25), waypoints (14, 6.75) dwell 1 s and (22, 6.75):
waypoints_total 1). A robot that stands more than 0.5 m from it now drives to it first, and says
so; one that stands at it leaves it out as before."""

import logging
import threading
import time

import numpy as np
import pytest

from tests.test_live_navigate import FakeRobotAndLocaliser, free_port


def _drive_until_moving(waypoints, robot_pose):
    """The node run on a fake robot standing at `robot_pose` until it commands motion; its summary."""
    from datasets.live import LiveConfig, LiveSession
    from navigation.live_navigate import LiveNavConfig, LiveNavigator
    from navigation.mission import Mission, Waypoint
    from navigation.synthetic_maps import orchard_grid

    grid = orchard_grid(20.0, 12.0, seed=2)
    port = free_port()
    mission = Mission([Waypoint(x, y, 0.0) for x, y in waypoints], None)
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",))) as node_session, \
            LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as test_session:
        node = LiveNavigator(grid, mission, node_session, LiveNavConfig(settle_s=0.2))
        fake = FakeRobotAndLocaliser(test_session, robot_pose)
        stop, result = threading.Event(), {}
        thread = threading.Thread(target=lambda: result.update(node.run(stop)))
        thread.start()
        try:
            deadline = time.monotonic() + 60  # the first plan and DWA step compile their kernels
            while not (fake.commands_between(0, np.inf)[:, 0] > 0.05).any() and time.monotonic() < deadline:
                fake.publish()
                time.sleep(0.05)
        finally:
            stop.set()
            thread.join(timeout=10)
    assert not thread.is_alive()
    return result


def test_a_robot_away_from_the_first_waypoint_drives_to_it_first(caplog):
    with caplog.at_level(logging.INFO, logger="orchard.navigate"):
        result = _drive_until_moving([(6.0, 2.0), (8.0, 2.0)], (2.5, 2.0, 0.0))
    assert result["waypoints_total"] == 2  # was 1: (6, 2) left out
    assert ("the mission has no start and the robot stands 3.50 m from its first waypoint (6.00, 2.00): "
            "driving to it first") in caplog.messages


@pytest.mark.parametrize("first", [(2.5, 2.0), (2.9, 2.2)])   # at it, and 0.45 m off
def test_a_robot_at_the_first_waypoint_leaves_it_out_as_before(caplog, first):
    with caplog.at_level(logging.INFO, logger="orchard.navigate"):
        result = _drive_until_moving([first, (8.0, 2.0)], (2.5, 2.0, 0.0))
    assert result["waypoints_total"] == 1
    assert not any("first waypoint" in m for m in caplog.messages)
