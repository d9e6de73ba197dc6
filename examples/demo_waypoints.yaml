# Two inspection stops along the first alley of the demo orchard, in the frame of the demo's map
# (the odometry frame: the robot started at the origin facing +x). Without `start`, the robot
# starts at the first waypoint.
start: {x: 0.0, y: 0.0, yaw: 0.0}
waypoints:
  - {x: 10.0, y: 0.0, yaw: 0.0, dwell_s: 5}
  - {x: 20.0, y: 0.0, yaw: 0.0, dwell_s: 5}
