"""kincal: kinematic calibration of serial arms with Kalman and particle filters.

The reproducible companion to a Master's memoir on the calibration of a
Kawasaki RS10N with an extended Kalman filter followed by a particle filter.
Millimetres and radians throughout; batch dimensions first.

Messages go through :mod:`logging` (loggers named after the modules, under
``kincal``); the library installs no handler but a :class:`logging.NullHandler`,
so it is silent unless the application configures logging (the ``kincal``
command shows INFO and above on stderr).
"""

import logging as _logging

# Before the submodules, so that any of them can import it at module level.
__version__ = "0.1.0"

from kincal.model.kinematics import (
    forward_kinematics,
    identification_jacobian,
    joint_frames,
    position_errors,
    smr_positions,
)
from kincal.model.robot import Robot, RobotError
from kincal.formats.robots import builtin_robot_names, load_robot, rs10n
from kincal.formats.robot_file import read_robot_file, write_robot_file

_logging.getLogger(__name__).addHandler(_logging.NullHandler())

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
