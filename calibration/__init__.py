"""How are my sensors mounted: LiDAR-IMU extrinsic rotation, translation and time offset."""
