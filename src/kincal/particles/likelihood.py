"""Log-likelihoods of SMR position residuals, batched over particles and poses.

A residual is ``r = M_k − Y_k^i = measured_k − K(X_N + X^i)_k`` [mm], the
difference between the measured position error and the one a particle
predicts, (III.19)–(III.20).  Every function takes residuals of shape
``(..., 3)`` — e.g. ``(N, 3)`` for N particles at one pose or ``(N, M, 3)`` for
N particles at M poses — and returns the log-density of each 3-vector,
shape ``(...)``, in ``log(mm⁻³)``.

Three noise models:

* ``"gaussian"`` — ``N(0, R)``, the memoir's weight (III.20) with its
  normalising constant (the memoir prints ``(2π|R|)^{-1/2}``; the density of a
  3-vector has ``(2π)^{-3/2} |R|^{-1/2}``, which only matters for the evidence,
  not for the normalised weights (III.21));
* ``"student-t"`` — multivariate Student t with ``dof`` degrees of freedom and
  scale matrix ``R`` (heavy tails; covariance ``dof/(dof−2) R`` for dof > 2);
* ``"outliers"`` — the mixture ``(1 − ε) N(0, R) + ε N(0, s² R)``: a fraction
  ε of gross errors s times wider than the nominal noise.

All are computed with a Cholesky factor of ``R`` (no inverse) and, for the
mixture, ``logaddexp``, so they stay finite for residuals many thousands of
standard deviations away (σ = 1e-6 mm with mm-sized residuals).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.special import gammaln

__all__ = [
    "LIKELIHOODS",
    "PositionLikelihood",
    "as_covariance3",
    "gaussian_log_likelihood",
    "outlier_log_likelihood",
    "student_t_log_likelihood",
]

#: Names accepted by :class:`PositionLikelihood` (the ``likelihood`` option).
LIKELIHOODS = ("gaussian", "student-t", "outliers")


def as_covariance3(cov, *, name: str = "R") -> np.ndarray:
    """A 3x3 symmetric positive-definite matrix [mm²] from a scalar variance, 3 variances or a 3x3 matrix."""
    c = np.asarray(cov, dtype=float)
    if c.ndim == 0:
        c = float(c) * np.eye(3)
    elif c.shape == (3,):
        c = np.diag(c)
    if c.shape != (3, 3):
        raise ValueError(f"{name} must be a variance, 3 variances or a 3x3 matrix [mm²], got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{name} has non-finite entries")
    c = 0.5 * (c + c.T)
    try:
        cholesky(c, lower=True)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite, got eigenvalues {np.linalg.eigvalsh(c)}") from None
    return c


def _whitener(chol: np.ndarray) -> np.ndarray:
    """``L⁻¹`` for ``R = L Lᵀ`` (3x3, one triangular solve), so that ``rᵀR⁻¹r = |L⁻¹ r|²``."""
    return solve_triangular(chol, np.eye(3), lower=True)


def _mahalanobis2(residuals: np.ndarray, whitener: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis norms ``rᵀ R⁻¹ r = |L⁻¹ r|²`` of residuals (..., 3)."""
    r = np.asarray(residuals, dtype=float)
    if r.shape[-1:] != (3,):
        raise ValueError(f"residuals must have shape (..., 3) [mm], got {r.shape}")
    z = r.reshape(-1, 3) @ whitener.T  # (K, 3): whitened residuals
    return np.einsum("ki,ki->k", z, z).reshape(r.shape[:-1])


class _Factor:
    """Cholesky factor, its inverse and log-determinant of a 3x3 covariance, computed once."""

    def __init__(self, cov, name="R"):
        self.cov = as_covariance3(cov, name=name)
        chol = cholesky(self.cov, lower=True)
        self.whitener = _whitener(chol)
        self.log_det = _log_det(chol)

    def gaussian(self, residuals):
        d2 = _mahalanobis2(residuals, self.whitener)
        return -0.5 * d2 - 0.5 * (3.0 * np.log(2.0 * np.pi) + self.log_det)

    def student_t(self, residuals, dof):
        d2 = _mahalanobis2(residuals, self.whitener)
        const = gammaln(0.5 * (dof + 3.0)) - gammaln(0.5 * dof) - 1.5 * np.log(dof * np.pi) - 0.5 * self.log_det
        return const - 0.5 * (dof + 3.0) * np.log1p(d2 / dof)

    def outliers(self, residuals, eps, s):
        d2 = _mahalanobis2(residuals, self.whitener)
        base = -0.5 * (3.0 * np.log(2.0 * np.pi) + self.log_det)
        inlier = base - 0.5 * d2
        if eps == 0.0:
            return inlier
        outlier = base - 3.0 * np.log(s) - 0.5 * d2 / (s * s)
        return np.logaddexp(np.log1p(-eps) + inlier, np.log(eps) + outlier)


def _log_det(chol: np.ndarray) -> float:
    return float(2.0 * np.sum(np.log(np.diag(chol))))


def gaussian_log_likelihood(residuals, cov) -> np.ndarray:
    """Gaussian log-density of position residuals, the log of (III.20).

    Parameters
    ----------
    residuals : array_like, shape (..., 3)
        ``M_k − Y_k^i`` [mm].
    cov : float, array_like (3,) or (3, 3)
        Noise covariance R [mm²] (the memoir: ``1e-4 I3``).

    Returns
    -------
    log_density : ndarray, shape (...)
        ``−½ rᵀR⁻¹r − ½ log|2πR|``.
    """
    return _Factor(cov).gaussian(residuals)


def student_t_log_likelihood(residuals, scale, dof: float) -> np.ndarray:
    """Multivariate Student-t log-density (dimension 3) of position residuals.

    Parameters
    ----------
    residuals : array_like, shape (..., 3)
        [mm].
    scale : float, array_like (3,) or (3, 3)
        Scale matrix Σ [mm²] (covariance ``dof/(dof−2) Σ`` when dof > 2).
    dof : float
        Degrees of freedom ν > 0; ν → ∞ gives the Gaussian.

    Returns
    -------
    log_density : ndarray, shape (...)
        ``log Γ((ν+3)/2) − log Γ(ν/2) − 3/2 log(νπ) − ½ log|Σ| − (ν+3)/2 log(1 + rᵀΣ⁻¹r/ν)``.
    """
    dof = float(dof)
    if not dof > 0 or not np.isfinite(dof):
        raise ValueError(f"dof must be a positive finite number, got {dof}")
    return _Factor(scale, name="scale").student_t(residuals, dof)


def outlier_log_likelihood(residuals, cov, outlier_fraction: float, outlier_scale: float) -> np.ndarray:
    """Log-density of the Gaussian-with-outliers mixture ``(1−ε) N(0, R) + ε N(0, s² R)``.

    Parameters
    ----------
    residuals : array_like, shape (..., 3)
        [mm].
    cov : float, array_like (3,) or (3, 3)
        Nominal noise covariance R [mm²].
    outlier_fraction : float
        ε in [0, 1).
    outlier_scale : float
        s > 1: outliers have standard deviations s times the nominal ones.

    Returns
    -------
    log_density : ndarray, shape (...)
    """
    eps, s = float(outlier_fraction), float(outlier_scale)
    if not 0.0 <= eps < 1.0:
        raise ValueError(f"outlier_fraction must be in [0, 1), got {eps}")
    if not s > 0 or not np.isfinite(s):
        raise ValueError(f"outlier_scale must be positive and finite, got {s}")
    return _Factor(cov).outliers(residuals, eps, s)


@dataclass(frozen=True, eq=False)
class PositionLikelihood:
    """A position-noise model: ``like(residuals (..., 3)) -> log-density (...)``.

    Parameters
    ----------
    kind : {"gaussian", "student-t", "outliers"}
    cov : float, array_like (3,) or (3, 3)
        R [mm²]: the covariance (Gaussian), the scale matrix (Student t) or
        the inlier covariance (outliers).  Default ``1e-4`` (the memoir's
        ``R = 1e-4 I3``, σ = 0.01 mm).
    dof : float
        Student-t degrees of freedom.
    outlier_fraction, outlier_scale : float
        ε and s of the outlier mixture.
    """

    kind: str = "gaussian"
    cov: np.ndarray = field(default=1e-4)
    dof: float = 4.0
    outlier_fraction: float = 0.05
    outlier_scale: float = 100.0

    def __post_init__(self):
        if self.kind not in LIKELIHOODS:
            raise ValueError(f"unknown likelihood {self.kind!r}; choose from {', '.join(LIKELIHOODS)}")
        factor = _Factor(self.cov)
        object.__setattr__(self, "cov", factor.cov)
        object.__setattr__(self, "_factor", factor)
        dof, eps, s = float(self.dof), float(self.outlier_fraction), float(self.outlier_scale)
        if self.kind == "student-t" and not (dof > 0 and np.isfinite(dof)):
            raise ValueError(f"dof must be a positive finite number, got {self.dof}")
        if self.kind == "outliers":
            if not 0.0 <= eps < 1.0:
                raise ValueError(f"outlier_fraction must be in [0, 1), got {eps}")
            if not (s > 0 and np.isfinite(s)):
                raise ValueError(f"outlier_scale must be positive and finite, got {s}")

    def __call__(self, residuals) -> np.ndarray:
        """Log-density of each residual 3-vector, shape ``residuals.shape[:-1]``."""
        if self.kind == "gaussian":
            return self._factor.gaussian(residuals)
        if self.kind == "student-t":
            return self._factor.student_t(residuals, float(self.dof))
        return self._factor.outliers(residuals, float(self.outlier_fraction), float(self.outlier_scale))

    def describe(self) -> dict:
        """JSON-ready description of the noise model."""
        out = {"kind": self.kind, "cov_mm2": self.cov.tolist()}
        if self.kind == "student-t":
            out["dof"] = self.dof
        if self.kind == "outliers":
            out.update(outlier_fraction=self.outlier_fraction, outlier_scale=self.outlier_scale)
        return out
