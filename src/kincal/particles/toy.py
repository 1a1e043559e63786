"""A static linear-Gaussian toy problem with a closed-form posterior, for the chapter on particle filters.

``y_k = H_k x + v_k``, ``v_k ~ N(0, σ² I_m)``, prior ``x ~ N(0, s² I_d)``: the
exact posterior is Gaussian, so every particle method can be checked against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve

__all__ = ["LinearGaussianProblem"]


@dataclass(frozen=True, eq=False)
class LinearGaussianProblem:
    """Measurements ``y (K, m)`` of a static ``x (d,)`` through ``H (K, m, d)`` with noise σ."""

    H: np.ndarray
    y: np.ndarray
    sigma: float
    prior_std: float
    x_true: np.ndarray

    @classmethod
    def simulate(cls, rng: np.random.Generator, *, d: int = 2, m: int = 1, n_steps: int = 50, sigma: float = 0.1,
                 prior_std: float = 1.0) -> "LinearGaussianProblem":
        """Draw H ~ N(0, 1), x from the prior and y = H x + noise."""
        H = rng.normal(size=(n_steps, m, d))
        x = prior_std * rng.normal(size=d)
        y = np.einsum("kmd,d->km", H, x) + sigma * rng.normal(size=(n_steps, m))
        return cls(H=H, y=y, sigma=float(sigma), prior_std=float(prior_std), x_true=x)

    @property
    def dim(self) -> int:
        return self.H.shape[-1]

    def posterior(self, n_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact posterior mean (d,) and covariance (d, d) after the first ``n_steps`` measurements."""
        k = self.H.shape[0] if n_steps is None else int(n_steps)
        Hs = self.H[:k].reshape(-1, self.dim)
        info = np.eye(self.dim) / self.prior_std**2 + Hs.T @ Hs / self.sigma**2
        factor = cho_factor(info, lower=True)
        cov = cho_solve(factor, np.eye(self.dim))
        return cho_solve(factor, Hs.T @ self.y[:k].ravel() / self.sigma**2), 0.5 * (cov + cov.T)

    def log_likelihood_at(self, k: int, x) -> np.ndarray:
        """log p(y_k | x) up to a constant, for particles (N, d) -> (N,)."""
        r = self.y[k] - np.asarray(x) @ self.H[k].T
        return -0.5 * np.sum(r * r, axis=-1) / self.sigma**2

    def log_likelihood(self, x) -> np.ndarray:
        """Σ_k log p(y_k | x) up to a constant, (N, d) -> (N,)."""
        r = self.y[None] - np.einsum("kmd,nd->nkm", self.H, np.asarray(x))
        return -0.5 * np.sum(r * r, axis=(-1, -2)) / self.sigma**2
