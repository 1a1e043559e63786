"""Chapter 4 exercises, their reference solutions and checkers: Δe statistics (III.24), the
noise-floor ratio.
"""

from __future__ import annotations

import numpy as np

from kincal.exercises.checking import Case, CheckResult, Mistake, check, random_configurations, random_spd
from kincal.exercises.registry import exercise
from kincal.model.kinematics import identification_jacobian
from kincal.formats.robots import rs10n

__all__ = ["check_delta_e_statistics", "check_noise_floor_ratio", "delta_e_statistics", "noise_floor_ratio"]


# --------------------------------------------------------------- reference solutions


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


# --------------------------------------------------------------- checkers


@exercise("ex-exp-delta-e", 4, "delta_e_statistics", "Position-error statistics (III.24)")
def check_delta_e_statistics(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``delta_e_statistics(predicted, measured) -> {"mean", "rms", "max", "std"}`` [mm]."""
    rng = np.random.default_rng(seed)
    cases = [Case((np.array([[0.0, 0.0, 0.0]]), np.array([[3.0, 4.0, 0.0]])), label="one pose, Δe = 5 mm")]
    for m, sigma in ((10, 0.01), (100, 0.5), (37, 2.0)):
        predicted = rng.uniform(-1500.0, 1500.0, size=(m, 3))
        measured = predicted + rng.normal(0.0, sigma, size=(m, 3))
        cases.append(Case((predicted, measured), label=f"M = {m} poses, errors of about {sigma} mm, seed {seed}"))

    def stats(e):
        return {"mean": e.mean(), "rms": np.sqrt(np.mean(e**2)), "max": e.max(), "std": e.std()}

    def sample_std(predicted, measured):
        e = np.linalg.norm(predicted - measured, axis=-1)
        if e.size < 2:
            raise ValueError("ddof = 1 needs two poses")
        return {**stats(e), "std": e.std(ddof=1)}

    mistakes = [
        Mistake(lambda p, m: stats(np.abs(p - m).sum(axis=-1)),
                "Δe is the Euclidean distance sqrt(Δx² + Δy² + Δz²) (III.24), not the sum of |Δx|, |Δy|, |Δz|."),
        Mistake(lambda p, m: stats(np.sum((p - m) ** 2, axis=-1)),
                "Δe is the distance sqrt(Δx² + Δy² + Δz²): the square root is missing."),
        Mistake(lambda p, m: stats(np.abs(p - m).ravel()),
                "Δe combines the three axes of one pose into one distance: take the norm along the last axis "
                "(np.linalg.norm(..., axis=-1)), one Δe per pose."),
        Mistake(sample_std,
                "Use the population standard deviation (ddof = 0, numpy's default), as the exercise asks."),
    ]
    hints = {"type": "Return a dict: {'mean': ..., 'rms': ..., 'max': ..., 'std': ...}, values in mm."}
    return check(student_function, delta_e_statistics, cases, rtol=1e-9, atol=1e-12,
                 name="delta_e_statistics", mistakes=mistakes, hints=hints)


def _rs10n_identifiable_jacobians(rng, m, mv):
    """RS10N Jacobians restricted to a full-rank set of columns (the d2/d3 and base dependencies removed)."""
    robot = rs10n()
    keep = [k for k, name in enumerate(robot.parameter_names) if name not in ("alpha0", "a0", "d1", "theta1", "d2")]
    return tuple(identification_jacobian(robot, random_configurations(robot, rng, n))[..., keep] for n in (m, mv))


@exercise("ex-exp-noise-floor", 4, "noise_floor_ratio", "How close to the noise floor? (Cramér–Rao)")
def check_noise_floor_ratio(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``noise_floor_ratio(observed_rms, J_ident, J_valid, R) -> float``."""
    rng = np.random.default_rng(seed)
    cases = []
    for m, mv, p in ((4, 3, 2), (15, 10, 6), (30, 20, 9)):
        J = rng.normal(0.0, 100.0, size=(m, 3, p))
        Jv = rng.normal(0.0, 100.0, size=(mv, 3, p))
        R = np.diag(rng.uniform(0.005, 0.05, 3) ** 2)
        cases.append(Case((float(rng.uniform(0.001, 0.1)), J, Jv, R),
                          label=f"random Jacobians, M = {m}, Mv = {mv}, p = {p}, diagonal R, seed {seed}"))
    J, Jv = _rs10n_identifiable_jacobians(rng, 40, 25)
    cases.append(Case((0.02, J, Jv, random_spd(rng, 3, 1e-4)), label="RS10N, 40 + 25 random poses, 19 identifiable parameters, full R"))
    mistakes = [  # observed / floor² = ratio² / observed
        Mistake(lambda rms, J, Jv, R: noise_floor_ratio(rms, J, Jv, R) ** 2 / rms, "You divided by the mean square trace(Σ Jv C Jvᵀ)/Mv; the floor is its square root."),
        Mistake(lambda *args: 1.0 / noise_floor_ratio(*args), "You returned floor / observed; the ratio is observed / floor (≥ 1 for most estimators)."),
        Mistake(lambda rms, J, Jv, R: noise_floor_ratio(rms, J, Jv, np.linalg.inv(R)), "The Fisher information is Σ Jᵀ R⁻¹ J: R enters inverted (solve with R)."),
        Mistake(lambda rms, J, Jv, R: noise_floor_ratio(rms, J, Jv, R) * np.sqrt(Jv.shape[0]), "Divide the trace by the number of validation poses Mv: the floor is a mean over poses."),
    ]
    return check(student_function, noise_floor_ratio, cases, rtol=1e-7, atol=1e-12,
                 name="noise_floor_ratio", mistakes=mistakes)
