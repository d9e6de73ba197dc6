import numpy as np
import pytest

from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig, DwaConfig, FootprintConfig, KinematicsConfig
from navigation.costmaps import LayeredCostmap
from navigation.dwa import Dwa
from navigation.footprint import outline_points, transform
from navigation.kinematics import forward, inverse, limit_command
from navigation.closed_loop import run_mission
from navigation.config import LocalisationConfig, MissionConfig, NavigationConfig
from navigation.localisation import NoisyGroundTruth
from navigation.map_world import MapRobot, MapWorld
from navigation.mission import Waypoint


class Unicycle:
    """A numpy-only plant: first-order velocity tracking under acceleration limits."""

    def __init__(self, x, y, yaw):
        self.x_m, self.y_m, self.yaw_rad, self.v_mps, self.omega_radps = x, y, yaw, 0.0, 0.0

    @property
    def state(self):
        return self

    def step(self, v, w, dt):
        self.v_mps += np.clip(v - self.v_mps, -1.0 * dt, 1.0 * dt)
        self.omega_radps += np.clip(w - self.omega_radps, -2.0 * dt, 2.0 * dt)
        self.yaw_rad += self.omega_radps * dt
        self.x_m += self.v_mps * np.cos(self.yaw_rad) * dt
        self.y_m += self.v_mps * np.sin(self.yaw_rad) * dt
        return self


def box_world():
    data = np.zeros((200, 300), np.int8)  # 15 m x 10 m
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[90:110, 140:160] = 100  # a 1 m box on the straight line
    return OccupancyGrid(data, 0.05)


def test_dwa_with_replanning_drives_around_an_unmapped_obstacle_to_the_goal_without_touching_it():
    grid = box_world()
    world = MapWorld(grid)
    plain = grid.data.copy()
    plain[90:110, 140:160] = 0  # the map does not know the box: the scans find it
    cfg = NavigationConfig(localisation=LocalisationConfig(method="ground-truth", noise_xy_m=0.0, noise_yaw_deg=0.0),
                           mission=MissionConfig(max_duration_s=40.0))
    robot = MapRobot(world, Unicycle(2.0, 5.0, 0.0))
    summary, log = run_mission(OccupancyGrid(plain, 0.05), [Waypoint(13.0, 5.0, 0.0)], robot,
                               NoisyGroundTruth(robot.true_pose, cfg.localisation), cfg)
    assert summary["status"] == "completed"
    wp = summary["waypoints"][0]
    assert abs(wp["lateral_m"]) < 0.05 and abs(wp["longitudinal_m"]) < 0.10 and abs(wp["heading_deg"]) < 2.0
    assert not summary["collided"]
    # It went round the box, close but clear: no nearer than the clearance DWA keeps whenever some
    # motion can (0.25 m at the default 0.6 m inflation radius; measured 0.291 m).
    costmap = LayeredCostmap(grid, cfg.costmap, cfg.footprint).local_costmap(np.array([7.0, 5.0]))
    assert Dwa(cfg.dwa, cfg.footprint).keep_clear_m(costmap) <= summary["closest_obstacle_m"] < 1.0
    assert summary["replans"] >= 2
    assert np.abs(np.asarray(log.true_pose)[:, 1] - 5.0).max() > 0.8  # the detour


def test_a_robot_that_knows_where_it_is_stops_on_the_goal_not_at_the_tolerances_edge():
    # Exact localisation: what is left is the controller's own stop, which should be on the goal
    # (it used to brake for a point 1.5 cm short and stop on entering the 3 cm tolerance).
    data = box_world().data.copy()
    data[90:110, 140:160] = 0
    grid = OccupancyGrid(data, 0.05)
    cfg = NavigationConfig(localisation=LocalisationConfig(method="ground-truth", noise_xy_m=0.0, noise_yaw_deg=0.0),
                           mission=MissionConfig(max_duration_s=40.0))
    stops = []
    for goal in (Waypoint(9.0, 5.0, 0.0), Waypoint(8.0, 7.0, 1.0)):
        robot = MapRobot(MapWorld(grid), Unicycle(2.0, 5.0, 0.0))
        summary, _ = run_mission(grid, [goal], robot, NoisyGroundTruth(robot.true_pose, cfg.localisation), cfg)
        assert summary["status"] == "completed"
        stops.append(np.hypot(summary["waypoints"][0]["lateral_m"], summary["waypoints"][0]["longitudinal_m"]))
    assert max(stops) < 0.01, stops


def test_a_wall_across_the_corridor_blocks_every_rollout():
    data = np.zeros((100, 100), np.int8)
    data[:, 50:] = 100
    layered = LayeredCostmap(OccupancyGrid(data, 0.05), CostmapConfig(), FootprintConfig())
    pose = np.array([1.95, 2.5, 0.0])  # the front edge 0.05 m before the wall
    cmd = Dwa().command(pose, (0.0, 0.0), layered.local_costmap(pose[:2]), np.array([[2.0, 2.5], [4.0, 2.5]]))
    assert (cmd.mode, cmd.v_mps, cmd.omega_radps, cmd.n_admissible) == ("blocked", 0.0, 0.0, 0)


def test_large_heading_errors_turn_the_robot_in_place():
    layered = LayeredCostmap(OccupancyGrid(np.zeros((100, 100), np.int8), 0.05), CostmapConfig(), FootprintConfig())
    pose = np.array([2.5, 2.5, 0.0])
    cmd = Dwa().command(pose, (0.0, 0.0), layered.local_costmap(pose[:2]), np.array([[2.5, 2.5], [1.0, 3.5]]))
    assert cmd.mode == "rotate" and cmd.v_mps == 0.0 and cmd.omega_radps > 0


def test_skid_steer_forward_and_inverse_kinematics_round_trip():
    v, w = np.array([0.8, -0.2, 0.0]), np.array([0.5, 1.0, -1.2])
    left, right = inverse(v, w, 0.6)
    np.testing.assert_allclose(left, v - w * 0.3)
    back_v, back_w = forward(left, right, 0.6)
    np.testing.assert_allclose(back_v, v)
    np.testing.assert_allclose(back_w, w)


def test_wheel_limits_scale_the_command_and_keep_its_curvature():
    cfg = KinematicsConfig(track_width_m=0.6, max_wheel_speed_mps=1.0)
    v, w = limit_command(0.8, 2.0, cfg)  # right wheel would need 1.4 m/s
    assert float(v) == pytest.approx(0.8 / 1.4)
    assert float(w) / float(v) == pytest.approx(2.0 / 0.8)


def test_a_larger_inflation_radius_makes_a_curve_past_an_obstacle_dearer():
    data = np.zeros((200, 200), np.int8)
    data[115:135, 120:140] = 100  # a 1 m box left of the line ahead, 0.375 m beyond the footprint's side
    costs = []
    for radius in (0.6, 1.0):
        layered = LayeredCostmap(OccupancyGrid(data, 0.05), CostmapConfig(inflation_radius_m=radius), FootprintConfig())
        local = layered.local_costmap((5.0, 5.0))
        dwa = Dwa()
        costs.append(dwa.curve_cost(np.array([5.0, 5.0, 0.0]), np.array([[0.8, 0.0], [0.8, -0.4]]), local))
    straight, away = np.array(costs).T
    assert straight[0] == 0.0  # beyond the inflation of 0.6 m and beyond keep_clear_m: free
    assert straight[1] > 0.3  # inside the inflation of 1.0 m
    assert away[1] < straight[1]  # turning away from the box is cheaper


def test_the_guide_node_comes_closer_only_in_a_passage_that_the_robot_cannot_pass_outside_the_inflated_band():
    box = np.zeros((200, 200), np.int8)
    box[115:135, 120:140] = 100  # a 1 m box, 0.75 m (cell centres) left of the path along y = 5 m
    passage = box.copy()
    passage[85, :] = 100  # and a wall 0.75 m right of it: a passage 1.5 m wide, 0.375 m each side of the footprint
    path = np.column_stack([np.linspace(1.0, 9.0, 161), np.full(161, 5.0)])
    lookahead = {}
    for name, data in (("box", box), ("passage", passage)):
        for radius in (0.6, 1.0):
            layered = LayeredCostmap(OccupancyGrid(data, 0.05), CostmapConfig(inflation_radius_m=radius), FootprintConfig())
            for x in (3.0, 5.0):
                local = layered.local_costmap((x, 5.0))
                lookahead[name, radius, x] = Dwa().lookahead_m(np.array([x, 5.0]), path, local)
    full = DwaConfig().lookahead_m
    assert lookahead["box", 1.0, 5.0] == full  # beside the box alone the robot can leave the band
    assert lookahead["passage", 1.0, 3.0] == full  # the passage still beyond the lookahead
    assert lookahead["passage", 0.6, 5.0] == full  # the passage wider than the band of inflation 0.6 m on both sides
    # In the passage the path keeps 0.375 m of the 0.625 m band of inflation 1.0 m: 0.6 of the lookahead.
    assert lookahead["passage", 1.0, 5.0] == pytest.approx(0.6 * full, abs=0.01)
    assert lookahead["passage", 1.0, 5.0] >= DwaConfig().min_lookahead_m


def test_bad_dwa_settings_are_rejected_with_a_message():
    with pytest.raises(ValueError, match="keep_clear_m must be positive"):
        DwaConfig(keep_clear_m=0.0)
    with pytest.raises(ValueError, match=r"keep_band_share must be in \[0, 1\)"):
        DwaConfig(keep_band_share=1.0)
    with pytest.raises(ValueError, match="need 0 < min_lookahead_m <= lookahead_m"):
        DwaConfig(min_lookahead_m=2.5)
    with pytest.raises(ValueError, match="need collision_margin_m <= keep_floor_m <= keep_at_inscribed_m <= keep_clear_m"):
        DwaConfig(keep_floor_m=0.2)
    with pytest.raises(ValueError, match="keep_growth must be >= 0"):
        DwaConfig(keep_growth=-0.1)


def test_the_kept_clearance_grows_with_the_inflation_radius():
    # Inscribed radius 0.375 m: band = radius - 0.375 m. Below 0.6 m the clearance grows 0.4 m per metre
    # of radius from 0.16 m at the inscribed radius; from there the larger of 0.25 m and half the band.
    data = np.zeros((100, 100), np.int8)
    keep, near = {}, {}
    for radius in (0.0, 0.3, 0.4, 0.6, 0.8, 1.0):
        local = LayeredCostmap(OccupancyGrid(data, 0.05), CostmapConfig(inflation_radius_m=radius),
                               FootprintConfig()).local_costmap((2.5, 2.5))
        keep[radius], near[radius] = Dwa().keep_clear_m(local), Dwa().near_clear_m(local)
    assert keep[0.0] == pytest.approx(0.12)  # far below the inscribed radius the floor holds
    assert keep[0.3] == pytest.approx(0.13) and keep[0.4] == pytest.approx(0.17)
    assert keep[0.6] == pytest.approx(0.25) and keep[0.8] == pytest.approx(0.25)
    assert keep[1.0] == pytest.approx(0.3125)
    assert near[0.3] == pytest.approx(0.13) and near[0.6] == near[1.0] == pytest.approx(0.25)
