"""Optional compiled kernels (numba) for the two hot kinematic calls; numpy stays the reference.

:mod:`kincal.kinematics` uses these only when asked (environment variable
``KINCAL_KINEMATICS=numba`` or :func:`kincal.kinematics.use_kernel`), only
when numba imports, and only for the chains they cover: DH links, revolute or
prismatic joints, modified or standard convention, no Hayati joint.  Anything
else — and every call when numba is missing — takes the numpy path.

Each kernel is the scalar version of :func:`kincal.kinematics.propagate_frames`:
the frame's three axis columns and origin are carried through the links with
the same elementary right-multiplications in the same order, one pose and one
parameter set at a time.  The cosines and sines are computed beforehand,
vectorised, once per parameter set (α, θ offsets) and once per pose (joint
values), and combined by the addition formulas, so the compiled loop does
no transcendental call; the results agree with numpy's to rounding (a few
units in the last place; ``tests/test_kinematics_numba.py``).  They are not
bit-identical to numpy's (different ``cos``/``sin`` implementations), which
is why the numpy path stays the default: fixed seeds give identical outputs
on every machine whether or not numba is installed.

Units: mm and rad.
"""

from __future__ import annotations

import numpy as np

try:  # optional dependency
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

AVAILABLE = numba is not None

#: Below this many (set × pose) evaluations the serial kernel is used (threads cost more than they save).
PARALLEL_THRESHOLD = 20_000


def _link_step(modified, ca, sa, ct, st, a, dd, f):
    """One DH link applied to the frame f = [x(3), y(3), z(3), t(3)] in place (scalar code).

    ``ca, sa``: cosine and sine of alpha; ``ct, st``: of the joint angle; ``a``, ``dd``: lengths [mm].
    """
    if modified:
        # RotX(alpha) TransX(a) RotZ(theta) TransZ(d)
        for c in range(3):
            f[9 + c] = f[9 + c] + a * f[c]
        for c in range(3):
            y, z = f[3 + c], f[6 + c]
            f[3 + c] = ca * y + sa * z
            f[6 + c] = ca * z - sa * y
        for c in range(3):
            x, y = f[c], f[3 + c]
            f[c] = ct * x + st * y
            f[3 + c] = ct * y - st * x
        for c in range(3):
            f[9 + c] = f[9 + c] + dd * f[6 + c]
    else:
        # RotZ(theta) TransZ(d) TransX(a) RotX(alpha)
        for c in range(3):
            f[9 + c] = f[9 + c] + dd * f[6 + c]
        for c in range(3):
            x, y = f[c], f[3 + c]
            f[c] = ct * x + st * y
            f[3 + c] = ct * y - st * x
        for c in range(3):
            f[9 + c] = f[9 + c] + a * f[c]
        for c in range(3):
            y, z = f[3 + c], f[6 + c]
            f[3 + c] = ca * y + sa * z
            f[6 + c] = ca * z - sa * y


def _start_frame(base, f):
    for c in range(3):
        f[c] = base[c, 0]
        f[3 + c] = base[c, 1]
        f[6 + c] = base[c, 2]
        f[9 + c] = base[c, 3]


def _joint(trig, s, q, cq, sq, revolute, k, i):
    """cos, sin of the joint angle and the joint length d of link i, set s, pose k (addition formulas)."""
    ct0, st0, d0 = trig[s, 2, i], trig[s, 3, i], trig[s, 5, i]
    if revolute[i]:
        return ct0 * cq[k, i] - st0 * sq[k, i], st0 * cq[k, i] + ct0 * sq[k, i], d0
    return ct0, st0, d0 + q[k, i]


def _positions_one(trig, s, q, cq, sq, revolute, k, modified, base, point, out, f):
    n = revolute.shape[0]
    _start_frame(base, f)
    for i in range(n):
        ct, st, dd = _joint(trig, s, q, cq, sq, revolute, k, i)
        _link_step(modified, trig[s, 0, i], trig[s, 1, i], ct, st, trig[s, 4, i], dd, f)
    for c in range(3):
        out[s, k, c] = f[9 + c] + point[0] * f[c] + point[1] * f[3 + c] + point[2] * f[6 + c]


def _positions_serial(trig, q, cq, sq, revolute, modified, base, point, out):
    f = np.empty(12)
    for s in range(trig.shape[0]):
        for k in range(q.shape[0]):
            _positions_one(trig, s, q, cq, sq, revolute, k, modified, base, point, out, f)


#: (set, pose) evaluations per parallel block: the scratch frame is allocated once per block, not per pose.
BLOCK = 512


def _positions_parallel(trig, q, cq, sq, revolute, modified, base, point, out):
    n_sets, m = trig.shape[0], q.shape[0]
    total = n_sets * m
    for block in numba.prange((total + BLOCK - 1) // BLOCK):
        f = np.empty(12)
        for job in range(block * BLOCK, min(total, (block + 1) * BLOCK)):
            _positions_one(trig, job // m, q, cq, sq, revolute, job % m, modified, base, point, out, f)


def _pose_trig_parallel(q, revolute, cq, sq):
    """cos and sin of the revolute joint values (1 and 0 for prismatic joints), poses in parallel."""
    m, n = q.shape
    for block in numba.prange((m + BLOCK - 1) // BLOCK):
        for k in range(block * BLOCK, min(m, (block + 1) * BLOCK)):
            for i in range(n):
                if revolute[i]:
                    cq[k, i] = np.cos(q[k, i])
                    sq[k, i] = np.sin(q[k, i])
                else:
                    cq[k, i] = 1.0
                    sq[k, i] = 0.0


def _jacobian_one(trig, q, cq, sq, revolute, k, modified, base, point, pos, jac, f, axes):
    """Positions (3,) and Jacobian (3, 4n) of set 0 at pose k; ``axes`` (n, 12) scratch."""
    n = revolute.shape[0]
    _start_frame(base, f)
    for i in range(n):
        # Axis/origin pairs the four parameters of link i act about (see identification_jacobian).
        if modified:
            for c in range(3):
                axes[i, c] = f[c]  # x_{i-1}: alpha and a
                axes[i, 3 + c] = f[9 + c]  # o_{i-1}
        else:
            for c in range(3):
                axes[i, c] = f[6 + c]  # z_{i-1}: theta and d
                axes[i, 3 + c] = f[9 + c]
        ct, st, dd = _joint(trig, 0, q, cq, sq, revolute, k, i)
        _link_step(modified, trig[0, 0, i], trig[0, 1, i], ct, st, trig[0, 4, i], dd, f)
        if modified:
            for c in range(3):
                axes[i, 6 + c] = f[6 + c]  # z_i: theta and d
                axes[i, 9 + c] = f[9 + c]  # o_i
        else:
            for c in range(3):
                axes[i, 6 + c] = f[c]  # x_i: alpha and a
                axes[i, 9 + c] = f[9 + c]
    p = np.empty(3)
    for c in range(3):
        p[c] = f[9 + c] + point[0] * f[c] + point[1] * f[3 + c] + point[2] * f[6 + c]
        pos[k, c] = p[c]
    for i in range(n):
        u0, u1, u2 = axes[i, 0], axes[i, 1], axes[i, 2]
        r0, r1, r2 = p[0] - axes[i, 3], p[1] - axes[i, 4], p[2] - axes[i, 5]
        v0, v1, v2 = axes[i, 6], axes[i, 7], axes[i, 8]
        s0, s1, s2 = p[0] - axes[i, 9], p[1] - axes[i, 10], p[2] - axes[i, 11]
        if modified:
            ja, jl_a, jl_d, jt = (u0, u1, u2, r0, r1, r2), (u0, u1, u2), (v0, v1, v2), (v0, v1, v2, s0, s1, s2)
        else:
            jt, jl_d, jl_a, ja = (u0, u1, u2, r0, r1, r2), (u0, u1, u2), (v0, v1, v2), (v0, v1, v2, s0, s1, s2)
        # alpha column: axis × (p − origin); a: axis; d: axis; theta: axis × (p − origin)
        jac[k, 0, i] = ja[1] * ja[5] - ja[2] * ja[4]
        jac[k, 1, i] = ja[2] * ja[3] - ja[0] * ja[5]
        jac[k, 2, i] = ja[0] * ja[4] - ja[1] * ja[3]
        for c in range(3):
            jac[k, c, n + i] = jl_a[c]
            jac[k, c, 2 * n + i] = jl_d[c]
        jac[k, 0, 3 * n + i] = jt[1] * jt[5] - jt[2] * jt[4]
        jac[k, 1, 3 * n + i] = jt[2] * jt[3] - jt[0] * jt[5]
        jac[k, 2, 3 * n + i] = jt[0] * jt[4] - jt[1] * jt[3]


def _jacobian_serial(trig, q, cq, sq, revolute, modified, base, point, pos, jac):
    f = np.empty(12)
    axes = np.empty((revolute.shape[0], 12))
    for k in range(q.shape[0]):
        _jacobian_one(trig, q, cq, sq, revolute, k, modified, base, point, pos, jac, f, axes)


def _jacobian_parallel(trig, q, cq, sq, revolute, modified, base, point, pos, jac):
    m = q.shape[0]
    for block in numba.prange((m + BLOCK - 1) // BLOCK):
        f = np.empty(12)
        axes = np.empty((revolute.shape[0], 12))
        for k in range(block * BLOCK, min(m, (block + 1) * BLOCK)):
            _jacobian_one(trig, q, cq, sq, revolute, k, modified, base, point, pos, jac, f, axes)


if AVAILABLE:
    _jit = numba.njit(cache=True, fastmath=False)
    _link_step = _jit(_link_step)
    _start_frame = _jit(_start_frame)
    _joint = _jit(_joint)
    _positions_one = _jit(_positions_one)
    _jacobian_one = _jit(_jacobian_one)
    _positions_serial = _jit(_positions_serial)
    _jacobian_serial = _jit(_jacobian_serial)
    _positions_parallel = numba.njit(cache=True, fastmath=False, parallel=True)(_positions_parallel)
    _jacobian_parallel = numba.njit(cache=True, fastmath=False, parallel=True)(_jacobian_parallel)
    _pose_trig_parallel = numba.njit(cache=True, fastmath=False, parallel=True)(_pose_trig_parallel)


def supports(robot) -> bool:
    """Whether the kernels cover this chain (numba importable, no Hayati joint)."""
    return AVAILABLE and not np.any(robot.hayati_mask)


def _chain(robot):
    revolute = np.array([t == "R" for t in robot.joint_types])
    return revolute, robot.convention == "modified", np.ascontiguousarray(robot.base, dtype=float)


def _trig(params, q, revolute):
    """Per set (S, 6, n): cos α, sin α, cos θ, sin θ, a, d; per pose (M, n): cos q, sin q (1, 0 for prismatic).

    The transcendental functions are evaluated here, vectorised (numpy's SIMD
    cos/sin), once per set and once per pose; the kernels combine them with
    the addition formulas, so no (set, pose) pair calls cos or sin.
    """
    n = revolute.size
    params = np.asarray(params, dtype=float).reshape(-1, 4 * n)
    alpha, a, d, theta = (params[:, k * n:(k + 1) * n] for k in range(4))
    trig = np.ascontiguousarray(np.stack([np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta), a, d], axis=1))
    q = np.ascontiguousarray(q, dtype=float)
    if q.size >= PARALLEL_THRESHOLD:  # the per-pose cosines on every core (numpy's are one-threaded)
        cq, sq = np.empty_like(q), np.empty_like(q)
        _pose_trig_parallel(q, revolute, cq, sq)
        return trig, q, cq, sq
    qr = np.where(revolute, q, 0.0)
    return trig, q, np.ascontiguousarray(np.cos(qr)), np.ascontiguousarray(np.sin(qr))


def positions(robot, q, params, point) -> np.ndarray:
    """SMR positions (S, M, 3) [mm] for full DH parameter sets ``params (S, 4n)`` at joints ``q (M, n)``."""
    revolute, modified, base = _chain(robot)
    trig, q, cq, sq = _trig(params, q, revolute)
    out = np.empty((trig.shape[0], q.shape[0], 3))
    kernel = _positions_parallel if trig.shape[0] * q.shape[0] >= PARALLEL_THRESHOLD else _positions_serial
    kernel(trig, q, cq, sq, revolute, modified, base, np.ascontiguousarray(point, dtype=float), out)
    return out


def positions_and_jacobian(robot, q, params, point):
    """Positions (M, 3) [mm] and Jacobian (M, 3, 4n) of one full parameter set ``params (4n,)``."""
    revolute, modified, base = _chain(robot)
    trig, q, cq, sq = _trig(params, q, revolute)
    m = q.shape[0]
    pos = np.empty((m, 3))
    jac = np.empty((m, 3, 4 * revolute.size))
    kernel = _jacobian_parallel if m * revolute.size * 4 >= PARALLEL_THRESHOLD else _jacobian_serial
    kernel(trig, q, cq, sq, revolute, modified, base, np.ascontiguousarray(point, dtype=float), pos, jac)
    return pos, jac
