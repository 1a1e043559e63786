"""Batched forward kinematics (I.5)/(III.2) and the identification Jacobian (III.7).

Batch dimensions first, object dimensions last: joints ``q (M, n)`` (a single ``(n,)`` is a
batch of one), deviations ``(..., 4 n)`` in the order (III.8) with any leading batch (parameter
sets, particles, sigma points); results ``(..., M, 4, 4)`` frames, ``(..., M, 3)`` positions,
``(..., M, 3, 4 n)`` Jacobians.  Units: mm and rad.

Two kernels compute the same mathematics: the numpy reference, :func:`propagate_frames` (a frame
carried as its axis columns and origin, each link right-multiplying it element-wise over all
poses and parameter sets; the only loop is over the links), and the compiled numba kernel
(:mod:`kincal.model._kinematics_numba`, the default where numba imports) for SMR positions and
the one-set Jacobian, equal to rounding (``tests/test_kinematics_kernels.py``).  The kernel is
chosen once: ``KINCAL_KINEMATICS`` (``numba`` or ``numpy``) read at import, or a
``with use_kernel("numpy"):`` block (a context variable, per thread and task).  Chains the
kernel does not cover (a Hayati joint), frames and batched Jacobians take the reference.
"""

from __future__ import annotations

import contextvars
import importlib.util
import math
import os
import warnings
from contextlib import contextmanager

import numpy as np

from kincal.model.robot import Robot, require_robot

#: Kinematics kernels: the numpy reference and the compiled (numba) kernel.
KERNELS = ("numpy", "numba")


def _numba_importable() -> bool:
    """Whether numba is installed (found without importing it: importing kincal stays light)."""
    return importlib.util.find_spec("numba") is not None


def _kernel_from_environment() -> str:
    """``KINCAL_KINEMATICS`` if set, else the compiled kernel where numba imports (read once, at import)."""
    name = os.environ.get("KINCAL_KINEMATICS", "").strip().lower()
    if not name:
        return "numba" if _numba_importable() else "numpy"
    if name not in KERNELS:
        raise ValueError(f"environment variable KINCAL_KINEMATICS must be one of {', '.join(KERNELS)}, got {name!r}")
    if name == "numba" and not _numba_importable():
        warnings.warn("KINCAL_KINEMATICS=numba but numba is not installed; using numpy", RuntimeWarning, stacklevel=2)
        return "numpy"
    return name


_KERNEL = contextvars.ContextVar("kincal_kinematics_kernel", default=_kernel_from_environment())  # noqa: B039 - a str


def active_kernel() -> str:
    """Name of the kinematics kernel in use here (``"numpy"`` or ``"numba"``)."""
    return _KERNEL.get()


@contextmanager
def use_kernel(name: str):
    """Use the ``"numpy"`` reference or the ``"numba"`` kernel inside a ``with`` block (this thread
    or task only); ValueError for another name, RuntimeError for numba where it does not import."""
    if name not in KERNELS:
        raise ValueError(f"kernel must be one of {', '.join(KERNELS)}, got {name!r}")
    if name == "numba" and not _numba_importable():
        raise RuntimeError("use_kernel('numba'): numba is not installed")
    token = _KERNEL.set(name)
    try:
        yield
    finally:
        _KERNEL.reset(token)


def compiled_kernel(robot: Robot):
    """The compiled kernel module when it is in use and covers ``robot``, else None (the numpy reference)."""
    if _KERNEL.get() != "numba":
        return None
    # Imported on first use: it imports numba (seconds) and sets OMP_WAIT_POLICY, which a process
    # on the numpy reference (``import kincal``, the CLI's quick commands) should not pay for.
    from kincal.model import _kinematics_numba as kernel

    return kernel if kernel.supports(robot) else None


#: Largest number of (parameter set x pose) evaluations in one numpy pass of :func:`smr_positions`
#: (memory stays bounded: about 100 bytes per evaluation and array).
DEFAULT_CHUNK = 1 << 17


def check_joints(robot: Robot, q, *, name: str = "q") -> np.ndarray:
    """Joint values ``q (M, n)`` or ``(n,)`` [rad, mm] as a float array ``(M, n)``; ValueError on a
    wrong shape or joint count or a non-finite entry (naming the first bad pose and joint)."""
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
    """DH deviations as a float array ``(..., 4 n)``; ``None`` (the nominal robot) gives zeros ``(4 n,)``."""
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


def _checked(robot, q, deviations):
    """``(robot, q (M, n), deviations (..., 4 n))`` checked: the inputs of every public function."""
    robot = require_robot(robot)
    return robot, check_joints(robot, q), check_deviations(robot, deviations)


def _turn(u, v, angle):
    """Right-multiply a frame by a rotation of ``angle`` about its third axis, taking (u, v) in the
    right-handed order (RotX: (y, z); RotY: (z, x); RotZ: (x, y)): returns the new (u, v) columns."""
    c, s = np.cos(angle), np.sin(angle)
    return c * u + s * v, c * v - s * u


def _last(v):
    """Components-first (3, ..., M) to the public layout (..., M, 3), contiguous."""
    return np.ascontiguousarray(np.moveaxis(v, 0, -1))


def propagate_frames(robot: Robot, q: np.ndarray, deviations: np.ndarray, *, record: bool = False):
    """Carry the base frame through the chain, link by link.

    Vectors are stored components first, ``(3, ..., M)``, so that every element-wise operation
    runs over the long pose axis; the public functions convert to ``(..., M, 3)`` at the end.

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (M, n)
        Checked joint values.
    deviations : ndarray, shape (..., 4 n)
        Checked DH deviations.
    record : bool
        If true, also return what the Jacobian needs at every link.

    Returns
    -------
    frame : tuple of 4 ndarrays, each shape (3, ..., M)
        Axis columns ``x, y, z`` and origin ``t`` of the last DH frame,
        expressed in the world frame (robot.base applied).
    links : list of dict, only if ``record``
        Per joint, (3, ..., M) each: the axes and origins the link's four parameters act about
        (modified ``x_before``, ``t_before``, ``x_a``, ``z_after``, ``t_after``; standard
        ``z_before``, ``t_before``, ``x_after``, ``t_after``; Hayati also ``y_beta``) and
        ``frame_after``, the ``(x, y, z, t)`` columns of frame i.
    """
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
            y, z = _turn(y, z, alpha_i)
            y_mid = y
            z, x = _turn(z, x, beta_i)
            x_a = x
            t = t + a_i * x
            x, y = _turn(x, y, theta_i)
            t = t + d_i * z
            if record:
                links.append(dict(x_before=x_before, t_before=t_before, x_a=x_a, y_beta=y_mid,
                                  z_after=z, t_after=t, frame_after=(x, y, z, t)))
        elif modified:
            # RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i)
            x_before, t_before = x, t
            t = t + a_i * x
            y, z = _turn(y, z, alpha_i)
            x, y = _turn(x, y, theta_i)
            t = t + d_i * z
            if record:
                links.append(dict(x_before=x_before, t_before=t_before, x_a=x_before, z_after=z, t_after=t,
                                  frame_after=(x, y, z, t)))
        else:
            # RotZ(theta_i) TransZ(d_i) TransX(a_i) RotX(alpha_i)
            z_before, t_before = z, t
            t = t + d_i * z
            x, y = _turn(x, y, theta_i)
            t = t + a_i * x
            y, z = _turn(y, z, alpha_i)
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


def forward_kinematics(robot, q, deviations=None, *, frame: str = "flange") -> np.ndarray:
    """Homogeneous transforms of the end effector, (I.5)/(III.2): the forward geometric model (I.5)–(I.10).

    Parameters
    ----------
    robot : Robot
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
        Transforms from the world frame (``robot.base`` applied) to the requested frame [mm].
    """
    robot, q, x_dev = _checked(robot, q, deviations)
    out = _to_matrix(*propagate_frames(robot, q, x_dev))
    if frame == "flange":
        if not np.array_equal(robot.flange, np.eye(4)):
            out = out @ robot.flange
    elif frame != "last":
        raise ValueError(f"frame must be 'flange' or 'last', got {frame!r}")
    return out


def joint_frames(robot, q, deviations=None) -> np.ndarray:
    """Every frame of the chain ``world_T_frames (..., M, n + 1, 4, 4)`` [mm]: ``[..., k, :, :]`` from
    the world frame to DH frame k (0: ``robot.base``); arguments as :func:`forward_kinematics`."""
    robot, q, x_dev = _checked(robot, q, deviations)
    _, links = propagate_frames(robot, q, x_dev, record=True)
    frames = [_to_matrix(*link["frame_after"]) for link in links]
    base = np.broadcast_to(robot.base, frames[0].shape)
    return np.stack([base] + frames, axis=-3)


def joint_axes(robot, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`joint_frames` ``(M, n + 1, 4, 4)`` and each joint's axis direction and a point on it ``(M, n, 3)``
    [mm]: joint i moves about (or along) the z axis of DH frame i (modified) or i - 1 (standard)."""
    frames = joint_frames(robot, q)
    n = robot.n_joints
    axis_frames = frames[:, np.arange(1, n + 1) if robot.convention == "modified" else np.arange(n)]
    return frames, axis_frames[..., :3, 2], axis_frames[..., :3, 3]


def smr_positions(robot, q, deviations=None, *, chunk: int = DEFAULT_CHUNK) -> np.ndarray:
    """Positions of the SMR (tool point) in the world frame, (III.23).

    Parameters
    ----------
    robot : Robot
        The arm; its ``smr`` offset (``Ae``) and ``flange`` and ``base`` frames apply.
    q, deviations : array_like
        As for :func:`forward_kinematics`; the leading dimensions of ``deviations`` are batches of
        parameter sets (e.g. particles).
    chunk : int
        Largest number of (parameter set x pose) evaluations per pass of the numpy reference.

    Returns
    -------
    positions : ndarray, shape (..., M, 3)
        SMR positions [mm].
    """
    robot, q, x_dev = _checked(robot, q, deviations)
    point = robot.tool_point
    batch = x_dev.shape[:-1]
    n_sets = math.prod(batch)
    compiled = compiled_kernel(robot)
    if compiled is not None:
        return compiled.positions(robot, q, x_dev.reshape(n_sets, robot.n_parameters), point).reshape(
            batch + (q.shape[0], 3))
    per_chunk = max(1, chunk // max(q.shape[0], 1))
    if n_sets <= per_chunk:
        return point_in_world(propagate_frames(robot, q, x_dev), point)
    flat = x_dev.reshape(n_sets, robot.n_parameters)
    out = np.empty((n_sets, q.shape[0], 3))
    for start in range(0, n_sets, per_chunk):
        out[start:start + per_chunk] = point_in_world(propagate_frames(robot, q, flat[start:start + per_chunk]), point)
    return out.reshape(batch + (q.shape[0], 3))


def identification_jacobian(robot, q, deviations=None) -> np.ndarray:
    """Analytic identification Jacobian of the SMR position, (III.4)–(III.7).

    Derivative of the SMR position (world frame) with respect to the 4 n DH parameters at
    ``nominal + deviations``: a DH angle turns the SMR about a frame axis, a length translates
    it along one.  For the modified convention, link i contributes

    * ``dp/dalpha_{i-1} = x_{i-1} × (p − o_{i-1})``,  ``dp/da_{i-1} = x_{i-1}``,
    * ``dp/dtheta_i = z_i × (p − o_i)``,  ``dp/dd_i = z_i``,

    and for the standard convention

    * ``dp/dtheta_i = z_{i-1} × (p − o_{i-1})``,  ``dp/dd_i = z_{i-1}``,
    * ``dp/dalpha_i = x_i × (p − o_i)``,  ``dp/da_i = x_i``.

    At a Hayati joint (``robot.hayati``) the d column is
    ``dp/dbeta_{i-1} = y' × (p − o_{i-1})``, y' the y axis after RotX(alpha_{i-1}),
    and the a column is the x axis after RotY(beta_{i-1}).

    These are the first-order terms E_1 of the expansion (III.5); the top three rows of the last
    column of M_P (III.6) for the four families give them, J = [J11 J12 J13 J14] of (III.7).

    Parameters
    ----------
    robot : Robot
    q, deviations : array_like
        As for :func:`forward_kinematics`: the joints, and the point at which to linearise.

    Returns
    -------
    jacobian : ndarray, shape (..., M, 3, 4 n)
        ``jacobian[..., k, :, j]`` is ∂p_k/∂X_j [mm/rad, mm/mm].
    """
    robot, q, x_dev = _checked(robot, q, deviations)
    return positions_and_jacobian(robot, q, x_dev)[1]


def positions_and_jacobian(robot: Robot, q: np.ndarray, x_dev: np.ndarray):
    """SMR positions (..., M, 3) and identification Jacobian (..., M, 3, 4 n) in one pass.

    ``q`` and ``x_dev`` must already be checked; see :func:`identification_jacobian`.
    """
    compiled = compiled_kernel(robot) if x_dev.ndim == 1 else None
    if compiled is not None:
        return compiled.positions_and_jacobian(robot, q, x_dev, robot.tool_point)
    frame, links = propagate_frames(robot, q, x_dev, record=True)
    x, y, z, t = frame
    point = robot.tool_point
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
    """Position error ``K(X_N + X) − K(X_N)`` (..., M, 3) [mm] of the SMR caused by ``deviations`` (III.15)."""
    robot = require_robot(robot)
    return smr_positions(robot, q, deviations) - smr_positions(robot, q)
