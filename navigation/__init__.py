"""How do I get there: costmaps, global planners, DWA, skid-steer kinematics, missions."""
