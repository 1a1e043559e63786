"""Weighted particle clouds: Gaussian reference densities and weighted summaries.

Shapes: particles ``(N, d)``, weights ``(N,)`` normalised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky

from kincal.particles.resampling import effective_sample_size

__all__ = ["Gaussian", "robust_cholesky", "summarize_cloud", "weighted_mean_cov", "weighted_quantiles"]


def robust_cholesky(cov, *, name: str = "covariance", rel_jitter: float = 1e-12) -> np.ndarray:
    """Lower Cholesky factor (d, d) of a symmetric positive semi-definite matrix, symmetrised first.

    A singular or slightly indefinite matrix (a cloud with fewer distinct
    particles than dimensions) falls back to its eigen-decomposition, eigenvalues
    clipped to ``rel_jitter × max eigenvalue``, made triangular by a QR step.
    """
    c = np.asarray(cov, dtype=float)
    if c.ndim != 2 or c.shape[0] != c.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{name} has non-finite entries")
    c = 0.5 * (c + c.T)
    try:
        return cholesky(c, lower=True)
    except np.linalg.LinAlgError:
        pass
    vals, vecs = np.linalg.eigh(c)
    top = max(float(vals.max()), 0.0)
    if top == 0.0:
        raise ValueError(f"{name} is zero: no spread to work with")
    vals = np.clip(vals, rel_jitter * top, None)
    factor = vecs * np.sqrt(vals)  # c ≈ factor factorᵀ
    # Triangularise: factor = L Q  <=>  factorᵀ = Qᵀ Lᵀ (QR of factorᵀ).
    _, r = np.linalg.qr(factor.T)
    lower = r.T
    return lower * np.sign(np.diag(lower))


@dataclass(frozen=True, eq=False)
class Gaussian:
    """A multivariate normal ``N(mean, cov)`` in d dimensions (the initial cloud of a particle method).

    Parameters
    ----------
    mean : ndarray, shape (d,)
    cov : ndarray, shape (d, d)
        Positive (semi-)definite; a singular matrix is regularised (see
        :func:`robust_cholesky`).
    """

    mean: np.ndarray
    cov: np.ndarray

    def __post_init__(self):
        mean = np.atleast_1d(np.asarray(self.mean, dtype=float))
        cov = np.asarray(self.cov, dtype=float)
        if cov.ndim == 0:
            cov = float(cov) * np.eye(mean.size)
        elif cov.ndim == 1:
            cov = np.diag(cov)
        if mean.ndim != 1 or cov.shape != (mean.size, mean.size):
            raise ValueError(f"Gaussian needs mean (d,) and cov (d, d), got {mean.shape} and {cov.shape}")
        if not np.all(np.isfinite(mean)):
            raise ValueError("Gaussian mean has non-finite entries")
        chol = robust_cholesky(cov)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", 0.5 * (cov + cov.T))
        object.__setattr__(self, "_chol", chol)
        # L⁻¹, formed once: whitening a cloud is then one matrix product (cheaper than a solve per call).
        object.__setattr__(self, "_whitener", np.linalg.solve(chol, np.eye(mean.size)))
        log_det = 2.0 * np.sum(np.log(np.diag(chol)))
        object.__setattr__(self, "_log_norm", -0.5 * (mean.size * np.log(2.0 * np.pi) + log_det))

    @property
    def dim(self) -> int:
        return self.mean.size

    @property
    def chol(self) -> np.ndarray:
        """Lower Cholesky factor of the covariance, shape (d, d)."""
        return self._chol

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n draws, shape (n, d)."""
        return self.mean + rng.standard_normal((int(n), self.dim)) @ self._chol.T

    def logpdf(self, x) -> np.ndarray:
        """Log-density at points (..., d), shape (...)."""
        x = np.asarray(x, dtype=float)
        diff = (x - self.mean).reshape(-1, self.dim)
        z = diff @ self._whitener.T  # (K, d): L⁻¹ (x − mean) for every point
        return (self._log_norm - 0.5 * np.einsum("ki,ki->k", z, z)).reshape(x.shape[:-1])


def weighted_mean_cov(particles, weights) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean ``Σ_i w_i x_i`` (d,) (III.22) and covariance ``Σ_i w_i (x_i − m)(x_i − m)ᵀ`` (d, d)
    (plug-in, symmetrised) of particles (N, d) with normalised weights (N,)."""
    x = np.asarray(particles, dtype=float)
    w = np.asarray(weights, dtype=float)
    mean = w @ x
    diff = x - mean
    cov = (diff * w[:, None]).T @ diff
    return mean, 0.5 * (cov + cov.T)


def weighted_quantiles(particles, weights, probabilities) -> np.ndarray:
    """Per-dimension weighted quantiles (k, d) of particles (N, d), weights (N,), at probabilities (k,).

    The weighted distribution function is interpolated at the midpoint of each
    particle's weight (the "Hazen" rule: ``numpy.quantile(..., method="hazen")`` for equal weights).
    """
    x = np.asarray(particles, dtype=float)
    w = np.asarray(weights, dtype=float)
    probs = np.atleast_1d(np.asarray(probabilities, dtype=float))
    order = np.argsort(x, axis=0, kind="stable")
    out = np.empty((probs.size, x.shape[1]))
    for j in range(x.shape[1]):  # loop over parameters (d of them), not particles
        xs = x[order[:, j], j]
        ws = w[order[:, j]]
        cdf = np.cumsum(ws) - 0.5 * ws
        out[:, j] = np.interp(probs, cdf, xs)
    return out


def summarize_cloud(particles, weights, *, credible_level: float = 0.95) -> dict:
    """``mean`` (d,), ``cov`` (d, d), equal-tailed ``lower``, ``median``, ``upper`` (d,), ``level`` and ``ess``
    of a weighted cloud."""
    if not 0.0 < credible_level < 1.0:
        raise ValueError(f"credible_level must be in (0, 1), got {credible_level}")
    mean, cov = weighted_mean_cov(particles, weights)
    tail = 0.5 * (1.0 - credible_level)
    lower, median, upper = weighted_quantiles(particles, weights, [tail, 0.5, 1.0 - tail])
    return dict(mean=mean, cov=cov, lower=lower, median=median, upper=upper, level=float(credible_level),
                ess=effective_sample_size(weights))
