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

from importlib import import_module

# Name -> module, imported on first use: `import datasets.sim.<module>` (e.g. by the ray-casting
# processes, or `orchard-sim` before it starts them) does not pay for the whole simulator.
_EXPORTS = {"scenario_config": "scenarios", "simulate": "run", "cached_run": "cache", "SimConfig": "config",
            "ObstacleConfig": "config", "ClosedLoopSim": "closed_loop", "World": "world",
            "SkidSteerPlant": "robot", "PlantState": "robot", "ground_truth_map": "gt_map"}
__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
