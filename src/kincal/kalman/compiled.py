"""Compiled (numba) Kalman measurement updates for m = 3: the EKF's and the UKF's.

The numpy functions of :mod:`kincal.kalman.linear` (``kf_update``, ``kf_gain``,
``kf_covariance``) and :mod:`kincal.kalman.ukf` (``sigma_points``, ``ukf_update``)
are the reference; they call these under the compiled kernel
(:func:`kincal.model.kinematics.use_kernel`) for a three-component measurement
and float64 arrays of matching shapes.  A numpy update of n = 24 parameters
costs 20–50 µs, mostly call overhead; one compiled call does the arithmetic
(``ekf`` 4.6 against 11.9 ms, ``ukf`` 6.9 against 21.5 ms, ``iekf`` 12.9
against 43.8 ms per 100-pose calibration, CPU time).

The formulas are the numpy modules': the 3×3 innovation covariance
symmetrised and inverted through its closed-form Cholesky factor (the
expressions of :func:`kincal.kalman.linear.symmetrise_and_invert3`), the Joseph
form evaluated with ``A = I − K H`` as a rank-3 correction (``A P = P − K (H P)``,
``(A P) Aᵀ = A P − ((A P) Hᵀ) Kᵀ``: the same matrix, other rounding), the new
covariance symmetrised.  Results agree with numpy to rounding
(``tests/test_kalman_kernels.py``).  A pivot that is not positive (or NaN), or
shapes that do not fit, are reported and the caller takes the numpy path, which
raises.  The helpers live in this one file so that numba's on-disk cache, keyed
on the file, never keeps a kernel compiled against an older helper; no ``fastmath``.
"""

from __future__ import annotations

import math

import numpy as np

try:  # optional dependency
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

AVAILABLE = numba is not None


# ---------------------------------------------------------------------------------------- shared


def _symmetrise_invert3(S):
    """Symmetrise the 3×3 ``S`` in place and invert it through its closed-form Cholesky factor.

    Returns ``(ok, s11, s21, s31, s22, s32, s33)``, the lower triangle of ``S⁻¹``;
    ok is False when a pivot is not positive (or NaN).  The operations of
    :func:`kincal.kalman.linear.symmetrise_and_invert3`.
    """
    a, b, c = S[0, 0], 0.5 * (S[0, 1] + S[1, 0]), 0.5 * (S[0, 2] + S[2, 0])
    e, f, i3 = S[1, 1], 0.5 * (S[1, 2] + S[2, 1]), S[2, 2]
    a, e, i3 = 0.5 * (a + a), 0.5 * (e + e), 0.5 * (i3 + i3)
    S[0, 0], S[0, 1], S[0, 2] = a, b, c
    S[1, 0], S[1, 1], S[1, 2] = b, e, f
    S[2, 0], S[2, 1], S[2, 2] = c, f, i3
    if not a > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    l11 = math.sqrt(a)
    l21, l31 = b / l11, c / l11
    d2 = e - l21 * l21
    if not d2 > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    l22 = math.sqrt(d2)
    l32 = (f - l21 * l31) / l22
    d3 = i3 - l31 * l31 - l32 * l32
    if not d3 > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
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
    return True, s11, s21, s31, s22, s32, s33


def _gain_and_mean(M, s11, s21, s31, s22, s32, s33, innovation, x, K, x_new):
    """``K = M S⁻¹ (n, 3)`` (M: ``P Hᵀ`` or ``P_xd``) and ``x_new = x + K ν``, S⁻¹ given by its lower triangle."""
    nu0, nu1, nu2 = innovation[0], innovation[1], innovation[2]
    for i in range(x.shape[0]):
        p0, p1, p2 = M[i, 0], M[i, 1], M[i, 2]
        k0 = p0 * s11 + p1 * s21 + p2 * s31
        k1 = p0 * s21 + p1 * s22 + p2 * s32
        k2 = p0 * s31 + p1 * s32 + p2 * s33
        K[i, 0], K[i, 1], K[i, 2] = k0, k1, k2
        x_new[i] = x[i] + (k0 * nu0 + k1 * nu1 + k2 * nu2)


def _times_Ht(A, H, out):
    """``out (n, 3) = A (n, n) Hᵀ``, H indexable as (3, n), each entry summed along A's row."""
    n = A.shape[0]
    for i in range(n):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        for j in range(n):
            t = A[i, j]
            a0 += t * H[0, j]
            a1 += t * H[1, j]
            a2 += t * H[2, j]
        out[i, 0], out[i, 1], out[i, 2] = a0, a1, a2


def _joseph(P, H, R, K, P_new):
    """``P_new = (I − K H) P (I − K H)ᵀ + K R Kᵀ`` as rank-3 corrections; H indexable as (3, n)."""
    n = P.shape[0]
    Kt = np.empty((3, n))
    for i in range(n):
        Kt[0, i], Kt[1, i], Kt[2, i] = K[i, 0], K[i, 1], K[i, 2]
    # G = H P (3, n), rows accumulated along P's rows
    G = np.zeros((3, n))
    for j in range(n):
        h0, h1, h2 = H[0, j], H[1, j], H[2, j]
        for k in range(n):
            p = P[j, k]
            G[0, k] += h0 * p
            G[1, k] += h1 * p
            G[2, k] += h2 * p
    # T = A P = P − K G into P_new
    for i in range(n):
        k0, k1, k2 = K[i, 0], K[i, 1], K[i, 2]
        for k in range(n):
            P_new[i, k] = P[i, k] - (k0 * G[0, k] + k1 * G[1, k] + k2 * G[2, k])
    # C = T Hᵀ (n, 3); KR = K R (n, 3)
    C = np.empty((n, 3))
    _times_Ht(P_new, H, C)
    KR = np.empty((n, 3))
    for i in range(n):
        for s in range(3):
            KR[i, s] = K[i, 0] * R[0, s] + K[i, 1] * R[1, s] + K[i, 2] * R[2, s]
    # T Aᵀ + K R Kᵀ = T − C Kᵀ + KR Kᵀ
    for i in range(n):
        c0, c1, c2 = C[i, 0], C[i, 1], C[i, 2]
        r0, r1, r2 = KR[i, 0], KR[i, 1], KR[i, 2]
        for k in range(n):
            P_new[i, k] = (P_new[i, k] - (c0 * Kt[0, k] + c1 * Kt[1, k] + c2 * Kt[2, k])) \
                + (r0 * Kt[0, k] + r1 * Kt[1, k] + r2 * Kt[2, k])


def _symmetrise(P_new):
    """``P_new = (P_new + P_newᵀ) / 2`` in place."""
    n = P_new.shape[0]
    for i in range(n):
        for k in range(i + 1, n):
            v = 0.5 * (P_new[i, k] + P_new[k, i])
            P_new[i, k] = v
            P_new[k, i] = v
        P_new[i, i] = 0.5 * (P_new[i, i] + P_new[i, i])


# ---------------------------------------------------------------------------------------- EKF


def gain(x, P, z, H, R, hx, x_new, innovation, S, S_inv, K, PHt):
    """:func:`kincal.kalman.linear.kf_gain` into the given outputs ``x_new (n,), innovation (3,), S, S_inv (3, 3),
    K, PHt (n, 3)``; False if the shapes do not fit (nothing written) or S is not positive definite."""
    n = x.shape[0]
    if not (P.shape[0] == n and P.shape[1] == n and H.shape[0] == 3 and H.shape[1] == n and z.shape[0] == 3
            and hx.shape[0] == 3 and R.shape[0] == 3 and R.shape[1] == 3):
        return False
    for r in range(3):
        innovation[r] = z[r] - hx[r]
    _times_Ht(P, H, PHt)
    for r in range(3):
        for s in range(3):
            acc = 0.0
            for i in range(n):
                acc += H[r, i] * PHt[i, s]
            S[r, s] = acc + R[r, s]
    ok, s11, s21, s31, s22, s32, s33 = _symmetrise_invert3(S)
    if not ok:
        return False
    S_inv[0, 0], S_inv[0, 1], S_inv[0, 2] = s11, s21, s31
    S_inv[1, 0], S_inv[1, 1], S_inv[1, 2] = s21, s22, s32
    S_inv[2, 0], S_inv[2, 1], S_inv[2, 2] = s31, s32, s33
    _gain_and_mean(PHt, s11, s21, s31, s22, s32, s33, innovation, x, K, x_new)
    return True


def covariance(P, H, R, K, PHt, innovation, S_inv, joseph, P_new):
    """The covariance update of :func:`kincal.kalman.linear.kf_covariance` into ``P_new (n, n)``: the Joseph
    or the short form, symmetrised.

    Returns (ok, nis); ok is False, with nothing written, when the shapes do not fit.
    """
    n = P_new.shape[0]
    if not (P.shape[0] == n and P.shape[1] == n and H.shape[0] == 3 and H.shape[1] == n and R.shape[0] == 3
            and R.shape[1] == 3 and K.shape[0] == n and K.shape[1] == 3 and PHt.shape[0] == n
            and PHt.shape[1] == 3 and innovation.shape[0] == 3 and S_inv.shape[0] == 3 and S_inv.shape[1] == 3):
        return False, 0.0
    if joseph:
        _joseph(P, H, R, K, P_new)
    else:
        PHtT = np.empty((3, n))
        for i in range(n):
            PHtT[0, i], PHtT[1, i], PHtT[2, i] = PHt[i, 0], PHt[i, 1], PHt[i, 2]
        for i in range(n):
            k0, k1, k2 = K[i, 0], K[i, 1], K[i, 2]
            for k in range(n):
                P_new[i, k] = P[i, k] - (k0 * PHtT[0, k] + k1 * PHtT[1, k] + k2 * PHtT[2, k])
    _symmetrise(P_new)
    # nis = (νᵀ S⁻¹) ν, the order of ``innovation @ S_inv @ innovation``
    total = 0.0
    for s in range(3):
        w = innovation[0] * S_inv[0, s] + innovation[1] * S_inv[1, s] + innovation[2] * S_inv[2, s]
        total += w * innovation[s]
    return True, total


# ---------------------------------------------------------------------------------------- UKF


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


def ukf_sigma_points(x, P, lam, points):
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


def ukf_update(x, P, z, points, predicted, R, wm, wc, joseph, x_new, P_new, innovation, S, K):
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
    ok, s11, s21, s31, s22, s32, s33 = _symmetrise_invert3(S)
    if not ok:
        return False, 0.0
    # (II.34) K = P_xd P_dd⁻¹; (II.37) x⁺ = x + K ν
    for r in range(3):
        innovation[r] = z[r] - d_hat[r]
    _gain_and_mean(P_xd, s11, s21, s31, s22, s32, s33, innovation, x, K, x_new)
    if joseph:
        Ht = np.empty((n, 3))  # H̃ᵀ = P⁻¹ P_xd
        if not _solve_spd(P, P_xd, Ht):
            return False, 0.0
        _joseph(P, Ht.T, R, K, P_new)  # H̃ = (P⁻¹ P_xd)ᵀ, (3, n)
    else:
        # (II.38) P − (K P_dd) Kᵀ
        for i in range(n):
            k0, k1, k2 = K[i, 0], K[i, 1], K[i, 2]
            q0 = k0 * S[0, 0] + k1 * S[1, 0] + k2 * S[2, 0]
            q1 = k0 * S[0, 1] + k1 * S[1, 1] + k2 * S[2, 1]
            q2 = k0 * S[0, 2] + k1 * S[1, 2] + k2 * S[2, 2]
            for k in range(n):
                P_new[i, k] = P[i, k] - (q0 * K[k, 0] + q1 * K[k, 1] + q2 * K[k, 2])
    _symmetrise(P_new)
    # nis = (νᵀ P_dd⁻¹) ν
    nu0, nu1, nu2 = innovation[0], innovation[1], innovation[2]
    w0 = nu0 * s11 + nu1 * s21 + nu2 * s31
    w1 = nu0 * s21 + nu1 * s22 + nu2 * s32
    w2 = nu0 * s31 + nu1 * s32 + nu2 * s33
    return True, (w0 * nu0 + w1 * nu1) + w2 * nu2


if AVAILABLE:
    _inline = numba.njit(cache=True, fastmath=False, inline="always")
    _symmetrise_invert3 = _inline(_symmetrise_invert3)
    _gain_and_mean = _inline(_gain_and_mean)
    _times_Ht = _inline(_times_Ht)
    _joseph = _inline(_joseph)
    _symmetrise = _inline(_symmetrise)
    _cholesky = _inline(_cholesky)
    _solve_spd = _inline(_solve_spd)
    _jit = numba.njit(cache=True, fastmath=False)
    gain = _jit(gain)
    covariance = _jit(covariance)
    ukf_sigma_points = _jit(ukf_sigma_points)
    ukf_update = _jit(ukf_update)
