"""The model layer: robots, forward kinematics, the error model, rotations and transforms."""
