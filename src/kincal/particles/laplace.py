"""Laplace approximation of a position-measurement posterior: the mode and the curvature there.

The tempered SMC sampler (:mod:`kincal.particles.smc`) targets the exact
posterior from any Gaussian reference q0; the closer q0, the faster.  The
closest cheap one is ``N(x̂, H⁻¹)``: x̂ the posterior mode and H the
Gauss–Newton Hessian of the negative log-posterior there,

    H = Σ_k w_k J_kᵀ R⁻¹ J_k + P0⁻¹,

for a :class:`~kincal.particles.likelihood.PositionLikelihood` of the residual
``y_k − p_k(x)``, prior ``N(m0, P0)``, ``J_k = ∂p_k/∂x``.  The mode is found by
Gauss–Newton with iteratively reweighted least squares, weights of the squared
Mahalanobis norm ``d_k²`` (Gaussian: 1; Student t: ``(ν + 3)/(ν + d²)``; outlier
mixture: ``ρ + (1 − ρ)/s²``, ρ the inlier probability, EM), keeping a step only
if it raises the exact log-posterior (step halving).  The unknowns are scaled by
the prior σ (``x = m0 + S z``, ``P0 = S Sᵀ``) so that ``Sᵀ(Σ w JᵀR⁻¹J)S + I`` is
well conditioned (σ = 0.01 mm against a 2 mm prior); unseen directions keep
the prior.  Only a proposal: the sampler corrects for its error exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from kincal.particles.cloud import Gaussian
from kincal.particles.likelihood import PositionLikelihood

__all__ = ["LaplaceFit", "irls_weights", "laplace_approximation", "residual_curvature"]


@dataclass(frozen=True, eq=False)
class LaplaceFit:
    """Result of :func:`laplace_approximation`: ``gaussian`` ``N(x̂, H⁻¹)``, the ``mode`` x̂ (d,), the unnormalised
    ``log_posterior`` there, the Gauss–Newton ``iterations`` and whether the last step was below ``tol`` prior σ."""

    gaussian: Gaussian
    mode: np.ndarray
    log_posterior: float
    iterations: int
    converged: bool


def irls_weights(likelihood: PositionLikelihood, mahalanobis2: np.ndarray) -> np.ndarray:
    """Per-measurement IRLS weights ``w_k`` of a noise model at squared Mahalanobis norms ``d_k²`` (M,).

    The weight makes ``w_k J_kᵀ R⁻¹ r_k`` the gradient of ``log p(y_k | x)``
    (Student t, Gaussian) or its EM surrogate (outlier mixture), see the module docstring.
    """
    d2 = np.asarray(mahalanobis2, dtype=float)
    if likelihood.kind == "gaussian":
        return np.ones_like(d2)
    if likelihood.kind == "student-t":
        dof = float(likelihood.dof)
        return (dof + 3.0) / (dof + d2)
    if likelihood.outlier_fraction == 0.0:
        return np.ones_like(d2)
    s = float(likelihood.outlier_scale)
    inlier = _inlier_probability(likelihood, d2)
    return inlier + (1.0 - inlier) / (s * s)


def _inlier_probability(likelihood: PositionLikelihood, d2: np.ndarray) -> np.ndarray:
    """Posterior probability ρ that each measurement is an inlier of ``(1−ε) N(0, R) + ε N(0, s²R)``."""
    eps, s = float(likelihood.outlier_fraction), float(likelihood.outlier_scale)
    log_in = np.log1p(-eps) - 0.5 * d2  # common constants dropped
    log_out = np.log(eps) - 3.0 * np.log(s) - 0.5 * d2 / (s * s)
    return np.exp(log_in - np.logaddexp(log_in, log_out))


def residual_curvature(likelihood: PositionLikelihood, whitened: np.ndarray) -> np.ndarray:
    """Curvature of ``−log p(y_k | x)`` in the whitened residual, positive semi-definite, (M, 3, 3).

    Gaussian: I.  Student t: the observed Hessian ``w I − 2 w²/(ν+3) r rᵀ``
    (``w = (ν+3)/(ν+d²)``), whose eigenvalue along r, ``w (ν − d²)/(ν + d²)``,
    is clipped at 0 for residuals beyond √ν (the density is not log-concave
    there).  Outlier mixture: likewise ``w I − ρ(1−ρ)(1 − 1/s²)² r rᵀ`` with
    ρ the inlier probability and w the EM weight (:func:`irls_weights`),
    clipped at 0 along r.
    """
    r = np.asarray(whitened, dtype=float)
    d2 = np.einsum("mi,mi->m", r, r)
    w = irls_weights(likelihood, d2)
    eye = np.broadcast_to(np.eye(3), (r.shape[0], 3, 3))
    if likelihood.kind == "gaussian" or (likelihood.kind == "outliers" and likelihood.outlier_fraction == 0.0):
        return eye.copy()
    if likelihood.kind == "student-t":
        dof = float(likelihood.dof)
        along = w * np.maximum(dof - d2, 0.0) / (dof + d2)  # clipped curvature along r
    else:
        s = float(likelihood.outlier_scale)
        inlier = _inlier_probability(likelihood, d2)
        along = np.maximum(w - inlier * (1.0 - inlier) * (1.0 - 1.0 / (s * s)) ** 2 * d2, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(d2[:, None] > 0, r / np.sqrt(d2)[:, None], 0.0)
    return w[:, None, None] * eye + (along - w)[:, None, None] * np.einsum("mi,mj->mij", u, u)


def laplace_approximation(linearise: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], measured: np.ndarray,
                          likelihood: PositionLikelihood, prior: Gaussian, x0=None, *, max_iterations: int = 50,
                          tol: float = 1e-9) -> LaplaceFit:
    """Mode and Gauss–Newton curvature of ``p(x) Π_k p(y_k | x)``.

    Parameters
    ----------
    linearise : callable ``x (d,) -> (positions (M, 3), jacobian (M, 3, d))``
        Predicted positions [mm] and their Jacobian [mm per unit of x].
    measured : ndarray, shape (M, 3)
        y_k [mm].
    likelihood : PositionLikelihood
        Noise model; its ``cov`` is R [mm²].
    prior : ~kincal.particles.cloud.Gaussian
        ``N(m0, P0)`` on x (d,).
    x0 : array_like, shape (d,), optional
        Start of the iteration (default the prior mean).
    max_iterations : int
    tol : float
        Stop when the largest step is below ``tol`` prior standard deviations.

    Returns
    -------
    LaplaceFit
    """
    measured = np.asarray(measured, dtype=float)
    S = prior.chol  # P0 = S Sᵀ
    whitener = np.linalg.solve(np.linalg.cholesky(likelihood.cov), np.eye(3))  # L_R⁻¹, R = L_R L_Rᵀ
    d = prior.dim
    x = prior.mean.copy() if x0 is None else np.asarray(x0, dtype=float).copy()
    if x.shape != (d,) or not np.all(np.isfinite(x)):
        raise ValueError(f"x0 must be a finite vector of length {d}, got shape {x.shape}")

    def log_posterior(positions, x):
        return float(np.sum(likelihood(measured - positions)) + prior.logpdf(x))

    positions, jacobian = linearise(x)
    current = log_posterior(positions, x)
    converged = False
    iterations = 0
    for iterations in range(1, int(max_iterations) + 1):  # noqa: B007 - the count is reported after the loop
        rw = (measured - positions) @ whitener.T  # (M, 3) whitened residuals
        w = irls_weights(likelihood, np.einsum("mi,mi->m", rw, rw))
        Jw = np.einsum("ij,mjk->mik", whitener, jacobian) @ S  # (M, 3, d): whitened, prior-scaled
        sw = np.sqrt(w)[:, None, None]
        A = (sw * Jw).reshape(-1, d)
        z = np.linalg.solve(S, x - prior.mean)  # prior-scaled offset
        normal = A.T @ A + np.eye(d)
        gradient = A.T @ (np.sqrt(w)[:, None] * rw).ravel() - z
        step_z = np.linalg.solve(normal, gradient)  # normal is symmetric positive definite (≥ I)
        step = S @ step_z
        accepted = False
        for _ in range(30):  # halve until the exact log-posterior does not decrease
            trial = x + step
            trial_positions, trial_jacobian = linearise(trial)
            value = log_posterior(trial_positions, trial)
            if value >= current:
                accepted = True
                break
            step, step_z = 0.5 * step, 0.5 * step_z
        if not accepted:
            converged = True  # no ascent direction left at working precision
            break
        x, positions, jacobian, current = trial, trial_positions, trial_jacobian, value
        if np.max(np.abs(step_z)) < tol:
            converged = True
            break
    # Curvature at the mode.
    rw = (measured - positions) @ whitener.T
    A = np.einsum("ij,mjk->mik", whitener, jacobian) @ S  # (M, 3, d)
    curvature = residual_curvature(likelihood, rw)  # (M, 3, 3)
    normal = np.einsum("mia,mij,mjb->ab", A, curvature, A) + np.eye(d)
    cov = S @ np.linalg.solve(normal, S.T)
    return LaplaceFit(gaussian=Gaussian(x, 0.5 * (cov + cov.T)), mode=x, log_posterior=current,
                      iterations=iterations, converged=converged)
