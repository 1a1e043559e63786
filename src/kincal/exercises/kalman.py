"""Chapter 2 exercises, their reference solutions and checkers: Kalman gain, Joseph update, EKF update,
UKF weights.

Cases: random well-conditioned problems plus the memoir's own (24 DH deviations, P = 1e-4·I24,
R = 1e-4·I3, H the RS10N identification Jacobian (III.7) at a random pose).
"""

from __future__ import annotations

import numpy as np

from kincal.exercises.checking import Case, CheckResult, Mistake, check, random_configurations, random_spd
from kincal.exercises.registry import exercise
from kincal.model.kinematics import identification_jacobian
from kincal.formats.robots import rs10n

__all__ = ["check_ekf_update", "check_joseph_update", "check_kalman_gain", "check_ukf_weights", "ekf_update",
           "joseph_update", "kalman_gain", "ukf_weights"]


# --------------------------------------------------------------- reference solutions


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


# --------------------------------------------------------------- checkers


def _problems(seed: int):
    """Dicts x, P, z, hx, H, R: random (n, m) problems and the memoir's 24-parameter one."""
    rng = np.random.default_rng(seed)
    out = []
    for n, m in ((1, 1), (2, 1), (4, 3), (6, 3), (5, 5)):
        x = rng.normal(size=n)
        P = random_spd(rng, n)
        H = rng.normal(size=(m, n))
        R = random_spd(rng, m, 0.1)
        hx = H @ x + 0.1 * rng.normal(size=m)  # a nonlinear h: h(x) differs from H x
        z = hx + rng.normal(size=m)
        out.append((f"random n={n}, m={m}, seed {seed}", dict(x=x, P=P, z=z, hx=hx, H=H, R=R)))
    robot = rs10n()
    H = identification_jacobian(robot, random_configurations(robot, rng, 1))[0]  # (3, 24)
    x = np.zeros(24)
    hx = rng.normal(0.0, 1.0, 3)  # position error predicted by the current estimate [mm]
    z = hx + rng.normal(0.0, 0.5, 3)
    out.append(("memoir: RS10N, P = 1e-4 I24, R = 1e-4 I3", dict(x=x, P=1e-4 * np.eye(24), z=z, hx=hx, H=H,
                                                                 R=1e-4 * np.eye(3))))
    return out


def _exactly_symmetric(name):
    def validate(output, case):
        P = np.asarray(output[1] if isinstance(output, tuple) else output, dtype=float)
        gap = float(np.max(np.abs(P - P.T)))
        if gap > 0.0:
            return (f"Your {name} has the right values but is not exactly symmetric (max |P − Pᵀ| = {gap:.3g}). "
                    "Rounding makes matrix products slightly asymmetric, and the asymmetry grows over thousands of "
                    "updates: return 0.5 * (P + P.T).")
        return None

    return validate


@exercise("ex-kalman-gain", 2, "kalman_gain", "The Kalman gain with a solve, not an inverse (III.10)")
def check_kalman_gain(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``kalman_gain(P, H, R) -> K (n, m)``; the code must not form an inverse."""
    cases = [Case((p["P"], p["H"], p["R"]), label=label) for label, p in _problems(seed)]
    mistakes = [
        Mistake(lambda P, H, R: np.linalg.solve(R, H @ P).T, "You used R alone where the innovation covariance S = H P Hᵀ + R belongs."),
        Mistake(lambda P, H, R: np.linalg.solve(H @ P @ H.T + R, H).T, "K = P Hᵀ S⁻¹: the factor P is missing in front of Hᵀ."),
    ]
    hints = {"shape": "K maps a measurement (m,) to a state correction (n,): its shape is (n, m) = (len(P), len(R))."}
    return check(student_function, kalman_gain, cases, rtol=1e-8, atol=1e-12, name="kalman_gain",
                 mistakes=mistakes, forbid_inverse=True, hints=hints)


@exercise("ex-kalman-joseph", 2, "joseph_update", "The Joseph-form covariance update")
def check_joseph_update(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``joseph_update(P, K, H, R) -> P_new (n, n)`` with optimal *and* perturbed gains."""
    rng = np.random.default_rng(seed + 1000)
    cases = []
    for label, p in _problems(seed):
        K = kalman_gain(p["P"], p["H"], p["R"])
        cases.append(Case((p["P"], K, p["H"], p["R"]), label=label + ", optimal gain"))
        K_off = K * (1.0 + 0.3 * rng.normal(size=K.shape))
        cases.append(Case((p["P"], K_off, p["H"], p["R"]), label=label + ", perturbed (suboptimal) gain"))
    mistakes = [
        Mistake(lambda P, K, H, R: (np.eye(len(P)) - K @ H) @ P,
                "You wrote the short form (III.12), (I − K H) P. It equals the Joseph form only for the optimal "
                "gain; here the gain is perturbed (as rounding, or a tuned gain, perturbs it). The Joseph form "
                "(I − K H) P (I − K H)ᵀ + K R Kᵀ is right for any K and stays positive semi-definite."),
        Mistake(lambda P, K, H, R: joseph_update(P, K, H, 0 * R), "The measurement-noise term + K R Kᵀ is missing."),
    ]
    return check(student_function, joseph_update, cases, rtol=1e-8, atol=1e-12, name="joseph_update",
                 mistakes=mistakes, validate=_exactly_symmetric("covariance"))


@exercise("ex-kalman-ekf-update", 2, "ekf_update", "One EKF measurement update (III.10)–(III.12)")
def check_ekf_update(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``ekf_update(x, P, z, hx, H, R) -> (x_new, P_new)`` (Joseph form, no inverse)."""
    keys = ("x", "P", "z", "hx", "H", "R")
    cases = [Case(tuple(p[k] for k in keys), label=label) for label, p in _problems(seed)]
    mistakes = [
        Mistake(lambda x, P, z, hx, H, R: ekf_update(x, P, z, H @ x, H, R),
                "Your innovation uses H x, as (II.16) prints it. An EKF compares the measurement with the "
                "nonlinear prediction h(x) — the argument hx — and uses H only for the gain and the covariance."),
        Mistake(lambda x, P, z, hx, H, R: ekf_update(x, P, hx - (z - hx), hx, H, R), "The innovation has the wrong sign: it is z − h(x), measured minus predicted."),
        Mistake(lambda x, P, z, hx, H, R: (ekf_update(x, P, z, hx, H, R)[0], P), "You returned the prior covariance P unchanged: a measurement must shrink it."),
    ]
    return check(student_function, ekf_update, cases, rtol=1e-8, atol=1e-12, name="ekf_update",
                 mistakes=mistakes, forbid_inverse=True, validate=_exactly_symmetric("P_new"),
                 output_names=("x_new", "P_new"))


@exercise("ex-kalman-ukf-weights", 2, "ukf_weights", "The unscented-transform weights (II.24)–(II.38)")
def check_ukf_weights(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``ukf_weights(L, alpha, beta, kappa) -> (Wm (2L+1,), Wc (2L+1,))``."""
    rng = np.random.default_rng(seed)
    cases = [
        Case((1, 1.0, 2.0, 0.0), label="L = 1, α = 1, β = 2, κ = 0"),
        Case((3, 1.0, 2.0, 0.0), label="L = 3, α = 1, β = 2, κ = 0"),
        Case((2, 0.5, 2.0, 1.0), label="L = 2, α = 0.5, β = 2, κ = 1"),
        Case((24, 1.0, 2.0, 0.0), label="the memoir's L = 24, κ = 0"),
        Case((24, 1.0, 2.0, 3.0 - 24), label="the memoir's L = 24, κ = 3 − L (parameter estimation)"),
        Case((5, 1e-3, 2.0, 0.0), label="L = 5, small α = 1e-3 (Wan & van der Merwe)"),
    ]
    for _ in range(3):
        L = int(rng.integers(1, 30))
        cases.append(Case((L, float(rng.uniform(0.2, 1.0)), float(rng.uniform(0.0, 3.0)), float(rng.uniform(0.0, 3.0))),
                          label=f"random L, α, β, κ, seed {seed}"))
    mistakes = [
        Mistake(lambda *args: (ukf_weights(*args)[0],) * 2, "Your W0(c) equals W0(m): the covariance weight of the centre point has the extra "
                               "term 1 − α² + β, W0(c) = λ/(L + λ) + 1 − α² + β."),
        Mistake(lambda *args: ukf_weights(*args)[::-1], "Your two outputs are swapped: return (Wm, Wc)."),
        # α² (L + κ) = α² (L + κ') − L with κ' = κ + L / α²
        Mistake(lambda L, alpha, beta, kappa: ukf_weights(L, alpha, beta, kappa + L / alpha**2), "λ = α² (L + κ) − L: the − L is missing."),
    ]
    hints = {"shape": "There are 2L + 1 sigma points, so 2L + 1 weights of each kind (the memoir's '2(L + 1)' "
                      "columns are a misprint)."}
    return check(student_function, ukf_weights, cases, rtol=1e-10, atol=1e-12, name="ukf_weights",
                 mistakes=mistakes, hints=hints, output_names=("Wm", "Wc"))
