"""Converting a robot between the standard and the modified DH conventions.

The memoir writes its link transform in the standard (distal) order in
(I.3)/(I.4) but uses the modified (Craig) order in Table 2 and (III.1).  The
two describe the same arm once the constant pieces at the ends of the chain
are moved into the base and flange frames:

modified -> standard
    ``RotX(α0) TransX(a0) · Π_i [RotZ(θ_i) TransZ(d_i) RotX(α_i) TransX(a_i)]``
    with ``α_n = a_n = 0``: standard row i is ``(α_i, a_i, d_i, θ_i)`` with
    the modified ``α_i, a_i`` of row i+1, and the first modified pair goes into
    the base frame.
standard -> modified
    ``Π_i [RotX(α_{i-1}) TransX(a_{i-1}) RotZ(θ_i) TransZ(d_i)] · TransX(a_n) RotX(α_n)``
    with ``α_0 = a_0 = 0``: the last standard pair goes into the flange frame.

Both conversions keep every flange pose (and SMR position) identical; the last
DH frame itself may move (only in standard -> modified, when ``a_n`` or
``α_n`` is non-zero), which is why :class:`~kincal.robot.Robot` has a flange
transform.  Note that the *deviation* parameter sets of the two conventions
are not the same (the memoir's 24 modified deviations include α0 and a0,
which are base-frame parameters in the standard convention).
"""

from __future__ import annotations

import numpy as np

from kincal.robot import Robot


def _rot_x_trans_x(alpha: float, a: float) -> np.ndarray:
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1.0, 0.0, 0.0, a], [0.0, c, -s, 0.0], [0.0, s, c, 0.0], [0.0, 0.0, 0.0, 1.0]])


def to_standard(robot: Robot) -> Robot:
    """The same arm described in the standard (distal) DH convention.

    Parameters
    ----------
    robot : Robot
        A robot in either convention (a standard robot is returned unchanged).

    Returns
    -------
    Robot
        Standard-DH robot with identical flange poses for every configuration.
    """
    if robot.convention == "standard":
        return robot
    alpha, a, d, theta = robot.dh.T
    dh = np.column_stack([np.append(alpha[1:], 0.0), np.append(a[1:], 0.0), d, theta])
    base = robot.base @ _rot_x_trans_x(alpha[0], a[0])
    return robot.replace(convention="standard", dh=dh, base=base)


def to_modified(robot: Robot) -> Robot:
    """The same arm described in the modified (Craig) DH convention.

    Parameters
    ----------
    robot : Robot
        A robot in either convention (a modified robot is returned unchanged).

    Returns
    -------
    Robot
        Modified-DH robot with identical flange poses for every configuration.
    """
    if robot.convention == "modified":
        return robot
    alpha, a, d, theta = robot.dh.T
    dh = np.column_stack([np.insert(alpha[:-1], 0, 0.0), np.insert(a[:-1], 0, 0.0), d, theta])
    flange = _rot_x_trans_x(alpha[-1], a[-1]) @ robot.flange
    return robot.replace(convention="modified", dh=dh, flange=flange)
