"""The orchard simulator: world, skid-steer plant, sensors, bags with ground truth.

Offline runs (files as in DESIGN.md):
    cfg = scenario_config("orchard-rows", duration_s=30.0, seed=1)   # SimConfig (scenario defaults + YAML + args)
    summary = simulate(cfg, "out/", progress=None)                    # dict of figures; writes bag/, ground truth, map
    folder = cached_run("orchard-rows", 30.0, 1, imu={"noise": False})  # Path, generated once under $ORCHARD_CACHE/sim

Driven from outside (navigation owns the loop; poses are T_map_base (4, 4) on the terrain, map = world frame):
    sim = ClosedLoopSim(scenario_config("obstacles"), start_xy=(-3.0, 2.0), start_yaw_rad=0.0)
    sim.world                                  # World: .ground.height(x, y), .trees, .rows_y, .fence_bounds_xy
    sim.plant                                  # SkidSteerPlant (limits and slip of cfg.robot)
    state = sim.step(v_cmd, omega_cmd, dt)     # PlantState(t_s, x_m, y_m, yaw_rad, wheel_v_mps, wheel_omega_radps, v_mps, omega_radps)
    sim.wheel_odometry()                       # WheelOdometry now: odom frame (identity at the start), drifts
    sim.pose(); sim.pose_at(x, y, yaw)         # (4, 4) T_map_base now / standing at a planar pose (truth)
    sim.scan2d(T_map_base=None, noise=True)    # LaserScan2D in base_link, the 0.2..2.0 m band of a LiDAR sweep
    sim.scan3d(T_map_base=None, noise=True)    # LidarScan in lidar_link from a standing robot
    sim.ground_truth_map(include_temporary=False)  # OccupancyGrid of the obstacle band (frame "map")
    oid = sim.add_obstacle(ObstacleConfig("box", xy=(8, 2), size=(0.5, 0.5, 1.0), temporary=True)); sim.remove_obstacle(oid)
    sim.clearance_m(xy (N, 2)) -> (N,); sim.footprint_clearance_m(x, y, yaw) -> float (0: touching)
"""

from datasets.sim.cache import cached_run
from datasets.sim.closed_loop import ClosedLoopSim
from datasets.sim.config import ObstacleConfig, SimConfig
from datasets.sim.gt_map import ground_truth_map
from datasets.sim.robot import PlantState, SkidSteerPlant
from datasets.sim.run import simulate
from datasets.sim.scenarios import scenario_config
from datasets.sim.world import World

__all__ = ["scenario_config", "simulate", "cached_run", "SimConfig", "ObstacleConfig", "ClosedLoopSim",
           "World", "SkidSteerPlant", "PlantState", "ground_truth_map"]
