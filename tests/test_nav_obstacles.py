import pytest

from navigation.experiments import obstacle_trial, temporary_obstacle_trial


@pytest.mark.parametrize("inflation_radius_m", [0.4, 0.3])
def test_the_robot_passes_an_unmapped_box_without_collision_at_small_inflation_radii(inflation_radius_m):
    summary = obstacle_trial(inflation_radius_m)
    assert summary["status"] == "completed"
    assert not summary["collided"]
    assert 0.0 < summary["closest_obstacle_m"] < 1.0


def test_when_the_gaps_are_too_narrow_the_robot_stops_and_reports_no_path():
    summary = obstacle_trial(0.6, gap_m=0.7)  # 0.7 m each side of the box: narrower than the robot
    assert summary["status"] == "no_path"
    assert "not connected through traversable cells" in summary["reason"]
    assert not summary["collided"]
    assert summary["driven_length_m"] < 4.0  # it stopped before the box instead of wandering


def test_a_temporary_obstacle_on_the_path_is_avoided_by_replanning():
    summary = temporary_obstacle_trial()
    assert summary["status"] == "completed"
    assert not summary["collided"]
    assert summary["replans"] >= 2
