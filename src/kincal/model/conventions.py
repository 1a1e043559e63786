"""Converting a robot between the standard and the modified DH conventions.

The memoir writes its link transform in the standard order in (I.3)/(I.4) but uses the
modified (Craig) order in Table 2 and (III.1).  Both describe the same arm once the constant
pieces at the ends of the chain move into the base and flange frames: modified → standard puts
``RotX(α0) TransX(a0)`` into the base (standard row i takes α_i, a_i of modified row i+1);
standard → modified puts ``TransX(a_n) RotX(α_n)`` into the flange.  Every flange pose is kept;
the deviation sets differ (the memoir's 24 modified deviations include α0 and a0).

Where consecutive axes are (nearly) parallel the DH common normal is ill-defined; Hayati's
``beta_{i-1}`` (modified convention only) replaces ``d_i`` (:func:`hayati_description`, the
description the own-arm workflow calibrates).
"""

from __future__ import annotations

import numpy as np

from kincal.model.robot import Robot
from kincal.model.transforms import rot, trans

#: Consecutive joint axes closer to parallel (or anti-parallel) than this angle [rad] get Hayati's
#: beta in :func:`hayati_description` (the same threshold as the URDF reader's).
PARALLEL_AXES_RAD = 1e-2


def to_standard(robot: Robot) -> Robot:
    """The same arm (identical flange poses) in the standard DH convention; a standard robot as is."""
    if robot.convention == "standard":
        return robot
    if robot.hayati:
        raise ValueError(f"robot {robot.name!r} uses Hayati parameters, which have no standard-DH form")
    alpha, a, d, theta = robot.dh.T
    dh = np.column_stack([np.append(alpha[1:], 0.0), np.append(a[1:], 0.0), d, theta])
    base = robot.base @ (rot("x", alpha[0]) @ trans(a[0]))
    return robot.replace(convention="standard", dh=dh, base=base)


def to_modified(robot: Robot) -> Robot:
    """The same arm (identical flange poses) in the modified DH convention; a modified robot as is."""
    if robot.convention == "modified":
        return robot
    alpha, a, d, theta = robot.dh.T
    dh = np.column_stack([np.insert(alpha[:-1], 0, 0.0), np.insert(a[:-1], 0, 0.0), d, theta])
    flange = (rot("x", alpha[-1]) @ trans(a[-1])) @ robot.flange
    return robot.replace(convention="modified", dh=dh, flange=flange)


def parallel_joints(robot: Robot, tol: float = PARALLEL_AXES_RAD) -> tuple[int, ...]:
    """Revolute joints ``i`` in ``2..n`` (1-based) whose axis is within ``tol`` [rad] of
    (anti-)parallel to joint ``i-1``'s (twist ``alpha_{i-1}`` and any Hayati tilt counted)."""
    modified = to_modified(robot)
    alpha, beta = modified.dh[:, 0], modified.beta
    # angle between z_{i-1} and z_i: RotX(alpha) RotY(beta) turns z by acos(cos(alpha) cos(beta))
    cos_angle = np.abs(np.cos(alpha) * np.cos(beta))
    angle = np.arccos(np.clip(cos_angle, 0.0, 1.0))
    return tuple(i + 1 for i in range(1, modified.n_joints)
                 if angle[i] < tol and modified.joint_types[i] == "R")


def hayati_description(robot: Robot, tol: float = PARALLEL_AXES_RAD) -> Robot:
    """The same arm in modified DH with Hayati's beta (0, so no pose changes) added at every
    :func:`parallel_joints` joint (threshold ``tol`` [rad]); existing Hayati joints are kept."""
    modified = to_modified(robot)
    joints = tuple(sorted(set(modified.hayati) | set(parallel_joints(modified, tol))))
    return modified if joints == modified.hayati else modified.replace(hayati=joints)
