import numpy as np
import pytest

from navigation.config import LocalisationConfig
from navigation.errors import MissionError
from navigation.localisation import NoisyGroundTruth
from navigation.mission import Waypoint, load_mission, parse_waypoints
from navigation.run_metrics import speed_phases, waypoint_error


def test_a_mission_file_gives_waypoints_and_the_start(tmp_path):
    path = tmp_path / "wp.yaml"
    path.write_text("start: {x: 1, y: 2, yaw: 0.5}\nwaypoints:\n  - {x: 3.0, y: 4.0, yaw: 1.0, dwell_s: 5}\n  - {x: 5, y: 6}\n")
    mission = load_mission(path)
    assert mission.start == Waypoint(1.0, 2.0, 0.5, 0.0)
    assert mission.waypoints == [Waypoint(3.0, 4.0, 1.0, 5.0), Waypoint(5.0, 6.0, None, 0.0)]


@pytest.mark.parametrize("data, message", [
    ({"waypoints": []}, "m: expected a non-empty list under 'waypoints'"),
    ({"waypoints": [{"x": 1}]}, "m: waypoint 0 lacks 'y'"),
    ({"waypoints": [{"x": 1, "y": "a"}]}, "m: waypoint 0 has a non-numeric value"),
    ({"waypoints": [{"x": 1, "y": 2, "dwell_s": -1}]}, "m: waypoint 0 has a negative dwell_s"),
    ({"waypoints": [{"x": float("nan"), "y": 2}]}, "^m: waypoint 0 has a value that is not a finite number$"),
    ({"waypoints": [{"x": 1, "y": 2, "yaw": float("inf")}]}, "^m: waypoint 0 has a value that is not a finite number$"),
    ({"waypoints": [{"x": 1, "y": 2, "speed": 1}]}, "m: waypoint 0 has unknown key 'speed'"),
    ({"waypoints": [{"x": 1, "y": 2}], "goal": 1}, r"m: unknown key 'goal' \(known: start, waypoints\)"),
])
def test_bad_waypoints_are_named(data, message):
    with pytest.raises(MissionError, match=message):
        parse_waypoints(data, "m")


def test_a_missing_or_broken_mission_file_is_one_line(tmp_path):
    with pytest.raises(MissionError, match="waypoint file not found"):
        load_mission(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("waypoints: [\n")
    with pytest.raises(MissionError, match="is not valid YAML"):
        load_mission(bad)


def test_stop_errors_are_split_along_and_across_the_waypoint_heading():
    err = waypoint_error(np.array([1.1, 2.05, np.radians(92)]), Waypoint(1.0, 2.0, np.pi / 2), np.zeros((2, 2)))
    assert err["longitudinal_m"] == pytest.approx(0.05)
    assert err["lateral_m"] == pytest.approx(-0.1)
    assert err["heading_deg"] == pytest.approx(2.0)


def test_braking_and_start_up_times_come_from_the_speed_profile():
    t = np.arange(0, 10.0, 0.1)
    v = np.clip(np.minimum(t - 1.0, 8.0 - t) * 0.5, 0.0, 0.8)  # ramps of 0.5 m/s^2 up from t = 1 s, down to t = 8 s
    phases = speed_phases(t, v, 0.8)
    assert phases["startup_time_s"] == pytest.approx(1.5, abs=0.11)   # 0 -> 0.72 m/s at 0.5 m/s^2 (plus one sample)
    assert phases["braking_time_s"] == pytest.approx(1.5, abs=0.11)
    assert phases["mean_cruise_speed_mps"] == pytest.approx(v[v > 0.4].mean())


def test_noisy_ground_truth_reads_the_truth_through_its_callback_and_has_the_configured_spread():
    cfg = LocalisationConfig(method="ground-truth", noise_xy_m=0.02, noise_yaw_deg=0.5, seed=3)
    loc = NoisyGroundTruth(lambda: np.array([1.0, 2.0, 0.3]), cfg)
    est = np.array([loc.update(None).pose for _ in range(4000)])
    np.testing.assert_allclose(est.mean(axis=0), [1.0, 2.0, 0.3], atol=2e-3)
    np.testing.assert_allclose(est.std(axis=0), [0.02, 0.02, np.radians(0.5)], rtol=0.05)
