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
``α_n`` is non-zero), which is why :class:`~kincal.model.robot.Robot` has a flange
transform.  Note that the *deviation* parameter sets of the two conventions
are not the same (the memoir's 24 modified deviations include α0 and a0,
which are base-frame parameters in the standard convention).

Parallel consecutive axes
    Where axes i-1 and i are (nearly) parallel the common normal of DH is
    ill-defined: a small tilt of axis i about the y axis of frame i-1 has no
    small DH deviation (the normal runs off to infinity).  Hayati's
    parameterisation (:class:`~kincal.model.robot.Robot` ``hayati``) replaces
    ``d_i`` by that tilt ``beta_{i-1}``; it exists in the modified convention
    only.  :func:`hayati_description` gives the same arm in modified DH with
    Hayati at every such joint, the description the own-arm workflow
    calibrates (:func:`kincal.arm.workflow.calibrate_arm`).
"""

from __future__ import annotations

import numpy as np

from kincal.model.robot import Robot

#: Consecutive joint axes closer to parallel (or anti-parallel) than this angle [rad] get Hayati's
#: beta in :func:`hayati_description` (the same threshold as the URDF reader's).
PARALLEL_AXES_RAD = 1e-2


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
    if robot.hayati:
        raise ValueError(f"robot {robot.name!r} uses Hayati parameters, which have no standard-DH form")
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


def parallel_joints(robot: Robot, tol: float = PARALLEL_AXES_RAD) -> tuple[int, ...]:
    """Joints ``i`` (1-based) whose axis is (anti-)parallel to the axis of joint ``i-1``.

    Parameters
    ----------
    robot : Robot
        In either convention.
    tol : float
        Largest angle [rad] between two axes (or between one and the other
        reversed) called parallel.

    Returns
    -------
    tuple of int
        Joints in ``2..n`` that are revolute and whose link to the previous
        joint has a twist ``alpha_{i-1}`` (modified numbering) within ``tol``
        of 0 or π; at a joint that already uses Hayati's beta, its tilt
        counts too.
    """
    modified = to_modified(robot)
    alpha, beta = modified.dh[:, 0], modified.beta
    # angle between z_{i-1} and z_i: RotX(alpha) RotY(beta) turns z by acos(cos(alpha) cos(beta))
    cos_angle = np.abs(np.cos(alpha) * np.cos(beta))
    angle = np.arccos(np.clip(cos_angle, 0.0, 1.0))
    return tuple(i + 1 for i in range(1, modified.n_joints)
                 if angle[i] < tol and modified.joint_types[i] == "R")


def hayati_description(robot: Robot, tol: float = PARALLEL_AXES_RAD) -> Robot:
    """The same arm in modified DH with Hayati's beta at every (near-)parallel joint.

    Parameters
    ----------
    robot : Robot
        In either convention; Hayati joints it already has are kept.
    tol : float
        Parallel-axis threshold [rad] of :func:`parallel_joints`.

    Returns
    -------
    Robot
        Modified-DH robot with ``hayati`` = its own Hayati joints plus
        :func:`parallel_joints` (beta 0 at the new ones, so every flange pose
        and SMR position is unchanged); ``robot`` converted by
        :func:`to_modified` when it has no parallel joint to add.
    """
    modified = to_modified(robot)
    joints = tuple(sorted(set(modified.hayati) | set(parallel_joints(modified, tol))))
    return modified if joints == modified.hayati else modified.replace(hayati=joints)
