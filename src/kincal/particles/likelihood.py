"""Log-likelihoods of SMR position residuals, batched over particles and poses.

A residual is ``r = M_k − Y_k^i = measured_k − K(X_N + X^i)_k`` [mm], (III.19)–(III.20).
:class:`PositionLikelihood` takes residuals ``(..., 3)`` — ``(N, 3)`` for N
particles at one pose, ``(N, M, 3)`` at M poses — and returns the log-density of
each 3-vector, shape ``(...)`` [log mm⁻³], under one of three noise models:

* ``"gaussian"`` — ``N(0, R)``: ``−½ rᵀR⁻¹r − ½ log|2πR|``, the memoir's weight
  (III.20) with the normalising constant of a 3-vector (the memoir prints
  ``(2π|R|)^{-1/2}``, which only matters for the evidence, not for (III.21));
* ``"student-t"`` — multivariate Student t, ``dof`` ν and scale matrix R (heavy tails;
  covariance ``ν/(ν−2) R``): ``log Γ((ν+3)/2) − log Γ(ν/2) − 3/2 log(νπ) − ½ log|R|
  − (ν+3)/2 log(1 + rᵀR⁻¹r/ν)``;
* ``"outliers"`` — the mixture ``(1 − ε) N(0, R) + ε N(0, s² R)``.

All go through a Cholesky factor of R (no inverse) and, for the mixture,
``logaddexp``, so they stay finite for residuals thousands of σ away (σ = 1e-6 mm).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.special import gammaln

from kincal.kalman.linear import check_covariance, symmetrise

__all__ = ["LIKELIHOODS", "PositionLikelihood", "as_covariance3"]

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
    return check_covariance(symmetrise(c), 3, name)


@dataclass(frozen=True, eq=False)
class PositionLikelihood:
    """A position-noise model: ``like(residuals (..., 3)) -> log-density (...)``.

    Parameters
    ----------
    kind : {"gaussian", "student-t", "outliers"}
    cov : float, array_like (3,) or (3, 3)
        R [mm²]: the covariance (Gaussian), the scale matrix (Student t) or the
        inlier covariance (outliers).  Default ``1e-4``, the memoir's ``R = 1e-4 I3``.
    dof : float
        Student-t degrees of freedom ν > 0 (ν → ∞ gives the Gaussian).
    outlier_fraction, outlier_scale : float
        ε in [0, 1) and s > 0 of the outlier mixture.
    """

    kind: str = "gaussian"
    cov: np.ndarray = field(default=1e-4)
    dof: float = 4.0
    outlier_fraction: float = 0.05
    outlier_scale: float = 100.0

    def __post_init__(self):
        if self.kind not in LIKELIHOODS:
            raise ValueError(f"unknown likelihood {self.kind!r}; choose from {', '.join(LIKELIHOODS)}")
        cov = as_covariance3(self.cov)
        chol = cholesky(cov, lower=True)
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "_whitener", solve_triangular(chol, np.eye(3), lower=True))  # rᵀR⁻¹r = |L⁻¹ r|²
        object.__setattr__(self, "_log_det", float(2.0 * np.sum(np.log(np.diag(chol)))))
        dof, eps, s = float(self.dof), float(self.outlier_fraction), float(self.outlier_scale)
        if self.kind == "student-t" and not (dof > 0 and np.isfinite(dof)):
            raise ValueError(f"dof must be a positive finite number, got {self.dof}")
        if self.kind == "outliers":
            if not 0.0 <= eps < 1.0:
                raise ValueError(f"outlier_fraction must be in [0, 1), got {eps}")
            if not (s > 0 and np.isfinite(s)):
                raise ValueError(f"outlier_scale must be positive and finite, got {s}")

    def _mahalanobis2(self, residuals) -> np.ndarray:
        r = np.asarray(residuals, dtype=float)
        if r.shape[-1:] != (3,):
            raise ValueError(f"residuals must have shape (..., 3) [mm], got {r.shape}")
        z = r.reshape(-1, 3) @ self._whitener.T  # (K, 3): whitened residuals
        return np.einsum("ki,ki->k", z, z).reshape(r.shape[:-1])

    def __call__(self, residuals) -> np.ndarray:
        """Log-density of each residual 3-vector, shape ``residuals.shape[:-1]``."""
        d2 = self._mahalanobis2(residuals)
        if self.kind == "student-t":
            dof = float(self.dof)
            const = gammaln(0.5 * (dof + 3.0)) - gammaln(0.5 * dof) - 1.5 * np.log(dof * np.pi) - 0.5 * self._log_det
            return const - 0.5 * (dof + 3.0) * np.log1p(d2 / dof)
        base = -0.5 * (3.0 * np.log(2.0 * np.pi) + self._log_det)
        if self.kind == "gaussian":
            return -0.5 * d2 + base
        eps, s = float(self.outlier_fraction), float(self.outlier_scale)
        inlier = base - 0.5 * d2
        if eps == 0.0:
            return inlier
        outlier = base - 3.0 * np.log(s) - 0.5 * d2 / (s * s)
        return np.logaddexp(np.log1p(-eps) + inlier, np.log(eps) + outlier)

    def describe(self) -> dict:
        """JSON-ready description of the noise model."""
        out = {"kind": self.kind, "cov_mm2": self.cov.tolist()}
        if self.kind == "student-t":
            out["dof"] = self.dof
        if self.kind == "outliers":
            out.update(outlier_fraction=self.outlier_fraction, outlier_scale=self.outlier_scale)
        return out
