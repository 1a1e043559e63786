"""A small linear-Gaussian static problem with a closed-form posterior (shared by the particle tests)."""

from dataclasses import dataclass

import numpy as np


@dataclass
class LinearGaussian:
    """y_k = H_k x + v_k, v_k ~ N(0, σ² I_m), prior x ~ N(m0, P0); exact posterior in closed form."""

    H: np.ndarray  # (K, m, d)
    y: np.ndarray  # (K, m)
    sigma: float
    m0: np.ndarray
    P0: np.ndarray

    @classmethod
    def make(cls, rng, *, d=2, m=1, n_steps=5, sigma=1.0, prior_std=1.0):
        H = rng.normal(size=(n_steps, m, d))
        x_true = prior_std * rng.normal(size=d)
        y = np.einsum("kmd,d->km", H, x_true) + sigma * rng.normal(size=(n_steps, m))
        return cls(H=H, y=y, sigma=float(sigma), m0=np.zeros(d), P0=prior_std**2 * np.eye(d))

    @property
    def posterior(self):
        Hs = self.H.reshape(-1, self.H.shape[-1])
        info = np.linalg.inv(self.P0) + Hs.T @ Hs / self.sigma**2
        cov = np.linalg.inv(info)
        mean = cov @ (np.linalg.solve(self.P0, self.m0) + Hs.T @ self.y.ravel() / self.sigma**2)
        return mean, cov

    def log_likelihood_at(self, k, x):
        r = self.y[k] - x @ self.H[k].T  # (N, m)
        return -0.5 * np.sum(r * r, axis=-1) / self.sigma**2

    def log_likelihood(self, x):
        r = self.y[None] - np.einsum("kmd,nd->nkm", self.H, x)
        return -0.5 * np.sum(r * r, axis=(-1, -2)) / self.sigma**2
