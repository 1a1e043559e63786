"""kincal: kinematic calibration of serial arms with Kalman and particle filters.

The reproducible companion to a Master's memoir on the calibration of a
Kawasaki RS10N with an extended Kalman filter followed by a particle filter.
Millimetres and radians throughout; batch dimensions first.

Messages go through :mod:`logging` (loggers named after the modules, under
``kincal``); the library installs no handler but a :class:`logging.NullHandler`,
so it is silent unless the application configures logging (the ``kincal``
command shows INFO and above on stderr).

The names below are loaded on first use, so that ``import kincal`` (and ``kincal --help``)
does not wait for numpy and scipy.
"""

import importlib as _importlib
import logging as _logging

__version__ = "0.1.0"

#: Each public name and the module defining it.
_EXPORTS = {
    **dict.fromkeys(("forward_kinematics", "identification_jacobian", "joint_frames", "position_errors",
                     "smr_positions"), "kincal.model.kinematics"),
    **dict.fromkeys(("Robot", "RobotError"), "kincal.model.robot"),
    **dict.fromkeys(("builtin_robot_names", "load_robot", "rs10n"), "kincal.formats.robots"),
    **dict.fromkeys(("read_robot_file", "write_robot_file"), "kincal.formats.robot_file"),
}

__all__ = sorted(_EXPORTS)

_logging.getLogger(__name__).addHandler(_logging.NullHandler())


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'kincal' has no attribute {name!r}")
    value = globals()[name] = getattr(_importlib.import_module(_EXPORTS[name]), name)
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
