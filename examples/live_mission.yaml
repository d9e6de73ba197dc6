# orchard-navigate --live on the orchard-rows robot of `orchard-sim --live`: along the alley
# between the first two rows (map frame, metres, radians). The start is where the simulated
# robot stands; the localiser gets it as --initial-pose -3,2,0.
start: {x: -3.0, y: 2.0, yaw: 0.0}
waypoints:
  - {x: 1.0, y: 2.0, yaw: 0.0, dwell_s: 0.5}
  - {x: 5.0, y: 2.0, yaw: 0.0}
