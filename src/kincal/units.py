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

#: One degree in radians: ``x_deg * DEG`` is in rad, ``x_rad / DEG`` in deg.
DEG = ANGLE_TO_RAD["deg"]


def _factor(table: dict, kind: str, unit: str, where: str) -> float:
    try:
        return table[unit]
    except KeyError:
        raise ValueError(f"{where}unknown {kind} unit {unit!r} (known: {', '.join(sorted(table))})") from None


def length_factor(unit: str, *, where: str = "") -> float:
    """Factor converting a length in ``unit`` ({"mm", "m"}) to mm; ``where`` prefixes the ValueError."""
    return _factor(LENGTH_TO_MM, "length", unit, where)


def angle_factor(unit: str, *, where: str = "") -> float:
    """Factor converting an angle in ``unit`` ({"rad", "deg"}) to rad; ``where`` prefixes the ValueError."""
    return _factor(ANGLE_TO_RAD, "angle", unit, where)


def joint_factors(joint_types, angle_unit: str, length_unit: str) -> np.ndarray:
    """Factors ``(n_joints,)`` converting joint values to rad (``"R"`` joints) or mm (``"P"`` joints)."""
    ang = angle_factor(angle_unit)
    lin = length_factor(length_unit)
    return np.array([ang if t == "R" else lin for t in joint_types], dtype=float)
