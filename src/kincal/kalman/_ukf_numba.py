"""Optional compiled (numba) sigma points and UKF measurement update; :mod:`kincal.kalman.ukf` stays the reference.

:func:`kincal.kalman.ukf.sigma_points` and :func:`~kincal.kalman.ukf.ukf_update`
call these when the compiled kinematics is selected (``KINCAL_KINEMATICS=numba``
or :func:`kincal.kinematics.use_kernel`), numba imports, the measurement has
three components and the arrays are float64 of matching shapes.  On the numpy
path a 24-parameter update costs about 50 µs, mostly the call overhead of two
dozen small numpy and LAPACK calls; here two compiled calls do the arithmetic.

The formulas are those of :mod:`kincal.kalman.ukf`:

* sigma points: the lower Cholesky factor of ``(L + λ) P`` (unblocked,
  column by column), ``x``, then ``x ±`` its columns;
* ``d̂ = W(m) · predicted``, ``P_dd = ((dd)ᵀ W(c)) dd + R`` symmetrised and
  inverted in closed form (the expressions of
  :func:`kincal.kalman.linear.symmetrise_and_invert3`),
  ``P_xd = ((dx)ᵀ W(c)) dd``, ``K = P_xd P_dd⁻¹``, ``x⁺ = x + K ν``,
  ``nis = (νᵀ P_dd⁻¹) ν``;
* the covariance in Joseph form with ``H̃ = (P⁻¹ P_xd)ᵀ`` (a Cholesky solve
  of ``P``), ``(I − K H̃) P (I − K H̃)ᵀ + K R Kᵀ``, applied as rank-3
  corrections as in :mod:`kincal.kalman._linear_numba` (the same matrix,
  other rounding), or (II.38) ``P − (K P_dd) Kᵀ``; then ``(P + Pᵀ) / 2``.

Results agree with the numpy path to rounding, not bit for bit
(``tests/test_ukf_numba.py``).  When a factor meets a pivot that is not
positive (or NaN) the kernels report it and the caller takes the numpy path,
which raises (or, for ``P_dd``, inverts with :func:`numpy.linalg.inv`) as it
always did.  No ``fastmath``: the reductions keep their order.
"""

from __future__ import annotations

import math

import numpy as np

try:  # optional dependency
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

AVAILABLE = numba is not None


def _cholesky(A, scale, root):
    """Lower factor of ``scale · A (n, n)`` into ``root``; False if a pivot is not positive (or NaN)."""
    n = A.shape[0]
    for j in range(n):
        for i in range(n):
            root[i, j] = 0.0
    for j in range(n):
        acc = scale * A[j, j]
        for k in range(j):
            acc -= root[j, k] * root[j, k]
        if not acc > 0.0:
            return False
        d = math.sqrt(acc)
        root[j, j] = d
        for i in range(j + 1, n):
            acc = scale * A[i, j]
            for k in range(j):
                acc -= root[i, k] * root[j, k]
            root[i, j] = acc / d
    return True


def sigma_points(x, P, lam, points):
    """:func:`kincal.kalman.ukf.sigma_points` into ``points (2L+1, L)``; False (points undefined) if
    the shapes do not fit or ``(L + λ) P`` is not positive definite."""
    n = x.shape[0]
    if not (P.shape[0] == n and P.shape[1] == n and points.shape[0] == 2 * n + 1 and points.shape[1] == n):
        return False
    root = np.empty((n, n))
    if not _cholesky(P, n + lam, root):
        return False
    for i in range(n):
        points[0, i] = x[i]
    for j in range(n):
        for i in range(n):
            r = root[i, j]
            points[1 + j, i] = x[i] + r
            points[1 + n + j, i] = x[i] - r
    return True


def _solve_spd(P, B, out):
    """``out (n, m) = P⁻¹ B`` through the lower Cholesky factor; False if P is not positive definite."""
    n, m = B.shape[0], B.shape[1]
    root = np.empty((n, n))
    if not _cholesky(P, 1.0, root):
        return False
    for c in range(m):
        for i in range(n):  # forward: root y = b
            acc = B[i, c]
            for k in range(i):
                acc -= root[i, k] * out[k, c]
            out[i, c] = acc / root[i, i]
        for i in range(n - 1, -1, -1):  # back: rootᵀ x = y
            acc = out[i, c]
            for k in range(i + 1, n):
                acc -= root[k, i] * out[k, c]
            out[i, c] = acc / root[i, i]
    return True


def update(x, P, z, points, predicted, R, wm, wc, joseph, x_new, P_new, innovation, S, K):
    """The whole of :func:`kincal.kalman.ukf.ukf_update` for m = 3 into the given outputs.

    Returns (ok, nis); ok is False when the shapes do not fit, ``P_dd`` or
    (Joseph form) ``P`` is not positive definite: the outputs are then undefined.
    """
    n = x.shape[0]
    N = points.shape[0]
    if not (P.shape[0] == n and P.shape[1] == n and points.shape[1] == n and predicted.shape[0] == N
            and predicted.shape[1] == 3 and z.shape[0] == 3 and R.shape[0] == 3 and R.shape[1] == 3
            and wm.shape[0] == N and wc.shape[0] == N):
        return False, 0.0
    # (II.33) d̂ = W(m) · predicted; dd = predicted − d̂
    d_hat = np.zeros(3)
    for j in range(N):
        w = wm[j]
        for r in range(3):
            d_hat[r] += w * predicted[j, r]
    dd = np.empty((N, 3))
    for j in range(N):
        for r in range(3):
            dd[j, r] = predicted[j, r] - d_hat[r]
    # (II.35) P_dd = (ddᵀ W(c)) dd + R
    for r in range(3):
        for s in range(3):
            acc = 0.0
            for j in range(N):
                acc += (dd[j, r] * wc[j]) * dd[j, s]
            S[r, s] = acc + R[r, s]
    # (II.36) P_xd = (dxᵀ W(c)) dd, dx = points − x
    P_xd = np.zeros((n, 3))
    for j in range(N):
        w = wc[j]
        d0, d1, d2 = dd[j, 0], dd[j, 1], dd[j, 2]
        for i in range(n):
            a = (points[j, i] - x[i]) * w
            P_xd[i, 0] += a * d0
            P_xd[i, 1] += a * d1
            P_xd[i, 2] += a * d2
    # symmetrise_and_invert3: the same operations on the same numbers
    a, b, c = S[0, 0], 0.5 * (S[0, 1] + S[1, 0]), 0.5 * (S[0, 2] + S[2, 0])
    e, f, i3 = S[1, 1], 0.5 * (S[1, 2] + S[2, 1]), S[2, 2]
    a, e, i3 = 0.5 * (a + a), 0.5 * (e + e), 0.5 * (i3 + i3)
    S[0, 0], S[0, 1], S[0, 2] = a, b, c
    S[1, 0], S[1, 1], S[1, 2] = b, e, f
    S[2, 0], S[2, 1], S[2, 2] = c, f, i3
    if not a > 0.0:
        return False, 0.0
    l11 = math.sqrt(a)
    l21, l31 = b / l11, c / l11
    d2 = e - l21 * l21
    if not d2 > 0.0:
        return False, 0.0
    l22 = math.sqrt(d2)
    l32 = (f - l21 * l31) / l22
    d3 = i3 - l31 * l31 - l32 * l32
    if not d3 > 0.0:
        return False, 0.0
    l33 = math.sqrt(d3)
    m11, m22, m33 = 1.0 / l11, 1.0 / l22, 1.0 / l33
    m21 = -l21 * m11 * m22
    m32 = -l32 * m22 * m33
    m31 = -(l31 * m11 + l32 * m21) * m33
    s11 = m11 * m11 + m21 * m21 + m31 * m31
    s21 = m22 * m21 + m32 * m31
    s31 = m33 * m31
    s22 = m22 * m22 + m32 * m32
    s32 = m33 * m32
    s33 = m33 * m33
    # (II.34) K = P_xd P_dd⁻¹; (II.37) x⁺ = x + K ν
    for r in range(3):
        innovation[r] = z[r] - d_hat[r]
    nu0, nu1, nu2 = innovation[0], innovation[1], innovation[2]
    for i in range(n):
        p0, p1, p2 = P_xd[i, 0], P_xd[i, 1], P_xd[i, 2]
        k0 = p0 * s11 + p1 * s21 + p2 * s31
        k1 = p0 * s21 + p1 * s22 + p2 * s32
        k2 = p0 * s31 + p1 * s32 + p2 * s33
        K[i, 0], K[i, 1], K[i, 2] = k0, k1, k2
        x_new[i] = x[i] + (k0 * nu0 + k1 * nu1 + k2 * nu2)
    if joseph:
        Ht = np.empty((n, 3))  # H̃ᵀ = P⁻¹ P_xd
        if not _solve_spd(P, P_xd, Ht):
            return False, 0.0
        # G = H̃ P (3, n)
        G = np.zeros((3, n))
        for j in range(n):
            h0, h1, h2 = Ht[j, 0], Ht[j, 1], Ht[j, 2]
            for k in range(n):
                p = P[j, k]
                G[0, k] += h0 * p
                G[1, k] += h1 * p
                G[2, k] += h2 * p
        # T = (I − K H̃) P = P − K G into P_new
        for i in range(n):
            k0, k1, k2 = K[i, 0], K[i, 1], K[i, 2]
            for k in range(n):
                P_new[i, k] = P[i, k] - (k0 * G[0, k] + k1 * G[1, k] + k2 * G[2, k])
        # T (I − K H̃)ᵀ + K R Kᵀ = T − (T H̃ᵀ) Kᵀ + (K R) Kᵀ
        C = np.empty((n, 3))
        KR = np.empty((n, 3))
        for i in range(n):
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
            for j in range(n):
                t = P_new[i, j]
                c0 += t * Ht[j, 0]
                c1 += t * Ht[j, 1]
                c2 += t * Ht[j, 2]
            C[i, 0], C[i, 1], C[i, 2] = c0, c1, c2
            for s in range(3):
                KR[i, s] = K[i, 0] * R[0, s] + K[i, 1] * R[1, s] + K[i, 2] * R[2, s]
        for i in range(n):
            c0, c1, c2 = C[i, 0], C[i, 1], C[i, 2]
            r0, r1, r2 = KR[i, 0], KR[i, 1], KR[i, 2]
            for k in range(n):
                P_new[i, k] = (P_new[i, k] - (c0 * K[k, 0] + c1 * K[k, 1] + c2 * K[k, 2])) \
                    + (r0 * K[k, 0] + r1 * K[k, 1] + r2 * K[k, 2])
    else:
        # (II.38) P − (K P_dd) Kᵀ
        for i in range(n):
            k0, k1, k2 = K[i, 0], K[i, 1], K[i, 2]
            q0 = k0 * S[0, 0] + k1 * S[1, 0] + k2 * S[2, 0]
            q1 = k0 * S[0, 1] + k1 * S[1, 1] + k2 * S[2, 1]
            q2 = k0 * S[0, 2] + k1 * S[1, 2] + k2 * S[2, 2]
            for k in range(n):
                P_new[i, k] = P[i, k] - (q0 * K[k, 0] + q1 * K[k, 1] + q2 * K[k, 2])
    for i in range(n):
        for k in range(i + 1, n):
            v = 0.5 * (P_new[i, k] + P_new[k, i])
            P_new[i, k] = v
            P_new[k, i] = v
        P_new[i, i] = 0.5 * (P_new[i, i] + P_new[i, i])
    # nis = (νᵀ P_dd⁻¹) ν
    w0 = nu0 * s11 + nu1 * s21 + nu2 * s31
    w1 = nu0 * s21 + nu1 * s22 + nu2 * s32
    w2 = nu0 * s31 + nu1 * s32 + nu2 * s33
    return True, (w0 * nu0 + w1 * nu1) + w2 * nu2


if AVAILABLE:
    _inline = numba.njit(cache=True, fastmath=False, inline="always")
    _cholesky = _inline(_cholesky)
    _solve_spd = _inline(_solve_spd)
    _jit = numba.njit(cache=True, fastmath=False)
    sigma_points = _jit(sigma_points)
    update = _jit(update)
