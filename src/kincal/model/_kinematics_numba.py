"""The compiled kinematics kernel (numba): SMR positions and the one-set identification Jacobian.

Covers DH chains of revolute and prismatic joints, modified or standard, without a Hayati joint
(anything else takes the numpy reference of :mod:`kincal.model.kinematics`).  The work is cut
into blocks of :data:`BLOCK` lanes, a lane one (parameter set, pose) evaluation, along the poses
of one set or along the sets at one pose; each block is computed structure-of-arrays, every step
a lane loop that LLVM vectorises:

1. gather the angles θ_i + q_i, lengths and twists of the lanes;
2. cos and sin by :func:`kincal.model._fast_trig.sincos` (within 1 ulp, vectorised; 2–3 times the
   C library's speed, ``environment.md``), or the C library for a block holding an angle beyond
   :data:`kincal.model._fast_trig.BOUND` or not finite (nan and inf propagate as in numpy);
3. positions: the links applied right to left to the tool point; the Jacobian: the frame
   carried left to right as in :func:`kincal.model.kinematics.propagate_frames`
   (:func:`_frame_chain`), then the columns of
   :func:`kincal.model.kinematics.identification_jacobian`, pose by pose.

The per-block helpers are inlined into the functions that allocate the scratch arrays, so LLVM
sees their constant trailing shape.  Results equal the reference to rounding
(``tests/test_kinematics_kernels.py``) and are identical run to run (no ``fastmath``, no
thread-order-dependent reduction).  :class:`PoseLinearisation` serves the sequential filters'
one-pose linearisation.  Units: mm and rad.
"""

from __future__ import annotations

import functools
import math
import os

import numpy as np

#: OpenMP's threads spin after each parallel call by default, taking the second core from the serial
#: numpy work between calls (environment.md): passive waiting unless the user chose a policy.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from kincal.model import _fast_trig  # noqa: E402

try:  # optional dependency
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

AVAILABLE = numba is not None

#: Lanes (set × pose evaluations) per block: the scratch arrays of a block stay in the L1/L2 cache.
BLOCK = 256

#: Below this many (set × pose) evaluations the serial kernels are used (threads cost more than they
#: save): measured on 2 cores, the parallel kernels win from 2 blocks of positions (512 lanes) and
#: from 4 blocks of the Jacobian (256 poses), the fork/join costing ~5–10 µs.
PARALLEL_THRESHOLD = 512

_BOUND = _fast_trig.BOUND
_sincos = _fast_trig.sincos

# Planes of a block's scratch array ``work (n, 8, BLOCK)``.
_ANG, _ALPHA, _CT, _CA, _ST, _SA, _A, _D = range(8)


def _sincos_scalar(x):
    """(cos x, sin x) of one value: the fast sincos in its range, else the C library."""
    if abs(x) <= _BOUND:
        return _sincos(x)
    return math.cos(x), math.sin(x)


def _gather(nominal, devs, q, revolute, s0, k0, ds, dk, count, work):
    """Fill the block's angles, twists and lengths; lane j is (set s0 + j·ds, pose k0 + j·dk).

    The parameters of set s are ``nominal + devs[s]`` (added here, as
    :func:`kincal.model.kinematics.propagate_frames` adds them: the same values).

    With ``ds == 0`` (lanes along the poses of one set) the twist cosines and
    sines are computed here once and broadcast; otherwise the twists are
    stored in plane ``_ALPHA`` for :func:`_trig_plane`.  Returns whether every angle
    to take the cosine of is finite and within the fast sincos' bound.
    """
    n = revolute.shape[0]
    ok = True
    for i in range(n):
        if ds == 0:
            ca, sa = _sincos_scalar(nominal[i] + devs[s0, i])
            a, d = nominal[n + i] + devs[s0, n + i], nominal[2 * n + i] + devs[s0, 2 * n + i]
            theta = nominal[3 * n + i] + devs[s0, 3 * n + i]
            ok &= abs(theta) <= _BOUND
            for j in range(count):
                work[i, _CA, j] = ca
                work[i, _SA, j] = sa
                work[i, _A, j] = a
            if revolute[i]:
                for j in range(count):
                    x = theta + q[k0 + j * dk, i]
                    work[i, _ANG, j] = x
                    ok &= abs(x) <= _BOUND
                    work[i, _D, j] = d
            else:
                for j in range(count):
                    work[i, _ANG, j] = theta
                    work[i, _D, j] = d + q[k0 + j * dk, i]
        else:
            qi = q[k0, i]
            for j in range(count):
                s = s0 + j * ds
                alpha = nominal[i] + devs[s, i]
                work[i, _ALPHA, j] = alpha
                ok &= abs(alpha) <= _BOUND
                work[i, _A, j] = nominal[n + i] + devs[s, n + i]
                if revolute[i]:
                    x = (nominal[3 * n + i] + devs[s, 3 * n + i]) + qi
                    work[i, _D, j] = nominal[2 * n + i] + devs[s, 2 * n + i]
                else:
                    x = nominal[3 * n + i] + devs[s, 3 * n + i]
                    work[i, _D, j] = (nominal[2 * n + i] + devs[s, 2 * n + i]) + qi
                work[i, _ANG, j] = x
                ok &= abs(x) <= _BOUND
    return ok


def _trig_plane(work, src, dst_c, dst_s, count, fast):
    """``work[dst_c], work[dst_s] = cos, sin of work[src]`` over the block's lanes."""
    n = work.shape[0]
    if fast:
        for i in range(n):
            for j in range(count):
                work[i, dst_c, j], work[i, dst_s, j] = _sincos(work[i, src, j])
    else:
        for i in range(n):
            for j in range(count):
                x = work[i, src, j]
                work[i, dst_c, j] = math.cos(x)
                work[i, dst_s, j] = math.sin(x)


def _point_chain(work, modified, point, count, p):
    """``p (3, BLOCK) = T_1 ⋯ T_n · point`` in the last link's base frame, links applied right to left."""
    n = work.shape[0]
    for j in range(count):
        p[0, j] = point[0]
        p[1, j] = point[1]
        p[2, j] = point[2]
    for i in range(n - 1, -1, -1):
        if modified:
            # RotX(alpha) TransX(a) RotZ(theta) TransZ(d) applied to p
            for j in range(count):
                ct, st, ca, sa = work[i, _CT, j], work[i, _ST, j], work[i, _CA, j], work[i, _SA, j]
                x, y, z = p[0, j], p[1, j], p[2, j] + work[i, _D, j]
                x, y = ct * x - st * y + work[i, _A, j], st * x + ct * y
                p[0, j] = x
                p[1, j] = ca * y - sa * z
                p[2, j] = sa * y + ca * z
        else:
            # RotZ(theta) TransZ(d) TransX(a) RotX(alpha) applied to p
            for j in range(count):
                ct, st, ca, sa = work[i, _CT, j], work[i, _ST, j], work[i, _CA, j], work[i, _SA, j]
                x, y, z = p[0, j] + work[i, _A, j], p[1, j], p[2, j]
                y, z = ca * y - sa * z, sa * y + ca * z + work[i, _D, j]
                p[0, j] = ct * x - st * y
                p[1, j] = st * x + ct * y
                p[2, j] = z


def _positions_block(nominal, devs, q, revolute, modified, base, point, out, s0, k0, ds, dk, count):
    """One block of lanes into ``out (S·M, 3)`` (row s·M + k)."""
    n = revolute.shape[0]
    work = np.empty((n, 8, BLOCK))
    p = np.empty((3, BLOCK))
    fast = _gather(nominal, devs, q, revolute, s0, k0, ds, dk, count, work)
    _trig_plane(work, _ANG, _CT, _ST, count, fast)
    if ds != 0:  # every lane has its own set: its twists too
        _trig_plane(work, _ALPHA, _CA, _SA, count, fast)
    _point_chain(work, modified, point, count, p)
    m = q.shape[0]
    row0, stride = s0 * m + k0, ds * m + dk
    for j in range(count):
        x, y, z = p[0, j], p[1, j], p[2, j]
        r = row0 + j * stride
        for c in range(3):
            out[r, c] = base[c, 3] + base[c, 0] * x + base[c, 1] * y + base[c, 2] * z


def _block_origin(b, lanes_are_sets, n_sets, m):
    """Block b's first lane (s0, k0), steps (ds, dk) and lane count."""
    if lanes_are_sets:  # blocks pose-major: pose k, sets [s0, s0 + BLOCK)
        per = (n_sets + BLOCK - 1) // BLOCK
        k0, s0 = b // per, (b % per) * BLOCK
        return s0, k0, 1, 0, min(BLOCK, n_sets - s0)
    per = (m + BLOCK - 1) // BLOCK
    s0, k0 = b // per, (b % per) * BLOCK
    return s0, k0, 0, 1, min(BLOCK, m - k0)


def _positions_serial(nominal, devs, q, revolute, modified, base, point, out, lanes_are_sets, n_blocks):
    for b in range(n_blocks):
        s0, k0, ds, dk, count = _block_origin(b, lanes_are_sets, devs.shape[0], q.shape[0])
        _positions_block(nominal, devs, q, revolute, modified, base, point, out, s0, k0, ds, dk, count)


def _positions_parallel(nominal, devs, q, revolute, modified, base, point, out, lanes_are_sets, n_blocks):
    for b in numba.prange(n_blocks):
        s0, k0, ds, dk, count = _block_origin(b, lanes_are_sets, devs.shape[0], q.shape[0])
        _positions_block(nominal, devs, q, revolute, modified, base, point, out, s0, k0, ds, dk, count)


def _turn(c, s, u0, u1, u2, v0, v1, v2):
    """Axes (u, v) of a frame right-multiplied by a rotation (cos c, sin s) about its third axis, as
    :func:`kincal.model.kinematics._turn`: ``c u + s v, c v − s u``, components written out."""
    return c * u0 + s * v0, c * u1 + s * v1, c * u2 + s * v2, c * v0 - s * u0, c * v1 - s * u1, c * v2 - s * u2


def _frame_chain(work, modified, base, count, fr):
    """Frames ``fr (n + 1, 12, BLOCK)``: fr[0] the base, fr[i + 1] the frame after link i, left to right.

    Rows 0–2, 3–5, 6–8, 9–11: the x, y, z axes and the origin t, in the world
    frame; the same elementary right-multiplications in the same order as
    :func:`kincal.model.kinematics.propagate_frames`.
    """
    n = work.shape[0]
    for c in range(12):
        v = base[c % 3, c // 3]
        for j in range(count):
            fr[0, c, j] = v
    for i in range(n):
        # The lanes are the poses of one set: twist and length a are the same in every lane.
        ca, sa, a = work[i, _CA, 0], work[i, _SA, 0], work[i, _A, 0]
        # One loop over the lanes per link, components written out: LLVM vectorises it.
        for j in range(count):
            ct, st, d = work[i, _CT, j], work[i, _ST, j], work[i, _D, j]
            x0, x1, x2 = fr[i, 0, j], fr[i, 1, j], fr[i, 2, j]
            y0, y1, y2 = fr[i, 3, j], fr[i, 4, j], fr[i, 5, j]
            z0, z1, z2 = fr[i, 6, j], fr[i, 7, j], fr[i, 8, j]
            t0, t1, t2 = fr[i, 9, j], fr[i, 10, j], fr[i, 11, j]
            if modified:
                # RotX(alpha) TransX(a) RotZ(theta) TransZ(d)
                t0, t1, t2 = t0 + a * x0, t1 + a * x1, t2 + a * x2
                y0, y1, y2, z0, z1, z2 = _turn(ca, sa, y0, y1, y2, z0, z1, z2)
                x0, x1, x2, y0, y1, y2 = _turn(ct, st, x0, x1, x2, y0, y1, y2)
                t0, t1, t2 = t0 + d * z0, t1 + d * z1, t2 + d * z2
            else:
                # RotZ(theta) TransZ(d) TransX(a) RotX(alpha)
                t0, t1, t2 = t0 + d * z0, t1 + d * z1, t2 + d * z2
                x0, x1, x2, y0, y1, y2 = _turn(ct, st, x0, x1, x2, y0, y1, y2)
                t0, t1, t2 = t0 + a * x0, t1 + a * x1, t2 + a * x2
                y0, y1, y2, z0, z1, z2 = _turn(ca, sa, y0, y1, y2, z0, z1, z2)
            fr[i + 1, 0, j], fr[i + 1, 1, j], fr[i + 1, 2, j] = x0, x1, x2
            fr[i + 1, 3, j], fr[i + 1, 4, j], fr[i + 1, 5, j] = y0, y1, y2
            fr[i + 1, 6, j], fr[i + 1, 7, j], fr[i + 1, 8, j] = z0, z1, z2
            fr[i + 1, 9, j], fr[i + 1, 10, j], fr[i + 1, 11, j] = t0, t1, t2


#: Poses per block of the Jacobian kernel (its output, 72 numbers a pose, is written pose by pose).
JACOBIAN_BLOCK = 32


def _jacobian_block(nominal, devs, q, revolute, modified, base, point, pos, jac, k0, count):
    """Positions and Jacobian of set 0 at poses [k0, k0 + count), count ≤ :data:`JACOBIAN_BLOCK`."""
    n = revolute.shape[0]
    work = np.empty((n, 8, JACOBIAN_BLOCK))
    fr = np.empty((n + 1, 12, JACOBIAN_BLOCK))
    p = np.empty((3, JACOBIAN_BLOCK))
    fast = _gather(nominal, devs, q, revolute, 0, k0, 0, 1, count, work)
    _trig_plane(work, _ANG, _CT, _ST, count, fast)
    _frame_chain(work, modified, base, count, fr)
    for c in range(3):
        for j in range(count):
            p[c, j] = fr[n, 9 + c, j] + point[0] * fr[n, c, j] + point[1] * fr[n, 3 + c, j] + point[2] * fr[n, 6 + c, j]
    # Axis u and origin o before link i (rows of fr[i]), axis v and origin after it (fr[i + 1]):
    # modified — alpha: x_{i-1} × (p − o_{i-1}), a: x_{i-1}, d: z_i, theta: z_i × (p − o_i);
    # standard — theta: z_{i-1} × (p − o_{i-1}), d: z_{i-1}, a: x_i, alpha: x_i × (p − o_i).
    u_row, v_row = (0, 6) if modified else (6, 0)
    first_rot, first_len = (0, n) if modified else (3 * n, 2 * n)
    second_rot, second_len = (3 * n, 2 * n) if modified else (0, n)
    for j in range(count):
        k = k0 + j
        p0, p1, p2 = p[0, j], p[1, j], p[2, j]
        pos[k, 0], pos[k, 1], pos[k, 2] = p0, p1, p2
        for i in range(n):
            u0, u1, u2 = fr[i, u_row, j], fr[i, u_row + 1, j], fr[i, u_row + 2, j]
            r0, r1, r2 = p0 - fr[i, 9, j], p1 - fr[i, 10, j], p2 - fr[i, 11, j]
            v0, v1, v2 = fr[i + 1, v_row, j], fr[i + 1, v_row + 1, j], fr[i + 1, v_row + 2, j]
            s0, s1, s2 = p0 - fr[i + 1, 9, j], p1 - fr[i + 1, 10, j], p2 - fr[i + 1, 11, j]
            jac[k, 0, first_rot + i] = u1 * r2 - u2 * r1
            jac[k, 1, first_rot + i] = u2 * r0 - u0 * r2
            jac[k, 2, first_rot + i] = u0 * r1 - u1 * r0
            jac[k, 0, first_len + i] = u0
            jac[k, 1, first_len + i] = u1
            jac[k, 2, first_len + i] = u2
            jac[k, 0, second_len + i] = v0
            jac[k, 1, second_len + i] = v1
            jac[k, 2, second_len + i] = v2
            jac[k, 0, second_rot + i] = v1 * s2 - v2 * s1
            jac[k, 1, second_rot + i] = v2 * s0 - v0 * s2
            jac[k, 2, second_rot + i] = v0 * s1 - v1 * s0


def _jacobian_serial(nominal, devs, q, revolute, modified, base, point, pos, jac):
    m, b_size = q.shape[0], JACOBIAN_BLOCK
    for b in range((m + b_size - 1) // b_size):
        _jacobian_block(nominal, devs, q, revolute, modified, base, point, pos, jac, b * b_size, min(b_size, m - b * b_size))


def _jacobian_parallel(nominal, devs, q, revolute, modified, base, point, pos, jac):
    m, b_size = q.shape[0], JACOBIAN_BLOCK
    for b in numba.prange((m + b_size - 1) // b_size):
        _jacobian_block(nominal, devs, q, revolute, modified, base, point, pos, jac, b * b_size, min(b_size, m - b * b_size))


if AVAILABLE:
    _inline = numba.njit(cache=True, fastmath=False, inline="always")
    _sincos_scalar = _inline(_sincos_scalar)
    _block_origin = _inline(_block_origin)
    # Inlined into the block functions, where the scratch arrays are allocated with a constant
    # trailing shape: LLVM then sees the lane loops' strides and vectorises them.
    _gather = _inline(_gather)
    _trig_plane = _inline(_trig_plane)
    _point_chain = _inline(_point_chain)
    _turn = _inline(_turn)
    _frame_chain = _inline(_frame_chain)
    _jit = numba.njit(cache=True, fastmath=False)
    _positions_block = _jit(_positions_block)
    _jacobian_block = _jit(_jacobian_block)
    _positions_serial = _jit(_positions_serial)
    _jacobian_serial = _jit(_jacobian_serial)
    _parallel = numba.njit(cache=True, fastmath=False, parallel=True)
    _positions_parallel = _parallel(_positions_parallel)
    _jacobian_parallel = _parallel(_jacobian_parallel)


@functools.lru_cache(maxsize=64)  # by identity: a Robot is frozen and its arrays are read-only
def supports(robot) -> bool:
    """Whether the kernels cover this chain (numba importable, no Hayati joint)."""
    return AVAILABLE and not np.any(robot.hayati_mask)


@functools.lru_cache(maxsize=64)  # as supports: made once per robot, not once per call
def _chain(robot):
    """``(revolute (n,), modified, base (4, 4), nominal (4 n,))`` of a chain, as the kernels take them."""
    revolute = np.array([t == "R" for t in robot.joint_types])
    return (revolute, robot.convention == "modified", np.ascontiguousarray(robot.base, dtype=float),
            np.ascontiguousarray(robot.nominal_parameters, dtype=float))


def positions(robot, q, deviations, point) -> np.ndarray:
    """SMR positions for DH parameter sets at many joint configurations.

    Parameters
    ----------
    robot : Robot
        A chain :func:`supports` covers.
    q : array_like, shape (M, n)
        Joint values [rad, mm].
    deviations : array_like, shape (S, 4 n) or (4 n,)
        DH deviations from ``robot.nominal_parameters``, order (III.8) [rad, mm]
        (added inside the kernel: no (S, 4 n) temporary).
    point : array_like, shape (3,)
        Tool point in the last DH frame [mm] (``robot.tool_point``).

    Returns
    -------
    positions : ndarray, shape (S, M, 3)
        World positions [mm].
    """
    revolute, modified, base, nominal = _chain(robot)
    q = np.ascontiguousarray(q, dtype=float)
    devs = np.ascontiguousarray(np.asarray(deviations, dtype=float).reshape(-1, 4 * revolute.size))
    n_sets, m = devs.shape[0], q.shape[0]
    out = np.empty((n_sets, m, 3))
    if n_sets == 0 or m == 0:
        return out
    lanes_are_sets = m < n_sets and m < BLOCK
    n_blocks = m * -(-n_sets // BLOCK) if lanes_are_sets else n_sets * -(-m // BLOCK)
    kernel = _positions_parallel if n_sets * m >= PARALLEL_THRESHOLD and n_blocks > 1 else _positions_serial
    kernel(nominal, devs, q, revolute, modified, base, np.ascontiguousarray(point, dtype=float),
           out.reshape(n_sets * m, 3), lanes_are_sets, n_blocks)
    return out


def positions_and_jacobian(robot, q, deviations, point):
    """Positions (M, 3) [mm] and identification Jacobian (M, 3, 4 n) [mm/rad, mm/mm], order (III.8),
    of one parameter set ``deviations (4 n,)`` at poses ``q (M, n)``; arguments as :func:`positions`."""
    revolute, modified, base, nominal = _chain(robot)
    q = np.ascontiguousarray(q, dtype=float)
    devs = np.ascontiguousarray(np.asarray(deviations, dtype=float).reshape(1, 4 * revolute.size))
    m = q.shape[0]
    pos = np.empty((m, 3))
    jac = np.empty((m, 3, 4 * revolute.size))
    kernel = _jacobian_parallel if m >= PARALLEL_THRESHOLD // 2 else _jacobian_serial
    kernel(nominal, devs, q, revolute, modified, base, np.ascontiguousarray(point, dtype=float), pos, jac)
    return pos, jac


def _pose_position_jacobian(x, q, nominal, columns, revolute, modified, base, point, pos, out):
    """Position ``pos (3,)`` and Jacobian columns ``out (3, len(columns))`` at one pose ``q (n,)`` for one set.

    The parameters are ``nominal (4 n,)`` with ``x[c]`` added at ``columns[c]``
    (the identified deviations); the work is :func:`_jacobian_block`'s on a
    block of one pose.
    """
    n = q.shape[0]
    devs = np.zeros((1, 4 * n))
    for c in range(columns.shape[0]):
        devs[0, columns[c]] = x[c]
    joints = np.empty((1, n))  # a copy: ``q`` may be a strided row (e.g. of a column-sliced table)
    for j in range(n):
        joints[0, j] = q[j]
    jac = np.empty((1, 3, 4 * n))
    _jacobian_block(nominal, devs, joints, revolute, modified, base, point, pos.reshape(1, 3), jac, 0, 1)
    for r in range(3):
        for c in range(columns.shape[0]):
            out[r, c] = jac[0, r, columns[c]]


if AVAILABLE:
    _pose_position_jacobian = _jit(_pose_position_jacobian)


class PoseLinearisation:
    """Position and Jacobian of the identified columns at one pose for one parameter set, compiled.

    The sequential filters' one call per update: the chain's arrays are made once here, so a
    call costs the dispatch and :func:`_jacobian_block` on one pose.

    Parameters
    ----------
    robot : Robot
        A chain :func:`supports` covers.
    columns : array_like of int, shape (p_identified,)
        Indices in the full parameter vector (III.8) of the identified entries.
    """

    def __init__(self, robot, columns):
        self.revolute, self.modified, self.base, self.nominal = _chain(robot)
        self.point = np.ascontiguousarray(robot.tool_point, dtype=float)
        self.columns = np.ascontiguousarray(columns, dtype=np.int64)
        self.n_joints = int(robot.n_joints)
        if self.columns.ndim != 1 or np.any((self.columns < 0) | (self.columns >= 4 * self.n_joints)):
            raise ValueError(f"columns must be indices of the {4 * self.n_joints} DH parameters, got {columns!r}")

    def __call__(self, q, x):
        """Position (3,) [mm] and Jacobian (3, p_identified) at joints ``q (n,)``, identified deviations ``x``.

        ``q`` and ``x`` must be float64 arrays of shapes (n,) and (p_identified,):
        unchecked (the compiled code does not check bounds), the caller's job.
        """
        pos = np.empty(3)
        jac = np.empty((3, self.columns.size))
        _pose_position_jacobian(x, q, self.nominal, self.columns, self.revolute, self.modified, self.base,
                                self.point, pos, jac)
        return pos, jac
