"""Gravity compliance of a robot: the joints it actually reaches under its own weight.

The model (identified by ``kincal calibrate --identify …,compliance``,
:mod:`kincal.calibration.full_pose`) is a first-order joint (gearbox)
deflection under the arm's weight lumped at the flange,

    q_actual_j = q_j + k_j g_j(q)          (j a compliant revolute joint)

``g_j(q)`` [m] the lever of a unit weight at the flange about joint j's axis
(:func:`gravity_levers`), ``k_j`` [rad/m] a stiffness and a weight lumped
together.  A :class:`~kincal.model.robot.Robot` carries its ``k_j`` in
``robot.compliance`` (``{joint: k}``, joints numbered from 1) and every
command that evaluates a robot goes through :func:`actual_joints` first.

The levers depend only on the arm's own geometry (DH table, flange): "down"
is minus the base frame's z axis, so re-fitting the base frame (another
tracker placement) changes no lever.

Units: joints rad/mm, levers m, ``k`` rad/m.
"""

from __future__ import annotations

import numpy as np

from kincal.model.kinematics import joint_frames

__all__ = ["actual_joints", "gravity_levers"]


def gravity_levers(robot, joints, compliance_joints) -> np.ndarray:
    """Lever ``g_j(q)`` of a unit weight at the flange about each compliant joint's axis, (M, c) [m].

    ``g_j = ((p_flange − o_j) × (−ẑ)) · z_j`` with ``o_j, z_j`` a point on and
    the direction of joint j's axis and ``ẑ`` the base frame's z axis (up for
    a floor-mounted arm), lengths in m: the gravity torque about joint j of a
    load lumped at the flange, per unit weight.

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
    frames = joint_frames(robot, joints)  # (M, n+1, 4, 4), world frame
    up = robot.base[:3, 2]
    flange = frames[:, -1, :3, 3]
    axis_frame = [j - 1 if robot.convention == "standard" else j for j in compliance_joints]
    out = []
    for k in axis_frame:
        origin, axis = frames[:, k, :3, 3], frames[:, k, :3, 2]
        out.append(np.einsum("mi,mi->m", np.cross(flange - origin, -up), axis) / 1000.0)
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
    single = q.ndim == 1
    q2 = q[None, :] if single else q
    compliant = sorted(robot.compliance)
    k = np.array([robot.compliance[j] for j in compliant])
    q2[:, [j - 1 for j in compliant]] += gravity_levers(robot, q2, compliant) * k
    return q2[0] if single else q2
