"""Where am I: IMU preintegration, LiDAR-inertial odometry, factor-graph backend, localisation,
and the map-building pipeline that chains odometry and mapping."""
