"""Batched forward kinematics (I.5)/(III.2) and the identification Jacobian (III.7).

Shapes follow one rule: batch dimensions first, object dimensions last.

* joint values ``q``: ``(M, n)`` — M configurations of an n-joint arm; a single
  configuration ``(n,)`` is promoted to a batch of one, ``(1, n)``;
* DH deviations ``deviations``: ``(..., 4 n)`` in the order (III.8), any number of
  leading batch dimensions (parameter sets, particles, sigma points);
* results: ``(..., M, 4, 4)`` frames, ``(..., M, 3)`` positions,
  ``(..., M, 3, 4 n)`` Jacobians.

There is one code path.  A frame is carried as its three axis columns and its
origin, and each link right-multiplies it by elementary rotations and
translations, written out element-wise so that numpy evaluates all poses and
all parameter sets at once with no 4x4 matrix products and no Python loop over
poses (the only loop is over the n links).  Positions, frames and the Jacobian
all come from :func:`propagate_frames`.

Three specialised paths serve the per-measurement methods, each tested against
it (``tests/test_kinematics_fast_paths.py``): :class:`ScalarChain` (one pose,
one set, Python floats: the EKF/IEKF updates), :func:`link_matrix_positions`
(a few dozen sets at one pose: the UKF's sigma points, to rounding) and
:func:`positions_at_one_pose` / ``_propagate_one_set`` (many sets at one pose,
one set at many poses: the same operations into reused buffers, bit for bit).

Units: millimetres and radians.

An optional compiled kernel (numba, :mod:`kincal._kinematics_numba`) computes
SMR positions and the one-set Jacobian when asked — environment variable
``KINCAL_KINEMATICS=numba`` or ``with use_kernel("numba"):`` — and numba is
installed; the numpy path is the reference, the default and the fallback
(results agree to rounding, not bit for bit).
"""

from __future__ import annotations

import math
import os
import threading
import warnings
from contextlib import contextmanager

import numpy as np

from kincal.robot import Robot, load_robot

#: Kinematics back-ends: the numpy reference and the optional numba kernel.
KERNELS = ("numpy", "numba")


def _kernel_from_environment() -> str:
    name = os.environ.get("KINCAL_KINEMATICS", "numpy").strip().lower() or "numpy"
    if name not in KERNELS:
        raise ValueError(f"environment variable KINCAL_KINEMATICS must be one of {', '.join(KERNELS)}, got {name!r}")
    return name


_active_kernel = _kernel_from_environment()
_warned_missing = False


def active_kernel() -> str:
    """Name of the kinematics back-end in use (``"numpy"`` or ``"numba"``)."""
    return _active_kernel


@contextmanager
def use_kernel(name: str):
    """Use the ``"numpy"`` or ``"numba"`` kinematics back-end inside a ``with`` block."""
    global _active_kernel
    if name not in KERNELS:
        raise ValueError(f"kernel must be one of {', '.join(KERNELS)}, got {name!r}")
    previous, _active_kernel = _active_kernel, name
    try:
        yield
    finally:
        _active_kernel = previous


def compiled_kernel(robot: Robot):
    """The numba kernel module when it is asked for and covers ``robot``, else None (numpy path)."""
    global _warned_missing
    if _active_kernel != "numba":
        return None
    from kincal import _kinematics_numba as kernel

    if not kernel.AVAILABLE:
        if not _warned_missing:
            warnings.warn("KINCAL_KINEMATICS=numba but numba is not installed; using numpy", RuntimeWarning, stacklevel=3)
            _warned_missing = True
        return None
    return kernel if kernel.supports(robot) else None

#: From this many parameter sets at one pose, :func:`smr_positions` takes
#: :func:`positions_at_one_pose` (bit for bit the same positions, reused buffers).
ONE_POSE_SETS = 64

#: Largest number of (parameter set x pose) evaluations done in one numpy pass
#: by :func:`smr_positions`; larger batches are split into chunks of this size
#: so that memory stays bounded (about 100 bytes per evaluation and array).
DEFAULT_CHUNK = 1 << 17


# ---------------------------------------------------------------------------
# Input checking
# ---------------------------------------------------------------------------


def check_joints(robot: Robot, q, *, name: str = "q") -> np.ndarray:
    """Validate joint values and return them as a float array ``(M, n)``.

    Parameters
    ----------
    robot : Robot
        The arm the joint values belong to.
    q : array_like, shape (M, n) or (n,)
        Joint values [rad for revolute, mm for prismatic joints].

    Raises
    ------
    ValueError
        On a wrong shape, a wrong number of joints, or NaN/infinite entries
        (the message names the first bad pose and joint).
    """
    try:
        q = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers") from None
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2:
        raise ValueError(f"{name} must have shape (M, {robot.n_joints}) or ({robot.n_joints},), got {q.shape}")
    if q.shape[1] != robot.n_joints:
        raise ValueError(
            f"{name} has {q.shape[1]} joint values per configuration but robot "
            f"{robot.name!r} has {robot.n_joints} joints"
        )
    bad = ~np.isfinite(q)
    if bad.any():
        pose, joint = np.argwhere(bad)[0]
        raise ValueError(f"{name} has a non-finite value ({q[pose, joint]}) at pose {pose}, joint {joint + 1}")
    return q


def check_deviations(robot: Robot, deviations, *, name: str = "deviations") -> np.ndarray:
    """Validate DH deviations and return them as a float array ``(..., 4 n)``.

    ``None`` means no deviation (the nominal robot) and returns zeros ``(4 n,)``.
    """
    if deviations is None:
        return np.zeros(robot.n_parameters)
    x = np.asarray(deviations, dtype=float)
    if x.ndim == 0 or x.shape[-1] != robot.n_parameters:
        raise ValueError(
            f"{name} must have shape (..., {robot.n_parameters}) for robot {robot.name!r} "
            f"(order {robot.parameter_names[0]}..{robot.parameter_names[-1]}), got {x.shape}"
        )
    if not np.all(np.isfinite(x)):
        index = np.argwhere(~np.isfinite(x))[0]
        raise ValueError(
            f"{name} has a non-finite value for {robot.parameter_names[index[-1]]} at index {tuple(index)}"
        )
    return x


# ---------------------------------------------------------------------------
# The one code path
# ---------------------------------------------------------------------------


def _rot_x(y, z, angle):
    """Right-multiply a frame by RotX(angle): returns the new (y, z) columns."""
    c, s = np.cos(angle), np.sin(angle)
    return c * y + s * z, c * z - s * y


def _rot_y(x, z, angle):
    """Right-multiply a frame by RotY(angle): returns the new (x, z) columns."""
    c, s = np.cos(angle), np.sin(angle)
    return c * x - s * z, s * x + c * z


def _rot_z(x, y, angle):
    """Right-multiply a frame by RotZ(angle): returns the new (x, y) columns."""
    c, s = np.cos(angle), np.sin(angle)
    return c * x + s * y, c * y - s * x


def _rot_z_cs(x, y, c, s):
    """Right-multiply a frame by RotZ given its cosine and sine: the new (x, y) columns."""
    return c * x + s * y, c * y - s * x


def _joint_angle_cos_sin(offset, q_i, addition=None):
    """cos and sin of ``offset + q_i``, shape (..., M), from ``offset (..., 1)`` and ``q_i (M,)``.

    When both the batch of parameter sets and the poses are many, the angle
    addition formulas (cos(a+b) = cos a cos b − sin a sin b, …) turn the
    2 × (sets × poses) transcendental calls into 2 × (sets + poses) and four
    products: the joint values are shared by every parameter set and the
    deviations by every pose.  The results agree with ``cos(offset + q_i)`` to
    a few units in the last place (tested).  For one set or one pose the
    direct form is used, so those paths (the filters, least squares) are
    unchanged bit for bit.  ``addition`` forces the choice (so that the
    chunks of one call all take the same path).
    """
    if addition is None:
        addition = offset.size > 1 and q_i.size > 1
    if addition:
        ca, sa = np.cos(offset), np.sin(offset)
        cb, sb = np.cos(q_i), np.sin(q_i)
        return ca * cb - sa * sb, sa * cb + ca * sb
    angle = offset + q_i
    return np.cos(angle), np.sin(angle)


def _last(v):
    """Components-first (3, ..., M) to the public layout (..., M, 3), contiguous."""
    return np.ascontiguousarray(np.moveaxis(v, 0, -1))


def propagate_frames(robot: Robot, q: np.ndarray, deviations: np.ndarray, *, record: bool = False, addition=None):
    """Carry the base frame through the chain, link by link.

    Vectors are stored components first, ``(3, ..., M)``, so that every
    element-wise operation runs over the long pose axis (numpy is slow on a
    trailing axis of length 3); the public functions convert to ``(..., M, 3)``
    once, at the end (:func:`_last`).

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (M, n)
        Checked joint values.
    deviations : ndarray, shape (..., 4 n)
        Checked DH deviations.
    record : bool
        If true, also return what the Jacobian needs at every link.
    addition : bool, optional
        Joint-angle cosines by the addition formulas (see
        :func:`_joint_angle_cos_sin`); default: when there are several
        parameter sets and several poses.

    Returns
    -------
    frame : tuple of 4 ndarrays, each shape (3, ..., M)
        Axis columns ``x, y, z`` and origin ``t`` of the last DH frame,
        expressed in the world frame (robot.base applied).
    links : list of dict, only if ``record``
        Per joint: ``x_before``/``t_before`` (frame before the link)
        and ``z_after``/``t_after`` (standard: ``z_before``, ``x_after``) —
        the axes about which the four DH parameters of that link act (see
        :func:`identification_jacobian`) — and ``frame_after``, the
        ``(x, y, z, t)`` columns of frame i.  All shaped (3, ..., M).
    """
    if not record and deviations.ndim == 1 and addition is not True and q.shape[0] >= ONE_SET_POSES \
            and not np.any(robot.hayati_mask):
        return _propagate_one_set(robot, q, deviations)
    n = robot.n_joints
    params = robot.nominal_parameters + deviations  # (..., 4n)
    batch = params.shape[:-1]
    alpha, a, d, theta = (params[..., k * n : (k + 1) * n] for k in range(4))
    m = q.shape[0]
    shape = (3,) + batch + (m,)
    # The base columns broadcast on first use; no copies of the full shape are made up front.
    ones = (1,) * (len(batch) + 1)
    x, y, z, t = (robot.base[:3, k].reshape((3,) + ones) for k in range(4))
    links = []
    modified = robot.convention == "modified"
    hayati = robot.hayati_mask
    for i in range(n):
        qi = q[:, i]  # (M,)
        if hayati[i]:  # the d slot holds beta_{i-1}; d_i is fixed at its table value
            theta_i = theta[..., i, None] + qi
            beta_i, d_i = d[..., i, None], robot.dh[i, 2]
        elif robot.joint_types[i] == "R":
            theta_i = theta[..., i, None] + qi  # (..., M)
            d_i = d[..., i, None]  # (..., 1)
        else:
            theta_i = theta[..., i, None]
            d_i = d[..., i, None] + qi
        alpha_i, a_i = alpha[..., i, None], a[..., i, None]
        if modified and hayati[i]:
            # RotX(alpha_{i-1}) RotY(beta_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i)
            x_before, t_before = x, t
            y, z = _rot_x(y, z, alpha_i)
            y_mid = y
            x, z = _rot_y(x, z, beta_i)
            x_a = x
            t = t + a_i * x
            x, y = _rot_z(x, y, theta_i)
            t = t + d_i * z
            if record:
                links.append(dict(x_before=x_before, t_before=t_before, x_a=x_a, y_beta=y_mid,
                                  z_after=z, t_after=t, frame_after=(x, y, z, t)))
        elif modified:
            # RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i)
            x_before, t_before = x, t
            t = t + a_i * x
            y, z = _rot_x(y, z, alpha_i)
            if robot.joint_types[i] == "R":
                x, y = _rot_z_cs(x, y, *_joint_angle_cos_sin(theta[..., i, None], qi, addition))
            else:
                x, y = _rot_z(x, y, theta_i)
            t = t + d_i * z
            if record:
                links.append(dict(x_before=x_before, t_before=t_before, x_a=x_before, z_after=z, t_after=t,
                                  frame_after=(x, y, z, t)))
        else:
            # RotZ(theta_i) TransZ(d_i) TransX(a_i) RotX(alpha_i)
            z_before, t_before = z, t
            t = t + d_i * z
            if robot.joint_types[i] == "R" and not hayati[i]:
                x, y = _rot_z_cs(x, y, *_joint_angle_cos_sin(theta[..., i, None], qi, addition))
            else:
                x, y = _rot_z(x, y, theta_i)
            t = t + a_i * x
            y, z = _rot_x(y, z, alpha_i)
            if record:
                links.append(dict(z_before=z_before, t_before=t_before, x_after=x, t_after=t,
                                  frame_after=(x, y, z, t)))
    frame = tuple(v if v.shape == shape else np.broadcast_to(v, shape) for v in (x, y, z, t))
    return (frame, links) if record else frame


def _to_matrix(x, y, z, t) -> np.ndarray:
    """4x4 transforms (..., M, 4, 4) from components-first columns (3, ..., M)."""
    out = np.zeros(np.broadcast_shapes(x.shape, t.shape)[1:] + (4, 4))
    for k, v in enumerate((x, y, z, t)):
        out[..., :3, k] = np.moveaxis(v, 0, -1)
    out[..., 3, 3] = 1.0
    return out


def tool_point(robot: Robot) -> np.ndarray:
    """SMR position in the last DH frame, shape (3,) [mm] (cached on the robot)."""
    return robot.tool_point


def _cross_into(out, u, v) -> None:
    """Write ``u × v`` of components-first vectors (3, ...) into ``out`` (3, ...)."""
    out[0] = u[1] * v[2] - u[2] * v[1]
    out[1] = u[2] * v[0] - u[0] * v[2]
    out[2] = u[0] * v[1] - u[1] * v[0]


def point_in_world(frame, point) -> np.ndarray:
    """World position (..., M, 3) of a point given in the last DH frame.

    ``point`` is (3,) or components-first (3, ..., 1) for a per-batch point.
    """
    x, y, z, t = frame
    return _last(t + point[0] * x + point[1] * y + point[2] * z)


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------


def forward_kinematics(robot, q, deviations=None, *, frame: str = "flange") -> np.ndarray:
    """Homogeneous transforms of the end effector, (I.5)/(III.2): the forward geometric model (I.5)–(I.10).

    Parameters
    ----------
    robot : Robot or str
        The arm (a :class:`~kincal.robot.Robot`, a built-in name or a robot file).
    q : array_like, shape (M, n) or (n,)
        Joint values [rad for revolute, mm for prismatic joints].
    deviations : array_like, shape (..., 4 n), optional
        DH deviations added to the nominal table, order (III.8) [rad, mm].
    frame : {"flange", "last"}
        ``"flange"`` applies ``robot.flange`` after the last DH frame;
        ``"last"`` returns the last DH frame itself (frame n of (I.5)).

    Returns
    -------
    world_T_frame : ndarray, shape (..., M, 4, 4)
        Transforms from the world frame (``robot.base`` applied; the base
        frame itself when ``robot.base`` is the identity) to the requested
        frame, lengths in mm.
    """
    robot = load_robot(robot)
    q = check_joints(robot, q)
    x_dev = check_deviations(robot, deviations)
    out = _to_matrix(*propagate_frames(robot, q, x_dev))
    if frame == "flange":
        if not np.array_equal(robot.flange, np.eye(4)):
            out = out @ robot.flange
    elif frame != "last":
        raise ValueError(f"frame must be 'flange' or 'last', got {frame!r}")
    return out


def joint_frames(robot, q, deviations=None) -> np.ndarray:
    """Every frame of the chain, base frame 0 to last DH frame n.

    Parameters
    ----------
    robot : Robot or str
    q : array_like, shape (M, n) or (n,)
        Joint values [rad, mm].
    deviations : array_like, shape (..., 4 n), optional
        DH deviations, order (III.8) [rad, mm].

    Returns
    -------
    world_T_frames : ndarray, shape (..., M, n + 1, 4, 4)
        ``[..., k, :, :]`` is the transform from the world frame to DH frame k
        (frame 0 is the robot base, i.e. ``robot.base``), lengths in mm.
    """
    robot = load_robot(robot)
    q = check_joints(robot, q)
    x_dev = check_deviations(robot, deviations)
    _, links = propagate_frames(robot, q, x_dev, record=True)
    frames = [_to_matrix(*link["frame_after"]) for link in links]
    base = np.broadcast_to(robot.base, frames[0].shape)
    return np.stack([base] + frames, axis=-3)


def smr_positions(robot, q, deviations=None, *, chunk: int = DEFAULT_CHUNK) -> np.ndarray:
    """Positions of the SMR (tool point) in the world frame, (III.23).

    Parameters
    ----------
    robot : Robot or str
        The arm; its ``smr`` offset (``Ae``) and ``flange`` and ``base`` frames apply.
    q : array_like, shape (M, n) or (n,)
        Joint values [rad for revolute, mm for prismatic joints].
    deviations : array_like, shape (..., 4 n), optional
        DH deviations, order (III.8) [rad, mm]; leading dimensions are batches
        of parameter sets (e.g. particles).
    chunk : int
        Largest number of (parameter set x pose) evaluations per numpy pass;
        bigger batches are computed chunk by chunk to bound memory.

    Returns
    -------
    positions : ndarray, shape (..., M, 3)
        SMR positions [mm].
    """
    robot = load_robot(robot)
    q = check_joints(robot, q)
    x_dev = check_deviations(robot, deviations)
    point = tool_point(robot)
    batch = x_dev.shape[:-1]
    n_sets = int(np.prod(batch, dtype=np.int64))
    # The compiled kernel: many poses, or many sets at one pose (the bootstrap filter's
    # step); one set at one pose stays on numpy (the kernel's call overhead dominates).
    compiled = compiled_kernel(robot) if q.shape[0] > 1 or n_sets >= ONE_POSE_SETS else None
    if compiled is not None:
        params = _params_buffer(n_sets, robot.n_parameters)  # reused: a fresh (S, 4n) block faults in every call
        np.add(robot.nominal_parameters, x_dev.reshape(n_sets, robot.n_parameters), out=params)
        return compiled.positions(robot, q, params, point).reshape(batch + (q.shape[0], 3))
    per_chunk = max(1, chunk // max(q.shape[0], 1))
    if q.shape[0] == 1 and n_sets >= ONE_POSE_SETS and not np.any(robot.hayati_mask):
        # Many sets at one pose (the bootstrap filter): the same operations into reused buffers.
        flat = x_dev.reshape(n_sets, robot.n_parameters)
        out = np.empty((n_sets, 3))
        for start in range(0, n_sets, per_chunk):
            stop = min(start + per_chunk, n_sets)
            out[start:stop] = positions_at_one_pose(robot, q[0], flat[start:stop])
        return out.reshape(batch + (1, 3))
    addition = n_sets > 1 and q.shape[0] > 1  # the same kinematic path for every chunk
    if n_sets <= per_chunk:
        return point_in_world(propagate_frames(robot, q, x_dev, addition=addition), point)
    flat = x_dev.reshape(n_sets, robot.n_parameters)
    out = np.empty((n_sets, q.shape[0], 3))
    for start in range(0, n_sets, per_chunk):
        stop = min(start + per_chunk, n_sets)
        out[start:stop] = point_in_world(propagate_frames(robot, q, flat[start:stop], addition=addition), point)
    return out.reshape(batch + (q.shape[0], 3))


def identification_jacobian(robot, q, deviations=None) -> np.ndarray:
    """Analytic identification Jacobian of the SMR position, (III.4)–(III.7).

    Derivative of the SMR position (world frame) with respect to the 4 n DH
    parameters, evaluated at ``nominal + deviations`` — not only at nominal.
    Each column is the motion of the SMR caused by a small change of one
    parameter: a DH angle turns the SMR about a frame axis, a DH length
    translates it along one.  For the modified convention, link i contributes

    * ``dp/dalpha_{i-1} = x_{i-1} × (p − o_{i-1})``,  ``dp/da_{i-1} = x_{i-1}``,
    * ``dp/dtheta_i = z_i × (p − o_i)``,  ``dp/dd_i = z_i``,

    and for the standard convention

    * ``dp/dtheta_i = z_{i-1} × (p − o_{i-1})``,  ``dp/dd_i = z_{i-1}``,
    * ``dp/dalpha_i = x_i × (p − o_i)``,  ``dp/da_i = x_i``.

    At a Hayati joint (``robot.hayati``) the d column is
    ``dp/dbeta_{i-1} = y' × (p − o_{i-1})``, y' the y axis after RotX(alpha_{i-1}),
    and the a column is the x axis after RotY(beta_{i-1}).

    These are the first-order terms E_1 of the expansion (III.5) of the flange pose in the deviations.
    Stacking the top three rows of the last column of M_P (III.6) for the four
    parameter families gives exactly these columns, J = [J11 J12 J13 J14] of (III.7).

    Parameters
    ----------
    robot : Robot or str
    q : array_like, shape (M, n) or (n,)
        Joint values [rad, mm].
    deviations : array_like, shape (..., 4 n), optional
        Point at which to linearise, as deviations from nominal [rad, mm].

    Returns
    -------
    jacobian : ndarray, shape (..., M, 3, 4 n)
        ``jacobian[..., k, :, j]`` is ∂p_k/∂X_j: mm/rad for angle columns,
        mm/mm for length columns.
    """
    robot = load_robot(robot)
    q = check_joints(robot, q)
    x_dev = check_deviations(robot, deviations)
    return positions_and_jacobian(robot, q, x_dev)[1]


def positions_and_jacobian(robot: Robot, q: np.ndarray, x_dev: np.ndarray):
    """SMR positions (..., M, 3) and identification Jacobian (..., M, 3, 4 n) in one pass.

    ``q`` and ``x_dev`` must already be checked; see :func:`identification_jacobian`.
    """
    compiled = compiled_kernel(robot) if x_dev.ndim == 1 else None
    if compiled is not None:
        return compiled.positions_and_jacobian(robot, q, robot.nominal_parameters + x_dev, tool_point(robot))
    frame, links = propagate_frames(robot, q, x_dev, record=True)
    x, y, z, t = frame
    point = tool_point(robot)
    p = t + point[0] * x + point[1] * y + point[2] * z  # (3, ..., M)
    n = robot.n_joints
    # Built components first, (3, ..., M, 4n), so every write runs over the pose axis.
    jac = np.empty(p.shape + (4 * n,))
    for i, link in enumerate(links):
        if robot.convention == "modified":
            axis_alpha, origin_alpha, axis_a = link["x_before"], link["t_before"], link["x_a"]
            axis_theta, origin_theta = link["z_after"], link["t_after"]
        else:
            axis_theta, origin_theta = link["z_before"], link["t_before"]
            axis_alpha, origin_alpha = link["x_after"], link["t_after"]
            axis_a = axis_alpha
        _cross_into(jac[..., i], axis_alpha, p - origin_alpha)
        jac[..., n + i] = axis_a
        if "y_beta" in link:  # Hayati: the d slot is beta, a rotation about y through o_{i-1}
            _cross_into(jac[..., 2 * n + i], link["y_beta"], p - origin_alpha)
        else:
            jac[..., 2 * n + i] = axis_theta
        _cross_into(jac[..., 3 * n + i], axis_theta, p - origin_theta)
    return _last(p), np.ascontiguousarray(np.moveaxis(jac, 0, -2))


def position_errors(robot, q, deviations) -> np.ndarray:
    """Position error of the SMR caused by ``deviations``, (III.15).

    ``K(X_N + X) − K(X_N)``: the SMR positions of the deviated arm minus those
    of the nominal arm.

    Returns
    -------
    errors : ndarray, shape (..., M, 3)
        [mm].
    """
    robot = load_robot(robot)
    return smr_positions(robot, q, deviations) - smr_positions(robot, q)


# ---------------------------------------------------------------------------
# One pose, one parameter set: the sequential filters' evaluation
# ---------------------------------------------------------------------------


class ScalarChain:
    """SMR position and identification Jacobian at one pose for one parameter set, in Python floats.

    The sequential filters (``ekf``, ``iekf``) linearise one pose at a time at
    a moving point.  On a batch of one pose the numpy path's cost is its call
    overhead (about a hundred ufunc calls on arrays of three numbers), so this
    class evaluates the same chain as :func:`propagate_frames` — the same elementary
    right-multiplications, in the same order — on Python floats, and the
    Jacobian columns of :func:`identification_jacobian` from the recorded axes.
    Results agree with the numpy path to rounding (``math.cos`` against
    ``numpy.cos``: a unit or two in the last place at most; ``tests/test_kinematics_fast_paths.py``).

    Parameters
    ----------
    robot : Robot
        Any DH chain except a Hayati joint in the standard convention (for
        which :attr:`supported` is false and callers use the batched path).
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        self.n = robot.n_joints
        self.modified = robot.convention == "modified"
        self.revolute = [t == "R" for t in robot.joint_types]
        self.hayati = [bool(h) for h in robot.hayati_mask]
        self.supported = self.modified or not any(self.hayati)
        self.fixed_d = [float(v) for v in robot.dh[:, 2]]
        self.base = [[float(robot.base[r, c]) for r in range(3)] for c in range(4)]  # columns x, y, z, t
        self.point = [float(v) for v in robot.tool_point]
        self.nominal = robot.nominal_parameters

    def position_and_jacobian(self, q, deviations):
        """Position (3,) [mm] and Jacobian (3, 4 n) at joints ``q (n,)`` and ``deviations (4 n,)``.

        Inputs must be checked (finite, right sizes); the Jacobian is
        ∂p/∂X of (III.7) at ``nominal + deviations`` (mm/rad, mm/mm).
        """
        n = self.n
        params = (self.nominal + deviations).tolist()
        q = q.tolist()
        cos, sin = math.cos, math.sin
        (x0, x1, x2), (y0, y1, y2), (z0, z1, z2), (t0, t1, t2) = self.base
        # Per link: (axis_alpha, origin_alpha, axis_a, axis_beta or None, axis_theta, origin_theta).
        axes = []
        append = axes.append
        hayati, revolute, fixed_d = self.hayati, self.revolute, self.fixed_d
        if self.modified:
            for i in range(n):
                alpha, a, d, theta = params[i], params[n + i], params[2 * n + i], params[3 * n + i]
                ca, sa = cos(alpha), sin(alpha)
                xb, tb = (x0, x1, x2), (t0, t1, t2)
                if hayati[i]:
                    angle, beta, d_i = theta + q[i], d, fixed_d[i]
                    ct, st = cos(angle), sin(angle)
                    # RotX(alpha) RotY(beta) TransX(a) RotZ(theta) TransZ(d)
                    y0, y1, y2, z0, z1, z2 = (ca * y0 + sa * z0, ca * y1 + sa * z1, ca * y2 + sa * z2,
                                              ca * z0 - sa * y0, ca * z1 - sa * y1, ca * z2 - sa * y2)
                    y_beta = (y0, y1, y2)
                    cb, sb = cos(beta), sin(beta)
                    x0, x1, x2, z0, z1, z2 = (cb * x0 - sb * z0, cb * x1 - sb * z1, cb * x2 - sb * z2,
                                              sb * x0 + cb * z0, sb * x1 + cb * z1, sb * x2 + cb * z2)
                    x_a = (x0, x1, x2)
                    t0, t1, t2 = t0 + a * x0, t1 + a * x1, t2 + a * x2
                else:
                    if revolute[i]:
                        angle, d_i = theta + q[i], d
                    else:
                        angle, d_i = theta, d + q[i]
                    ct, st = cos(angle), sin(angle)
                    # RotX(alpha) TransX(a) RotZ(theta) TransZ(d)
                    y_beta, x_a = None, xb
                    t0, t1, t2 = t0 + a * x0, t1 + a * x1, t2 + a * x2
                    y0, y1, y2, z0, z1, z2 = (ca * y0 + sa * z0, ca * y1 + sa * z1, ca * y2 + sa * z2,
                                              ca * z0 - sa * y0, ca * z1 - sa * y1, ca * z2 - sa * y2)
                x0, x1, x2, y0, y1, y2 = (ct * x0 + st * y0, ct * x1 + st * y1, ct * x2 + st * y2,
                                          ct * y0 - st * x0, ct * y1 - st * x1, ct * y2 - st * x2)
                t0, t1, t2 = t0 + d_i * z0, t1 + d_i * z1, t2 + d_i * z2
                append((xb, tb, x_a, y_beta, (z0, z1, z2), (t0, t1, t2)))
        else:
            for i in range(n):
                alpha, a, d, theta = params[i], params[n + i], params[2 * n + i], params[3 * n + i]
                ca, sa = cos(alpha), sin(alpha)
                if revolute[i]:
                    angle, d_i = theta + q[i], d
                else:
                    angle, d_i = theta, d + q[i]
                ct, st = cos(angle), sin(angle)
                # RotZ(theta) TransZ(d) TransX(a) RotX(alpha)
                zb, tb = (z0, z1, z2), (t0, t1, t2)
                t0, t1, t2 = t0 + d_i * z0, t1 + d_i * z1, t2 + d_i * z2
                x0, x1, x2, y0, y1, y2 = (ct * x0 + st * y0, ct * x1 + st * y1, ct * x2 + st * y2,
                                          ct * y0 - st * x0, ct * y1 - st * x1, ct * y2 - st * x2)
                t0, t1, t2 = t0 + a * x0, t1 + a * x1, t2 + a * x2
                y0, y1, y2, z0, z1, z2 = (ca * y0 + sa * z0, ca * y1 + sa * z1, ca * y2 + sa * z2,
                                          ca * z0 - sa * y0, ca * z1 - sa * y1, ca * z2 - sa * y2)
                x_after = (x0, x1, x2)
                append((x_after, (t0, t1, t2), x_after, None, zb, tb))
        u0, u1, u2 = self.point
        p0 = t0 + u0 * x0 + u1 * y0 + u2 * z0
        p1 = t1 + u0 * x1 + u1 * y1 + u2 * z1
        p2 = t2 + u0 * x2 + u1 * y2 + u2 * z2
        # The Jacobian row by row in one flat list: row r, column j at r * 4 n + j (one conversion).
        m = 4 * n
        r = [0.0] * (3 * m)
        for i, ((e0, e1, e2), oa, xa, yb, (g0, g1, g2), oz) in enumerate(axes):
            v0, v1, v2 = p0 - oa[0], p1 - oa[1], p2 - oa[2]
            r[i], r[m + i], r[2 * m + i] = e1 * v2 - e2 * v1, e2 * v0 - e0 * v2, e0 * v1 - e1 * v0
            j = n + i
            r[j], r[m + j], r[2 * m + j] = xa
            j += n
            if yb is not None:  # Hayati: the d slot is beta, a rotation about y' through o_{i-1}
                r[j], r[m + j], r[2 * m + j] = yb[1] * v2 - yb[2] * v1, yb[2] * v0 - yb[0] * v2, yb[0] * v1 - yb[1] * v0
            else:
                r[j], r[m + j], r[2 * m + j] = g0, g1, g2
            w0, w1, w2 = p0 - oz[0], p1 - oz[1], p2 - oz[2]
            j += n
            r[j], r[m + j], r[2 * m + j] = g1 * w2 - g2 * w1, g2 * w0 - g0 * w2, g0 * w1 - g1 * w0
        return np.array((p0, p1, p2)), np.fromiter(r, float, 3 * m).reshape(3, m)


def link_matrix_positions(robot: Robot, q_row: np.ndarray, params: np.ndarray) -> np.ndarray | None:
    """SMR positions (B, 3) [mm] of B full parameter sets ``params (B, 4 n)`` at one pose ``q_row (n,)``.

    For a few dozen sets at one pose (the UKF's sigma points) the element-wise
    path of :func:`propagate_frames` costs about twenty numpy calls per link on
    arrays of a few dozen numbers; here every link's 4x4 transform is built for
    all sets and links at once (one array of the sixteen entries) and the chain
    is n batched 4x4 products.  Agrees with :func:`smr_positions` to rounding.
    Returns None for a chain with a Hayati joint (callers use the element-wise path).
    """
    n = robot.n_joints
    hayati = robot.hayati
    if any(i + 1 in hayati for i in range(n)):  # robot.hayati_mask.any(), without building the mask
        return None
    params = np.asarray(params, dtype=float)
    b = params.shape[0]
    # Parameters first, (4 n, B), in the order alpha, theta, a, d: every slice below is
    # contiguous, which numpy's vectorised cos and sin need (on strided slices they take twice as
    # long; same values), and the 2 n angles take one cos and one sin call.
    by_parameter = params.T[_ANGLES_FIRST[n]]
    angles, a, d = by_parameter[:2 * n], by_parameter[2 * n:3 * n], by_parameter[3 * n:]
    q_column = np.asarray(q_row, dtype=float)[:, None]
    if all(t == "R" for t in robot.joint_types):
        angles[n:] += q_column  # theta + q, on this call's own copy
    else:
        revolute = _revolute(robot)[:, None]
        angles[n:] = np.where(revolute, angles[n:] + q_column, angles[n:])
        d = np.where(revolute, d, d + q_column)
    cosines, sines = np.cos(angles), np.sin(angles)
    ca, ct, sa, st = cosines[:n], cosines[n:], sines[:n], sines[n:]
    zero, one = np.zeros((n, b)), np.ones((n, b))
    if robot.convention == "modified":
        # RotX(alpha) TransX(a) RotZ(theta) TransZ(d)
        entries = (ct, -st, zero, a,
                   ca * st, ca * ct, -sa, -sa * d,
                   sa * st, sa * ct, ca, ca * d,
                   zero, zero, zero, one)
    else:
        # RotZ(theta) TransZ(d) TransX(a) RotX(alpha)
        entries = (ct, -st * ca, st * sa, a * ct,
                   st, ct * ca, -ct * sa, a * st,
                   zero, sa, ca, d,
                   zero, zero, zero, one)
    links = np.array(entries).transpose(1, 2, 0).reshape(n, b, 4, 4)  # (n, B, 4, 4): one copy, links contiguous
    # I @ L is L exactly (finite entries): an identity base, the usual case, costs no product.
    frame = links[0] if _is_identity(robot.base) else robot.base @ links[0]
    for i in range(1, n):
        frame = frame @ links[i]
    point = tool_point(robot)
    return frame[:, :3, :3] @ point + frame[:, :3, 3]


class _AnglesFirst(dict):
    """n -> row order (4 n,) of the parameter vector: alpha, theta, a, d (made once per n)."""

    def __missing__(self, n: int) -> np.ndarray:
        order = np.concatenate([np.arange(n), np.arange(3 * n, 4 * n), np.arange(n, 3 * n)])
        order.setflags(write=False)
        self[n] = order
        return order


_ANGLES_FIRST = _AnglesFirst()


def _is_identity(matrix: np.ndarray) -> bool:
    """True if ``matrix`` is exactly the 4x4 identity."""
    return matrix.tolist() == [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]


def _revolute(robot: Robot) -> np.ndarray:
    """Boolean (n,): which joints are revolute."""
    return np.array([t == "R" for t in robot.joint_types])


def positions_at_one_pose(robot: Robot, q_row: np.ndarray, deviations: np.ndarray) -> np.ndarray | None:
    """SMR positions (B, 3) [mm] of many parameter sets ``deviations (B, 4 n)`` at one pose ``q_row (n,)``.

    The bootstrap particle filter's kinematics: every particle at the pose of
    the current measurement.  The same element-wise operations as
    :func:`propagate_frames` followed by :func:`point_in_world`, in the same order
    and on the same values — so bit for bit the same positions — but written
    into a few per-thread ``(3, B)`` buffers reused from call to call, with
    the 4 n transcendental calls made at once on ``(n, B)`` arrays (for 10^4
    particles a fresh temporary is a 240 kB block that the allocator returns
    to the system and faults in again on every call).  Returns None for a
    chain with a Hayati joint (callers use :func:`propagate_frames`).
    """
    if np.any(robot.hayati_mask):
        return None
    n = robot.n_joints
    deviations = np.asarray(deviations, dtype=float)
    b = deviations.shape[0]
    work = _workspace(b, n)
    params = np.add(robot.nominal_parameters[:, None], deviations.T, out=work["params"])  # (4n, B), as in propagate_frames
    alpha, a, d, theta = (params[k * n:(k + 1) * n] for k in range(4))  # (n, B) each
    revolute = _revolute(robot)
    angle = work["angle"]
    np.add(theta, np.where(revolute, q_row, 0.0)[:, None], out=angle)  # theta_i + q_i (revolute)
    angle[~revolute] = theta[~revolute]  # prismatic: the table angle alone
    # All transcendental calls at once: cos and sin of every twist and joint angle, (n, B) each.
    ca, sa = np.cos(alpha, out=work["ca"]), np.sin(alpha, out=work["sa"])
    ct, st = np.cos(angle, out=work["ct"]), np.sin(angle, out=work["st"])
    frame = work["frame"]  # x, y, z, t columns, components first (3, B) each
    for k in range(4):
        frame[k] = robot.base[:3, k, None]
    d_links = [d[i] if robot.joint_types[i] == "R" else d[i] + q_row[i] for i in range(n)]
    x, y, z, t = _chain_into(robot.convention == "modified", frame, work["tmp"], a, d_links, ca, sa, ct, st)
    point = tool_point(robot)
    out = t + point[0] * x
    out += point[1] * y
    out += point[2] * z
    return np.ascontiguousarray(out.T)


def _translate_into(t, length, axis, tmp) -> None:
    """``t = t + length * axis`` in place (the operations of :func:`propagate_frames`); ``tmp`` is scratch."""
    np.multiply(length, axis, out=tmp)
    np.add(t, tmp, out=t)


def _rotate_into(u, v, cos, sin, t1, t2, t3) -> None:
    """``(u, v) = (cos u + sin v, cos v − sin u)`` in place, as :func:`_rot_z_cs`/:func:`_rot_x`; t1–t3 scratch."""
    np.multiply(cos, u, out=t1)
    np.multiply(sin, v, out=t2)
    np.multiply(cos, v, out=t3)
    np.multiply(sin, u, out=v)
    np.subtract(t3, v, out=v)
    np.add(t1, t2, out=u)


def _propagate_one_set(robot: Robot, q: np.ndarray, deviations: np.ndarray):
    """:func:`propagate_frames` (no record) for one parameter set at many poses, into reused buffers.

    The same element-wise operations on the same values in the same order —
    bit for bit the frames of the general path — with the temporaries in
    per-thread buffers instead of a fresh array per operation.  Returns the
    frame ``(x, y, z, t)``, each (3, M), freshly allocated (callers keep it).
    """
    n = robot.n_joints
    params = robot.nominal_parameters + deviations  # (4n,)
    m = q.shape[0]
    work = _workspace(m, n, kind="poses")
    frame = np.empty((4, 3, m))
    for k in range(4):
        frame[k] = robot.base[:3, k, None]
    a, d, ca, sa, ct, st = [], [], [], [], [], []
    for i in range(n):
        alpha_i, a_i = params[i : i + 1], params[n + i : n + i + 1]  # (1,), as alpha[..., i, None]
        d_i, theta_i = params[2 * n + i : 2 * n + i + 1], params[3 * n + i : 3 * n + i + 1]
        if robot.joint_types[i] == "R":
            angle = np.add(theta_i, q[:, i], out=work["angle"][i])
            ct.append(np.cos(angle, out=work["ct"][i]))
            st.append(np.sin(angle, out=work["st"][i]))
        else:
            ct.append(np.cos(theta_i))
            st.append(np.sin(theta_i))
            d_i = d_i + q[:, i]
        a.append(a_i)
        d.append(d_i)
        ca.append(np.cos(alpha_i))
        sa.append(np.sin(alpha_i))
    return _chain_into(robot.convention == "modified", frame, work["tmp"], a, d, ca, sa, ct, st)


def _chain_into(modified: bool, frame, tmp, a, d, ca, sa, ct, st):
    """Carry ``frame`` (4, 3, B) — x, y, z, t columns — through the links in place; returns its four columns.

    Per link i: lengths ``a[i]``, ``d[i]`` and the cosines and sines of the twist
    (``ca[i]``, ``sa[i]``) and of the joint angle (``ct[i]``, ``st[i]``), each a
    scalar-like (1,) or a (B,) array; ``tmp`` (3, 3, B) is scratch.  The
    operations and their order are those of :func:`propagate_frames`.
    """
    x, y, z, t = frame
    t1, t2, t3 = tmp
    for i in range(len(a)):
        if modified:
            # RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i)
            _translate_into(t, a[i], x, t1)
            _rotate_into(y, z, ca[i], sa[i], t1, t2, t3)
            _rotate_into(x, y, ct[i], st[i], t1, t2, t3)
            _translate_into(t, d[i], z, t1)
        else:
            # RotZ(theta_i) TransZ(d_i) TransX(a_i) RotX(alpha_i)
            _translate_into(t, d[i], z, t1)
            _rotate_into(x, y, ct[i], st[i], t1, t2, t3)
            _translate_into(t, a[i], x, t1)
            _rotate_into(y, z, ca[i], sa[i], t1, t2, t3)
    return x, y, z, t


#: From this many poses, one parameter set takes :func:`_propagate_one_set` (bit for bit the same).
ONE_SET_POSES = 64

_WORKSPACES = threading.local()


def _params_buffer(s: int, p: int) -> np.ndarray:
    """A per-thread (s, p) buffer for the full parameter sets :func:`smr_positions` hands the compiled kernel.

    Reused while the size stays the same (the particle filter: every step), so the
    kernel's input is not a fresh multi-megabyte block each call; the kernel only
    reads it.  Thread-local, so threads never share it.
    """
    buffer = getattr(_WORKSPACES, "params", None)
    if buffer is None or buffer.shape != (s, p):
        buffer = _WORKSPACES.params = np.empty((s, p))
    return buffer


def _workspace(b: int, n: int, *, kind: str = "sets") -> dict:
    """Per-thread scratch buffers of :func:`positions_at_one_pose` (``kind="sets"``: B sets of an
    n-joint arm) and of :func:`_propagate_one_set` (``kind="poses"``: B poses).

    Reused from call to call: the particle filter calls it once per
    measurement with the same sizes, and fresh multi-megabyte temporaries cost
    page faults on every call.  Thread-local, so threads never share them.
    """
    caches = getattr(_WORKSPACES, "buffers", None)
    if caches is None:
        caches = _WORKSPACES.buffers = {}
    cache = caches.get(kind)  # the two callers keep a workspace each
    if cache is None or cache["key"] != (b, n):
        cache = {"key": (b, n), "tmp": np.empty((3, 3, b)), "angle": np.empty((n, b)),
                 "ct": np.empty((n, b)), "st": np.empty((n, b))}
        if kind == "sets":
            cache.update(params=np.empty((4 * n, b)), ca=np.empty((n, b)), sa=np.empty((n, b)),
                         frame=np.empty((4, 3, b)))
        caches[kind] = cache
    return cache

