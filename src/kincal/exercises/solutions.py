"""Reference solutions of the course exercises, written the way a student would.

Each function has the signature its exercise asks for (the function name is
the contract) and is the code shown in the book's solution dropdowns (a test
keeps the two identical).  The checkers compare students' functions with
independent implementations from the package where one exists
(:func:`kincal.transforms.link_transform`,
:func:`kincal.kinematics.identification_jacobian`,
:mod:`kincal.particles`); otherwise with these solutions, which the tests
cross-check against filterpy and the package.

Units: mm and rad.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "craig_link_transform",
    "delta_e_statistics",
    "ekf_update",
    "ess_from_log_weights",
    "jacobian_columns",
    "joseph_update",
    "kalman_gain",
    "next_temperature",
    "noise_floor_ratio",
    "standard_dh_transform",
    "systematic_resample",
    "ukf_weights",
]


# --------------------------------------------------------------- chapter 1


def craig_link_transform(alpha, a, theta, d):
    """Modified (Craig) DH link transform (III.1): RotX(α) TransX(a) RotZ(θ) TransZ(d).

    Parameters
    ----------
    alpha : float
        Link twist α_{i-1} [rad].
    a : float
        Link length a_{i-1} [mm].
    theta : float
        Joint angle θ_i [rad].
    d : float
        Link offset d_i [mm].

    Returns
    -------
    T : ndarray, shape (4, 4)
        Transform from frame i-1 to frame i [mm].
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def standard_dh_transform(theta, d, a, alpha):
    """Standard (distal) DH link transform (I.3)/(I.4): RotZ(θ) TransZ(d) TransX(a) RotX(α).

    Parameters
    ----------
    theta : float
        Joint angle θ_i [rad].
    d : float
        Link offset d_i [mm].
    a : float
        Link length a_i [mm].
    alpha : float
        Link twist α_i [rad].

    Returns
    -------
    T : ndarray, shape (4, 4)
        Transform from frame i-1 to frame i [mm].
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def jacobian_columns(frames, p, i):
    """Columns Δθ_i and Δd_i of the identification Jacobian (III.7), modified DH.

    Parameters
    ----------
    frames : ndarray, shape (M, n + 1, 4, 4)
        World-to-frame transforms of every DH frame at M poses
        (:func:`kincal.kinematics.joint_frames`); ``frames[:, k]`` is frame k.
    p : ndarray, shape (M, 3)
        SMR positions at the same poses [mm].
    i : int
        Joint number, 1 … n.

    Returns
    -------
    dp_dtheta : ndarray, shape (M, 3)
        ∂p/∂θ_i [mm/rad].
    dp_dd : ndarray, shape (M, 3)
        ∂p/∂d_i [mm/mm].
    """
    z = frames[:, i, :3, 2]  # axis z_i of frame i, (M, 3)
    o = frames[:, i, :3, 3]  # origin of frame i, (M, 3)
    return np.cross(z, p - o), z.copy()


# --------------------------------------------------------------- chapter 2


def kalman_gain(P, H, R):
    """Kalman gain K = P Hᵀ (H P Hᵀ + R)⁻¹ (III.10), with a solve instead of an inverse.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Prior covariance (symmetric).
    H : ndarray, shape (m, n)
        Measurement matrix / Jacobian.
    R : ndarray, shape (m, m)
        Measurement-noise covariance.

    Returns
    -------
    K : ndarray, shape (n, m)
    """
    S = H @ P @ H.T + R
    # K S = P Hᵀ  ⇔  S Kᵀ = H P   (S and P are symmetric)
    return np.linalg.solve(S, H @ P).T


def joseph_update(P, K, H, R):
    """Joseph-form covariance update P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ, symmetrised.

    Valid for any gain K (the short form (III.12), (I − K H) P, only for the optimal one).

    Parameters
    ----------
    P : ndarray, shape (n, n)
    K : ndarray, shape (n, m)
    H : ndarray, shape (m, n)
    R : ndarray, shape (m, m)

    Returns
    -------
    P_new : ndarray, shape (n, n)
    """
    A = np.eye(P.shape[0]) - K @ H
    P_new = A @ P @ A.T + K @ R @ K.T
    return 0.5 * (P_new + P_new.T)


def ekf_update(x, P, z, hx, H, R):
    """One EKF measurement update (III.10)–(III.12), Joseph form.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Prior mean.
    P : ndarray, shape (n, n)
        Prior covariance.
    z : ndarray, shape (m,)
        Measurement.
    hx : ndarray, shape (m,)
        Predicted measurement h(x) (not H x: (II.16) is misprinted).
    H : ndarray, shape (m, n)
        Jacobian of h at x.
    R : ndarray, shape (m, m)

    Returns
    -------
    x_new : ndarray, shape (n,)
    P_new : ndarray, shape (n, n)
    """
    K = kalman_gain(P, H, R)
    x_new = x + K @ (z - hx)
    P_new = joseph_update(P, K, H, R)
    return x_new, P_new


def ukf_weights(L, alpha, beta, kappa):
    """Weights of the scaled unscented transform (II.24)–(II.38).

    Parameters
    ----------
    L : int
        State dimension.
    alpha, beta, kappa : float
        Spread, prior-knowledge and secondary scaling parameters.

    Returns
    -------
    Wm : ndarray, shape (2L + 1,)
        Mean weights.
    Wc : ndarray, shape (2L + 1,)
        Covariance weights.
    """
    lam = alpha**2 * (L + kappa) - L
    Wm = np.full(2 * L + 1, 1.0 / (2.0 * (L + lam)))
    Wc = Wm.copy()
    Wm[0] = lam / (L + lam)
    Wc[0] = lam / (L + lam) + 1.0 - alpha**2 + beta
    return Wm, Wc


# --------------------------------------------------------------- chapter 3


def systematic_resample(weights, u):
    """Systematic resampling with the uniform draw given explicitly.

    Parameters
    ----------
    weights : ndarray, shape (N,)
        Normalised weights.
    u : float
        One uniform draw in [0, 1).

    Returns
    -------
    indexes : ndarray of int, shape (N,)
        Ancestor of each new particle: the i with
        cumsum(w)[i-1] <= (k + u)/N < cumsum(w)[i].
    """
    N = len(weights)
    positions = (np.arange(N) + u) / N
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0  # guard against round-off
    indexes = np.searchsorted(cumulative, positions, side="right")
    # (N - 1 + u) / N rounds to 1.0 when u is within 2⁻⁵³ of 1: keep the last index in range.
    return np.minimum(indexes, N - 1)


def ess_from_log_weights(log_weights):
    """Effective sample size 1 / Σ w_i² from unnormalised log-weights.

    Parameters
    ----------
    log_weights : ndarray, shape (N,)
        Unnormalised log-weights (may be very negative, e.g. −1e5).

    Returns
    -------
    ess : float
        Between 1 and N.
    """
    lw = np.asarray(log_weights, dtype=float)
    w = np.exp(lw - lw.max())  # log-sum-exp trick: no underflow to 0/0
    w = w / w.sum()
    return float(1.0 / np.sum(w**2))


def next_temperature(log_likelihoods, current, target_ess_fraction):
    """Next temperature of adaptive tempering: bisection so that ESS / N = target.

    Parameters
    ----------
    log_likelihoods : ndarray, shape (N,)
        ℓ_i of equally weighted particles; going from λ to λ + δ multiplies
        weight i by exp(δ ℓ_i).
    current : float
        Current temperature λ in [0, 1).
    target_ess_fraction : float
        Wanted ESS / N in (0, 1).

    Returns
    -------
    lam : float
        1.0 if the whole remaining step keeps ESS / N ≥ target, else
        current + δ with ESS(δ) / N = target (δ to within 1e-12).
    """
    ell = np.asarray(log_likelihoods, dtype=float)
    N = ell.size

    def ess_fraction(delta):
        return ess_from_log_weights(delta * ell) / N

    if ess_fraction(1.0 - current) >= target_ess_fraction:
        return 1.0
    lo, hi = 0.0, 1.0 - current
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        if ess_fraction(mid) >= target_ess_fraction:
            lo = mid
        else:
            hi = mid
    return current + lo


# --------------------------------------------------------------- chapter 4


def delta_e_statistics(predicted, measured):
    """Statistics of the position errors Δe (III.24).

    Parameters
    ----------
    predicted, measured : ndarray, shape (M, 3)
        Positions [mm].

    Returns
    -------
    stats : dict
        ``mean``, ``rms``, ``max``, ``std`` (ddof = 0) of
        Δe_k = sqrt(Δx² + Δy² + Δz²) [mm].
    """
    e = np.linalg.norm(predicted - measured, axis=-1)
    return {"mean": e.mean(), "rms": np.sqrt(np.mean(e**2)), "max": e.max(), "std": e.std()}


def noise_floor_ratio(observed_rms, J_ident, J_valid, R):
    """Observed validation RMS divided by the Cramér–Rao noise floor.

    Floor: sqrt(trace(Σ_k Jv_k C Jv_kᵀ) / Mv) with C = (Σ_k J_kᵀ R⁻¹ J_k)⁻¹.

    Parameters
    ----------
    observed_rms : float
        RMS of Δe at the validation poses, against the true positions [mm].
    J_ident : ndarray, shape (M, 3, p)
        Identification Jacobian at the identification poses (full column rank).
    J_valid : ndarray, shape (Mv, 3, p)
        Jacobian at the validation poses.
    R : ndarray, shape (3, 3)
        Measurement-noise covariance [mm²].

    Returns
    -------
    ratio : float
        1 for an efficient estimator; above 1 for a worse one.
    """
    p = J_ident.shape[-1]
    F = np.einsum("kip,kiq->pq", J_ident, np.linalg.solve(R, J_ident))  # Σ Jᵀ R⁻¹ J
    Jv = J_valid.reshape(-1, p)  # (3 Mv, p)
    mean_square = np.sum(Jv * np.linalg.solve(F, Jv.T).T) / J_valid.shape[0]
    return float(observed_rms / np.sqrt(mean_square))
