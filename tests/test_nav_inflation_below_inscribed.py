"""An inflation radius below the inscribed radius is allowed (the paper's 0.3 m trials) but said in
one line naming both radii, as Nav2's costmap does: the inscribed cost then stops short of the
footprint, and the costmap alone lets a plan pass where the robot collides."""

import warnings

import numpy as np
import pytest

from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig, NavigationConfig, PlannerConfig


def test_an_inflation_radius_below_the_inscribed_radius_is_warned_of_with_both_radii():
    with pytest.warns(UserWarning) as said:
        NavigationConfig(costmap=CostmapConfig(inflation_radius_m=0.3))
    assert [str(w.message) for w in said] == [
        "costmap inflation_radius_m 0.3 m is below the footprint's inscribed radius 0.375 m: the inflated cost "
        "does not cover the footprint (plans keep 0.525 m from obstacles by planner clearance_margin_m)"]


def test_without_a_clearance_margin_the_warning_says_plans_may_collide_and_they_do():
    from navigation.costmaps import costmap_from_grid
    from navigation.planners import traversable

    cfg = CostmapConfig(resolution_m=0.05, inflation_radius_m=0.3)
    with pytest.warns(UserWarning, match=r"0\.3 m .* 0\.375 m: .*clearance_margin_m 0 plans may pass where the footprint collides"):
        NavigationConfig(costmap=cfg, planner=PlannerConfig(clearance_margin_m=0.0))
    # Why it is said: a cell 0.35 m from a wall (inside the 0.375 m inscribed radius) costs nothing.
    data = np.zeros((40, 40), np.int8)
    data[:, 0] = 100
    costmap = costmap_from_grid(OccupancyGrid(data, 0.05), cfg)
    row, col = 20, 7  # centres 0.35 m apart
    assert costmap.distance_m[row, col] == pytest.approx(0.35, abs=1e-6)
    assert traversable(costmap, False, 0.0)[row, col] and not traversable(costmap, False, 0.15)[row, col]


def test_an_inflation_radius_at_or_above_the_inscribed_radius_says_nothing():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        NavigationConfig()
        NavigationConfig(costmap=CostmapConfig(inflation_radius_m=0.375))
