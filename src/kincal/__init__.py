"""kincal: kinematic calibration of serial arms with Kalman and particle filters.

The reproducible companion to a Master's memoir on the calibration of a
Kawasaki RS10N with an extended Kalman filter followed by a particle filter.
Millimetres and radians throughout; batch dimensions first.
"""

from kincal.kinematics import (
    forward_kinematics,
    identification_jacobian,
    joint_frames,
    position_errors,
    smr_positions,
)
from kincal.robot import Robot, RobotError, builtin_robot_names, load_robot, rs10n
from kincal.robot_file import read_robot_file, write_robot_file

__version__ = "0.1.0"

__all__ = [
    "Robot",
    "RobotError",
    "builtin_robot_names",
    "forward_kinematics",
    "identification_jacobian",
    "joint_frames",
    "load_robot",
    "position_errors",
    "read_robot_file",
    "rs10n",
    "smr_positions",
    "write_robot_file",
]
