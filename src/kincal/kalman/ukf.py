"""The unscented transform and the UKF measurement update, (II.24)–(II.38).

Sigma points ((II.24)–(II.26), redrawn after the prediction in (II.30)–(II.31))::

    χ_0 = x̂,   χ_j = x̂ + (√((L + λ) P))_j,   χ_{L+j} = x̂ − (√((L + λ) P))_j,   j = 1 … L

2L + 1 points (the memoir's "2 (L + 1)" and the ``+`` of (II.26) are misprints),
``(√A)_j`` the j-th column of the lower Cholesky factor.  Weights::

    λ = α² (L + κ) − L,   W0(m) = λ / (L + λ),   W0(c) = W0(m) + 1 − α² + β,   Wj = 1 / (2 (L + λ))

Defaults ``α = 1, β = 2, κ = 0`` (λ = 0): every covariance weight positive, so
``P_dd`` stays positive definite, and the points at ``±√L σ``, over which the
calibration model is nearly linear.  The memoir's ``κ = 3 − L`` (:func:`memoir_kappa`)
gives a negative W0(m) for L > 3; small α (1e-3) gives huge weights of both
signs and is not recommended in double precision for L = 24.

The update (II.32)–(II.38) has the gain ``K = P_xd P_dd⁻¹`` (II.34).  (II.38),
``P⁺ = P⁻ − K P_dd Kᵀ``, is a difference of PSD matrices and can lose
definiteness through rounding; ``joseph=True`` (default) uses the Joseph form with
the statistical linearisation ``H̃ = P_xdᵀ P⁻⁻¹``,
``P⁺ = (I − K H̃) P⁻ (I − K H̃)ᵀ + K R Kᵀ``, PSD by construction, equal to (II.38)
for a linear ``h``.  Under the compiled kernel the m = 3 arithmetic is one
compiled call (:mod:`kincal.kalman.compiled`); this numpy code is the reference.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from kincal.kalman.linear import KalmanUpdate, compiled_kernels, symmetrise, symmetrise_and_invert3


class UnscentedWeights(NamedTuple):
    """Sigma-point weights W(m) ``mean`` and W(c) ``covariance`` (2L+1,), λ ``lam`` and the α, β, κ used."""

    mean: np.ndarray
    covariance: np.ndarray
    lam: float
    alpha: float
    beta: float
    kappa: float


def memoir_kappa(L: int) -> float:
    """κ = 3 − L, the memoir's suggestion for parameter estimation (after (II.26))."""
    return 3.0 - L


def unscented_weights(L: int, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0) -> UnscentedWeights:
    """Weights of the scaled unscented transform (after (II.26)).

    Parameters
    ----------
    L : int
        State dimension.
    alpha, beta, kappa : float
        Spread (0 < α ≤ 1), prior knowledge of the distribution (2: Gaussian), secondary scaling.

    Raises
    ------
    ValueError
        If ``L + λ ≤ 0`` (the points would be undefined) or α ≤ 0.
    """
    if L < 1:
        raise ValueError(f"state dimension must be at least 1, got {L}")
    if not alpha > 0:
        raise ValueError(f"alpha must be positive, got {alpha}")
    lam = alpha**2 * (L + kappa) - L
    if not L + lam > 0:
        raise ValueError(f"L + lambda must be positive (L={L}, alpha={alpha}, kappa={kappa} give {L + lam:.3g})")
    wm = np.full(2 * L + 1, 1.0 / (2.0 * (L + lam)))
    wc = wm.copy()
    wm[0] = lam / (L + lam)
    wc[0] = lam / (L + lam) + 1.0 - alpha**2 + beta
    return UnscentedWeights(wm, wc, float(lam), float(alpha), float(beta), float(kappa))


def sigma_points(x, P, lam: float) -> np.ndarray:
    """Sigma points (II.24)–(II.26) / (II.30)–(II.31).

    Parameters
    ----------
    x : ndarray, shape (L,)
        Mean.
    P : ndarray, shape (L, L)
        Covariance (positive definite).
    lam : float
        λ of :func:`unscented_weights`.

    Returns
    -------
    points : ndarray, shape (2L+1, L)
        ``x``, then ``x + columns of chol((L+λ) P)``, then ``x − columns``.

    Raises
    ------
    ValueError
        If ``P`` is not positive definite.
    """
    x = np.asarray(x, dtype=float)
    L = x.size
    kernel = compiled_kernels()
    if kernel is not None and x.ndim == 1:
        P = np.asarray(P, dtype=float)
        if P.ndim == 2:
            points = np.empty((2 * L + 1, L))
            if kernel.ukf_sigma_points(x, P, float(lam), points):
                return points
            # else the shapes do not fit or (L + λ) P is not positive definite: the numpy path says
    try:
        root = np.linalg.cholesky((L + lam) * P)
    except np.linalg.LinAlgError:
        raise ValueError("sigma points: covariance is not positive definite") from None
    # Column-major: the products that take the points depend on the layout at the rounding level.
    points = np.empty((2 * L + 1, L), order="F")
    points[0] = x
    np.add(x, root.T, out=points[1 : L + 1])
    np.subtract(x, root.T, out=points[L + 1 :])
    return points


def unscented_moments(images, weights: UnscentedWeights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean (m,), covariance (m, m) and deviations (2L+1, m) of the sigma points' images (2L+1, m):
    the unscented transform, (II.33) and (II.35) without R."""
    mean = weights.mean @ images
    deviations = images - mean
    return mean, (deviations.T * weights.covariance) @ deviations, deviations


def ukf_update(x, P, z, points, predicted, R, weights: UnscentedWeights, *, joseph: bool = True) -> KalmanUpdate:
    """UKF measurement update (II.32)–(II.38).

    Parameters
    ----------
    x : ndarray, shape (L,)
        Prior mean (the sigma points' centre).
    P : ndarray, shape (L, L)
        Prior covariance the points were drawn from.
    z : ndarray, shape (m,)
        Measurement.
    points : ndarray, shape (2L+1, L)
        Sigma points from :func:`sigma_points`.
    predicted : ndarray, shape (2L+1, m)
        ``h`` at every sigma point, (II.32).
    R : ndarray, shape (m, m)
        Measurement-noise covariance.
    weights : UnscentedWeights
    joseph : bool
        Joseph-form covariance update (see module notes) or (II.38).

    Returns
    -------
    KalmanUpdate
        ``K`` is the gain (II.34), ``S`` is ``P_dd`` (II.35).
    """
    wm, wc = weights.mean, weights.covariance
    kernel = compiled_kernels()
    if kernel is not None:
        arrays = [np.asarray(a, dtype=float) for a in (x, P, z, points, predicted, R, wm, wc)]
        if [a.ndim for a in arrays] == [1, 2, 1, 2, 2, 2, 1, 1]:
            n = arrays[0].shape[0]
            x_new, P_new, innovation, S, K = np.empty(n), np.empty((n, n)), np.empty(3), np.empty((3, 3)), np.empty((n, 3))
            ok, nis = kernel.ukf_update(*arrays, bool(joseph), x_new, P_new, innovation, S, K)
            if ok:  # else the shapes do not fit or a factor failed: the numpy path below says
                return KalmanUpdate(x_new, P_new, innovation, S, nis, K)
    d_hat, P_dd, dd = unscented_moments(predicted, weights)  # (II.33), (II.35) without R
    P_dd = P_dd + R
    P_xd = ((points - x).T * wc) @ dd  # (II.36)
    if P_dd.shape == (3, 3):  # a position: closed-form 3x3 inverse in floats instead of a factor-and-solve
        P_dd, P_dd_inv = symmetrise_and_invert3(P_dd)
        K = P_xd @ P_dd_inv  # (II.34)
    else:
        P_dd = 0.5 * (P_dd + P_dd.T)
        factor = cho_factor(P_dd, lower=True, check_finite=False)
        P_dd_inv = cho_solve(factor, np.eye(P_dd.shape[0]), check_finite=False)
        K = cho_solve(factor, P_xd.T, check_finite=False).T  # (II.34)
    innovation = np.asarray(z, dtype=float) - d_hat
    x_new = x + K @ innovation  # (II.37)
    if joseph:
        H = _solve_spd(P, P_xd).T
        A = np.eye(x.size) - K @ H
        P_new = A @ P @ A.T
        P_new += K @ R @ K.T
    else:
        P_new = P - K @ P_dd @ K.T  # (II.38)
    nis = float(innovation @ P_dd_inv @ innovation)
    return KalmanUpdate(x_new, symmetrise(P_new), innovation, P_dd, nis, K)


def _solve_spd(P: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``P⁻¹ B`` for a symmetric positive-definite ``P (n, n)`` and ``B (n, m)`` (Cholesky; LinAlgError otherwise)."""
    return cho_solve(cho_factor(P, lower=True, check_finite=False), B, check_finite=False)
