"""Robot, URDF, measurement and target files: reading, writing and naming robots."""
