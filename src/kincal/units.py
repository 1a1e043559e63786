"""Unit conversion at the library's edges.

Inside kincal every length is in millimetres and every angle in radians.
Files, tables and plots may use other units; they are converted here, in
one place, so that no other module multiplies by 1000 or by pi/180.
"""

from __future__ import annotations

import numpy as np

#: Factor that turns a length in the named unit into millimetres.
LENGTH_TO_MM = {"mm": 1.0, "m": 1000.0}

#: Factor that turns an angle in the named unit into radians.
ANGLE_TO_RAD = {"rad": 1.0, "deg": np.pi / 180.0}


def _factor(table: dict, kind: str, unit: str, where: str) -> float:
    try:
        return table[unit]
    except KeyError:
        raise ValueError(f"{where}unknown {kind} unit {unit!r} (known: {', '.join(sorted(table))})") from None


def length_factor(unit: str, *, where: str = "") -> float:
    """Return the factor that converts a length in ``unit`` to millimetres.

    Parameters
    ----------
    unit : {"mm", "m"}
        Length unit.
    where : str, optional
        Context for the error message (file name, column, key).

    Raises
    ------
    ValueError
        If the unit is not a known length unit.
    """
    return _factor(LENGTH_TO_MM, "length", unit, where)


def angle_factor(unit: str, *, where: str = "") -> float:
    """Return the factor that converts an angle in ``unit`` to radians.

    Parameters
    ----------
    unit : {"rad", "deg"}
        Angle unit.
    where : str, optional
        Context for the error message (file name, column, key).

    Raises
    ------
    ValueError
        If the unit is not a known angle unit.
    """
    return _factor(ANGLE_TO_RAD, "angle", unit, where)


def joint_factors(joint_types, angle_unit: str, length_unit: str) -> np.ndarray:
    """Per-joint factors converting joint values to rad (revolute) or mm (prismatic).

    Parameters
    ----------
    joint_types : sequence of {"R", "P"}, length n_joints
        Joint types.
    angle_unit, length_unit : str
        Units of revolute and prismatic joint values.

    Returns
    -------
    factors : ndarray, shape (n_joints,)
        Multiply joint values by these to get library units.
    """
    ang = angle_factor(angle_unit)
    lin = length_factor(length_unit)
    return np.array([ang if t == "R" else lin for t in joint_types], dtype=float)
