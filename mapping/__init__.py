"""What the world looks like: 3D->2D projection, log-odds ray casting, map cleanup."""
