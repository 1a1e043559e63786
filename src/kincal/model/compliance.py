"""Gravity compliance: the joints a robot actually reaches under its own weight.

A first-order gearbox deflection under the arm's weight lumped at the flange (identified by
``kincal calibrate --identify …,compliance``)::

    q_actual_j = q_j + k_j g_j(q)          (j a compliant revolute joint)

``g_j(q)`` [m] the lever of a unit weight at the flange about joint j's axis, ``k_j`` [rad/m]
in ``robot.compliance`` (``{joint: k}``, 1-based).  "Down" is minus the base z axis, so
re-fitting the base frame changes no lever.  Units: joints rad/mm, levers m, ``k`` rad/m.
"""

from __future__ import annotations

import numpy as np

from kincal.model.kinematics import joint_axes
from kincal.units import LENGTH_TO_MM

__all__ = ["actual_joints", "gravity_levers"]


def gravity_levers(robot, joints, compliance_joints) -> np.ndarray:
    """Lever ``g_j = ((p_flange − o_j) × (−ẑ)) · z_j`` (M, c) [m] of a unit weight at the flange
    about each compliant joint's axis (``o_j``, ``z_j``), ``ẑ`` the base z axis.

    Parameters
    ----------
    robot : Robot
    joints : array_like, shape (M, n)
        Commanded joints [rad, mm].
    compliance_joints : sequence of int
        Joints numbered from 1.
    """
    joints = np.asarray(joints, dtype=float)
    if not len(compliance_joints):
        return np.zeros((joints.shape[0], 0))
    frames, axes, points = joint_axes(robot, joints)  # world frame
    up = robot.base[:3, 2]
    flange = frames[:, -1, :3, 3]
    out = [np.einsum("mi,mi->m", np.cross(flange - points[:, j - 1], -up), axes[:, j - 1]) / LENGTH_TO_MM["m"]
           for j in compliance_joints]
    return np.stack(out, axis=-1)


def actual_joints(robot, joints) -> np.ndarray:
    """The joints the arm reaches when commanded ``joints``: ``q + k g(q)`` (unchanged without compliance).

    Parameters
    ----------
    robot : Robot
        Its ``compliance`` ``{joint: k [rad/m]}`` (empty: rigid arm).
    joints : array_like, shape (M, n) or (n,)
        Commanded joints [rad, mm].

    Returns
    -------
    ndarray, same shape as ``joints``
        [rad, mm]; a new array.
    """
    q = np.array(joints, dtype=float)
    if not robot.compliance:
        return q
    q2 = np.atleast_2d(q)  # a view of q
    compliant = sorted(robot.compliance)
    k = np.array([robot.compliance[j] for j in compliant])
    q2[:, [j - 1 for j in compliant]] += gravity_levers(robot, q2, compliant) * k
    return q
