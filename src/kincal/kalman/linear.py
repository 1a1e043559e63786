"""Linear and extended Kalman filter steps, (II.1)–(II.16).

The model is::

    x_{k+1} = F x_k + w_k,     w_k ~ N(0, Q)           (II.1), (II.3)
    z_k     = h(x_k) + v_k,    v_k ~ N(0, R)           (II.2), (II.4)

with ``h(x) = H x`` for the linear filter and ``H = ∂h/∂x`` at the prior mean for
the extended one (II.11).  :func:`kf_update` takes the predicted measurement
``h(x⁻)``, so it is the KF update (II.7)–(II.8) and the EKF update (II.10),
(II.14)–(II.16) in their correct forms (the prediction (II.5)–(II.6) is :func:`kf_predict`)::

    ν = z − h(x⁻)                       innovation ((II.16) prints H x⁻)
    S = H P⁻ Hᵀ + R                      innovation covariance
    K = P⁻ Hᵀ S⁻¹                        gain ((II.14) prints a transpose for S⁻¹)
    x⁺ = x⁻ + K ν
    P⁺ = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ   Joseph form of (I − K H) P⁻ ((II.15) prints (I − H K))

For m = 3 (a position) the 3x3 ``S⁻¹`` is formed once, in closed form, for the
gain and the NIS; the covariance is symmetrised after every step.  Under the
compiled kernel (:func:`kincal.model.kinematics.use_kernel`) an m = 3 update is
one compiled call (:mod:`kincal.kalman.compiled`, agreeing to rounding); this
numpy code is the reference.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from kincal.model.kinematics import active_kernel


_KERNEL: list = []  # the compiled kernels' module once imported (numba's import is deferred to the first use)


def compiled_kernels():
    """The compiled m = 3 update kernels (:mod:`kincal.kalman.compiled`) when the compiled kernel is in use, else None."""
    if active_kernel() != "numba":
        return None
    if not _KERNEL:
        from kincal.kalman import compiled as kernel

        _KERNEL.append(kernel if kernel.AVAILABLE else None)
    return _KERNEL[0]


class KalmanUpdate(NamedTuple):
    """One measurement update: posterior mean ``x`` (n,) and covariance ``P`` (n, n), ``innovation``
    ``z − h(x⁻)`` (m,), its covariance ``S`` (m, m), ``nis`` ``νᵀ S⁻¹ ν`` (χ²(m) for a consistent
    filter) and the gain ``K`` (n, m)."""

    x: np.ndarray
    P: np.ndarray
    innovation: np.ndarray
    S: np.ndarray
    nis: float
    K: np.ndarray


def symmetrise(P: np.ndarray) -> np.ndarray:
    """``(P + Pᵀ) / 2``: removes the rounding asymmetry of a covariance update."""
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def check_covariance(P, n: int, name: str, *, semidefinite: bool = False) -> np.ndarray:
    """Validate a covariance matrix and return it as a float array ``(n, n)``.

    Parameters
    ----------
    P : array_like, shape (n, n)
    n : int
        Expected size.
    name : str
        Used in error messages (``"R"``, ``"P0"``...).
    semidefinite : bool
        Accept positive semi-definite matrices (e.g. ``Q = 0``).

    Raises
    ------
    ValueError
        Wrong shape, non-finite, not symmetric (relative tolerance 1e-9) or
        not positive (semi-)definite.
    """
    P = np.asarray(P, dtype=float)
    if P.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError(f"{name} has non-finite entries")
    scale = max(np.abs(P).max(), np.finfo(float).tiny)
    if np.abs(P - P.T).max() > 1e-9 * scale:
        raise ValueError(f"{name} is not symmetric")
    if semidefinite:
        lowest = np.linalg.eigvalsh(P).min() if n else 0.0
        if lowest < -1e-12 * scale:
            raise ValueError(f"{name} is not positive semi-definite (smallest eigenvalue {lowest:.3g})")
    else:
        try:
            np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            lowest = np.linalg.eigvalsh(P).min()
            raise ValueError(f"{name} is not positive definite (smallest eigenvalue {lowest:.3g})") from None
    return P


def kf_predict(x, P, F=None, Q=None, u=None, B=None):
    """Time update (II.1), (II.5)–(II.6): ``x⁻ = F x + B u``, ``P⁻ = F P Fᵀ + Q``.

    Parameters
    ----------
    x : ndarray, shape (n,)
    P : ndarray, shape (n, n)
    F : ndarray, shape (n, n), optional
        State transition (identity — a random walk / static state — if omitted).
    Q : ndarray, shape (n, n), optional
        Process-noise covariance (zero if omitted).
    u : ndarray, shape (k,), optional
        Control input, with ``B (n, k)``.

    Returns
    -------
    x : ndarray, shape (n,)
    P : ndarray, shape (n, n)
    """
    x = np.asarray(x, dtype=float)
    P = np.asarray(P, dtype=float)
    if F is not None:
        x = F @ x
        P = F @ P @ F.T
    if u is not None:
        x = x + B @ u
    if Q is not None:
        P = P + Q
    return x, symmetrise(P)


def kf_update(x, P, z, H, R, hx=None, *, joseph: bool = True) -> KalmanUpdate:
    """Measurement update of the KF (II.7)–(II.8) and EKF (II.10), (II.14)–(II.16), in the corrected forms of
    the module docstring, for ``z = h(x) + v``, ``v ~ N(0, R)`` (II.2), (II.4).

    Parameters
    ----------
    x : ndarray, shape (n,)
        Prior mean ``x⁻``.
    P : ndarray, shape (n, n)
        Prior covariance ``P⁻``.
    z : ndarray, shape (m,)
        Measurement.
    H : ndarray, shape (m, n)
        Measurement matrix, or the Jacobian ``∂h/∂x`` at ``x⁻`` (II.11).
    R : ndarray, shape (m, m)
        Measurement-noise covariance (positive definite).
    hx : ndarray, shape (m,), optional
        Predicted measurement ``h(x⁻)``; ``H x⁻`` (linear filter) if omitted.
    joseph : bool
        Joseph-form covariance update (default, stays PSD under rounding and
        is valid for any gain); ``False`` uses the short form ``(I − K H) P⁻``
        of (III.12), then symmetrises.

    Returns
    -------
    KalmanUpdate
    """
    return kf_covariance(kf_gain(x, P, z, H, R, hx), P, H, R, joseph=joseph)


class KalmanGain(NamedTuple):
    """The first half of an update (:func:`kf_gain`): ``x = x⁻ + K ν`` (n,), ``innovation`` (m,), ``S`` and
    ``S_inv`` (m, m), ``K`` and ``PHt = P⁻ Hᵀ`` (n, m)."""

    x: np.ndarray
    innovation: np.ndarray
    S: np.ndarray
    S_inv: np.ndarray
    K: np.ndarray
    PHt: np.ndarray


def kf_gain(x, P, z, H, R, hx=None) -> KalmanGain:
    """Gain and posterior mean of :func:`kf_update` (same parameters), without the covariance update.

    An iterated filter needs only the means of its intermediate iterations;
    :func:`kf_covariance` completes the last one.
    """
    x, P, z, H = (np.asarray(a, dtype=float) for a in (x, P, z, H))
    hx = H @ x if hx is None else np.asarray(hx, dtype=float)  # default: the linear measurement H x
    kernel = compiled_kernels()
    if kernel is not None:
        R = np.asarray(R, dtype=float)
        if x.ndim == z.ndim == hx.ndim == 1 and P.ndim == H.ndim == R.ndim == 2:  # the kernel checks the sizes
            n = x.shape[0]
            out = KalmanGain(np.empty(n), np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty((n, 3)),
                             np.empty((n, 3)))
            if kernel.gain(x, P, z, H, R, hx, *out):
                return out
    innovation = z - hx
    PHt = P @ H.T
    S = H @ PHt + R  # symmetric positive definite whenever R is; S⁻¹ serves the gain and the NIS
    if S.shape == (3, 3):
        S, S_inv = symmetrise_and_invert3(S)
    else:
        S = 0.5 * (S + S.T)
        S_inv = np.linalg.inv(S)
    K = PHt @ S_inv
    return KalmanGain(x + K @ innovation, innovation, S, S_inv, K, PHt)


def kf_covariance(gain: KalmanGain, P, H, R, *, joseph: bool = True) -> KalmanUpdate:
    """Complete a :func:`kf_gain` into the :class:`KalmanUpdate` of :func:`kf_update`.

    Parameters
    ----------
    gain : KalmanGain
    P, H, R : ndarray
        The prior covariance, measurement matrix and noise covariance ``gain`` was computed with.
    joseph : bool
        Joseph form (default) or the short form ``(I − K H) P⁻``.
    """
    P = np.asarray(P, dtype=float)
    H = np.asarray(H, dtype=float)
    innovation = gain.innovation
    kernel = compiled_kernels()
    if kernel is not None:
        R = np.asarray(R, dtype=float)
        if P.ndim == H.ndim == R.ndim == 2:
            P_new = np.empty(P.shape)
            ok, nis = kernel.covariance(P, H, R, gain.K, gain.PHt, innovation, gain.S_inv, bool(joseph), P_new)
            if ok:
                return KalmanUpdate(gain.x, P_new, innovation, gain.S, nis, gain.K)
    K = gain.K
    if joseph:
        A = np.eye(P.shape[0]) - K @ H
        P_new = A @ P @ A.T
        P_new += K @ R @ K.T
    else:
        P_new = P - K @ gain.PHt.T
    return KalmanUpdate(gain.x, symmetrise(P_new), innovation, gain.S, float(innovation @ gain.S_inv @ innovation), K)


def symmetrise_and_invert3(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(S + Sᵀ) / 2`` (3, 3) and its inverse (3, 3) through its Cholesky factor (Python floats).

    ``S = L Lᵀ``, ``S⁻¹ = L⁻ᵀ L⁻¹``: LAPACK's ``potrf`` then ``potri`` written out,
    backward stable like them (the adjugate formula is not: on a converged
    filter's ill-conditioned S it made (III.12) return a negative variance).  A
    matrix that is not positive definite (or NaN) goes to :func:`numpy.linalg.inv`.
    """
    (a, b, c), (d, e, f), (g, h, i) = S.tolist()
    b = 0.5 * (b + d)
    c = 0.5 * (c + g)
    f = 0.5 * (f + h)
    a, e, i = 0.5 * (a + a), 0.5 * (e + e), 0.5 * (i + i)
    S_sym = np.array(((a, b, c), (b, e, f), (c, f, i)))
    if not a > 0.0:
        return S_sym, np.linalg.inv(S_sym)
    l11 = math.sqrt(a)
    l21, l31 = b / l11, c / l11
    d2 = e - l21 * l21
    if not d2 > 0.0:
        return S_sym, np.linalg.inv(S_sym)
    l22 = math.sqrt(d2)
    l32 = (f - l21 * l31) / l22
    d3 = i - l31 * l31 - l32 * l32
    if not d3 > 0.0:
        return S_sym, np.linalg.inv(S_sym)
    l33 = math.sqrt(d3)
    # M = L⁻¹ (lower triangular)
    m11, m22, m33 = 1.0 / l11, 1.0 / l22, 1.0 / l33
    m21 = -l21 * m11 * m22
    m32 = -l32 * m22 * m33
    m31 = -(l31 * m11 + l32 * m21) * m33
    # S⁻¹ = Mᵀ M
    s11 = m11 * m11 + m21 * m21 + m31 * m31
    s21 = m22 * m21 + m32 * m31
    s31 = m33 * m31
    s22 = m22 * m22 + m32 * m32
    s32 = m33 * m32
    s33 = m33 * m33
    return S_sym, np.array(((s11, s21, s31), (s21, s22, s32), (s31, s32, s33)))
