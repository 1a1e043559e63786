"""How good is a calibration: position errors (III.24), parameter errors, noise floor.

Position error (III.24): for pose k, ``Δe_k = ‖K(X_N + x̂)_k − y_k‖`` [mm]
with ``y_k`` the measured SMR position (or, on simulated data, the noise-free
true position), "before" meaning ``x̂ = 0`` (the nominal model).  Statistics:
mean, RMS ``sqrt(mean Δe²)``, max and standard deviation.

Noise floor.  An efficient (unbiased, Cramér–Rao) estimator from the
identification poses has, to first order, covariance ``C = F⁺`` with the
Fisher information ``F = Σ_k J_kᵀ R⁻¹ J_k`` (J the identification Jacobian
(III.7) of the identified parameters), the pseudo-inverse taken on the
identifiable subspace (unidentifiable directions move no point, so they add
nothing to any position error — provided the validation poses see the same
null space, as they do for structural dependencies like parallel axes).
At validation poses with Jacobians ``Jv_k`` the prediction error is
``Jv_k (x̂ − x)`` and

    E[ mean_k ‖Jv_k (x̂ − x)‖² ] = trace(Σ_k Jv_k C Jv_kᵀ) / Mv.

Two floors, named for what Δe is measured against:

``rms_vs_truth``
    ``sqrt(trace(Σ Jv C Jvᵀ) / Mv)``: the RMS of Δe against the *noise-free*
    positions (simulations: ``Dataset.true_positions``).
``rms_vs_measured``
    ``sqrt(trace(Σ Jv C Jvᵀ) / Mv + trace(Rv))``: against *measured*
    validation positions, which carry their own noise ``Rv`` (independent of
    the estimate) — the RMS a user sees on real data.

Both are the square roots of expected mean squares (not expected RMS values;
by Jensen the latter is slightly smaller, by a relative ~1/(4·dof)).  They
assume a correct model (the identified parameters cover the true deviations),
Gaussian noise and negligible linearisation error; an estimator with an
informative prior (the filters) can go slightly *below* them.
"""

from __future__ import annotations

import numpy as np

from kincal.analysis import identifiability
from kincal.model.error_model import CalibrationModel


def delta_e(predicted, reference) -> np.ndarray:
    """Position error (III.24) per pose, ``sqrt(Δx² + Δy² + Δz²)``.

    Parameters
    ----------
    predicted, reference : array_like, shape (..., M, 3)
        Positions [mm].

    Returns
    -------
    ndarray, shape (..., M)
        [mm].
    """
    return np.linalg.norm(np.asarray(predicted, float) - np.asarray(reference, float), axis=-1)


def error_statistics(errors) -> dict:
    """Mean, RMS, max and standard deviation of Δe values (M,) [mm]."""
    e = np.asarray(errors, dtype=float)
    if e.size == 0:
        raise ValueError("no position errors to summarise")
    return {
        "mean": float(e.mean()),
        "rms": float(np.sqrt(np.mean(e**2))),
        "max": float(e.max()),
        "std": float(e.std()),
        "n": int(e.size),
    }


def evaluate(robot, dataset, estimate, *, identify=("dh",)) -> dict:
    """Δe before (nominal) and after (``estimate``) calibration on one dataset.

    Parameters
    ----------
    robot : Robot or str
        Nominal robot.
    dataset : Dataset
        Any campaign (identification or validation) of that robot.
    estimate : array_like, shape (p,)
        Identified deviations [mm, rad] (layout of ``identify``).
    identify : sequence of str
        Parameter groups of ``estimate``.

    Returns
    -------
    dict
        ``{"measured": {"before": stats, "after": stats, "rms_ratio_after_before": ratio},
        "truth": {...} (if the dataset has true_positions), "delta_e_before",
        "delta_e_after"`` (per-pose arrays vs measured) ``}``.
    """
    model = CalibrationModel(robot, dataset.joints, identify=identify)
    after = model.positions(estimate)
    before = model.nominal_positions
    out = {}
    references = {"measured": dataset.positions}
    if dataset.true_positions is not None:
        references["truth"] = dataset.true_positions
    for key, reference in references.items():
        b = error_statistics(delta_e(before, reference))
        a = error_statistics(delta_e(after, reference))
        out[key] = {"before": b, "after": a, "rms_ratio_after_before": a["rms"] / b["rms"] if b["rms"] > 0 else float("nan")}
    out["delta_e_before"] = delta_e(before, dataset.positions)
    out["delta_e_after"] = delta_e(after, dataset.positions)
    return out


def parameter_error(estimate, truth, *, jacobian=None, names=None, mask=None, rtol=identifiability.DEFAULT_RTOL) -> dict:
    """Estimate minus truth, in full and on the identifiable subspace.

    Parameters
    ----------
    estimate, truth : array_like, shape (p,)
        [mm, rad].
    jacobian : array_like, shape (M, 3, p), optional
        Identification Jacobian; if given, the error is also projected onto
        the identifiable subspace (:func:`kincal.analysis.identifiability.projector`):
        the part of the error the data could have removed.
    names : sequence of str, optional
    mask : bool array (p,), optional
        Identified entries (the projection acts on them only).

    Returns
    -------
    dict
        ``error`` (p,) and its ``rms``; with a Jacobian also ``identifiable_error`` (p,), its
        ``identifiable_rms_scaled`` (RMS in the Jacobian's column-scaled units) and the ``rank``.
    """
    estimate = np.asarray(estimate, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if estimate.shape != truth.shape:
        raise ValueError(f"estimate {estimate.shape} and truth {truth.shape} differ in shape")
    error = estimate - truth
    out = {"error": error, "rms": float(np.sqrt(np.mean(error**2)))}
    if jacobian is not None:
        mask = np.ones(error.size, bool) if mask is None else np.asarray(mask, bool)
        J = np.asarray(jacobian, float)[..., mask]
        info = identifiability.analyse(J, names=[str(i) for i in range(int(mask.sum()))] if names is None
                                       else [n for n, m in zip(names, mask) if m], rtol=rtol)
        projected = np.zeros_like(error)
        projected[mask] = identifiability.projector(info) @ error[mask]
        projected[~mask] = error[~mask]
        out["identifiable_error"] = projected
        out["identifiable_rms_scaled"] = float(np.sqrt(np.mean((projected[mask] / info.scale) ** 2)))
        out["rank"] = info.rank
    return out


def fisher_covariance(jacobian, R, *, rtol: float = identifiability.DEFAULT_RTOL) -> np.ndarray:
    """Cramér–Rao covariance ``C = (Σ J_kᵀ R⁻¹ J_k)⁺`` on the identifiable subspace.

    Parameters
    ----------
    jacobian : array_like, shape (M, 3, p)
        Identification Jacobian of the identified parameters.
    R : array_like, shape (3, 3) or (M, 3, 3)
        Measurement-noise covariance [mm²] (positive definite), shared or per point.
    rtol : float
        Relative singular-value tolerance of the whitened, column-scaled
        Jacobian (:mod:`kincal.analysis.identifiability`): directions below it are
        treated as unidentifiable (zero variance in C, they affect no position).

    Returns
    -------
    C : ndarray, shape (p, p)
        [mm², mm·rad, rad²].
    """
    chol = np.linalg.cholesky(np.asarray(R, dtype=float))
    Jw = np.linalg.solve(chol, np.asarray(jacobian, dtype=float))  # whitened, (M, 3, p)
    return identifiability.pinv_covariance(identifiability.stack(Jw), rtol)[0]


def noise_floor(identification_jacobian, validation_jacobian, R, *, R_validation=None,
                rtol: float = identifiability.DEFAULT_RTOL) -> dict:
    """Validation Δe an efficient estimator would reach (see module notes).

    Parameters
    ----------
    identification_jacobian : array_like, shape (M, 3, p)
        At the identification poses (identified parameters only).
    validation_jacobian : array_like, shape (Mv, 3, p)
        At the validation poses.
    R : array_like, shape (3, 3) or (M, 3, 3)
        Identification measurement-noise covariance [mm²], shared or per point.
    R_validation : array_like, shape (3, 3) or (Mv, 3, 3), optional
        Validation measurement noise (default ``R``).

    Returns
    -------
    dict
        ``rms_vs_truth`` [mm], ``rms_vs_measured`` [mm], ``covariance`` (p, p)
        (the C used), ``parameter_std`` (p,).
    """
    C = fisher_covariance(identification_jacobian, R, rtol=rtol)
    Jv = np.asarray(validation_jacobian, dtype=float)
    Rv = np.asarray(R if R_validation is None else R_validation, dtype=float)
    mean_square = float(np.einsum("kij,jl,kil->", Jv, C, Jv)) / Jv.shape[0]
    return {
        "rms_vs_truth": float(np.sqrt(mean_square)),
        "rms_vs_measured": float(np.sqrt(mean_square + np.trace(Rv, axis1=-2, axis2=-1).mean())),
        "covariance": C,
        "parameter_std": np.sqrt(np.clip(np.diag(C), 0, None)),
    }
