"""Small worked examples of Chapter II for the chapter notebook (no robots).

* :func:`constant_velocity` — the KF (II.1)–(II.8) tracking a 1-D
  constant-velocity target from noisy positions.
* :func:`polar_to_cartesian` — a Gaussian pushed through a nonlinear map:
  the EKF linearisation, the unscented transform (II.24)–(II.33) and a Monte
  Carlo reference, side by side.
"""

from __future__ import annotations

import numpy as np

from kincal.kalman.linear import kf_predict, kf_update
from kincal.kalman.ukf import sigma_points, unscented_moments, unscented_weights


def constant_velocity(rng: np.random.Generator, n_steps: int = 50, dt: float = 1.0, q: float = 0.01,
                      r: float = 1.0) -> dict:
    """Simulate and filter a 1-D constant-velocity target, (II.1)–(II.8).

    State ``[position, velocity]``, ``F = [[1, dt], [0, 1]]``, white-acceleration
    process noise of intensity ``q``, position measured with variance ``r``.

    Returns
    -------
    dict of ndarray
        ``truth`` (n, 2), ``z`` (n,), ``estimate`` (n, 2), ``std`` (n, 2),
        ``nis`` (n,), ``time`` (n,).
    """
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    H = np.array([[1.0, 0.0]])
    R = np.array([[r]])
    truth = np.zeros((n_steps, 2))
    state = np.array([0.0, 1.0])
    chol_q = np.linalg.cholesky(Q)
    for k in range(n_steps):
        state = F @ state + chol_q @ rng.normal(size=2)
        truth[k] = state
    z = truth[:, 0] + rng.normal(0.0, np.sqrt(r), n_steps)
    x, P = np.array([0.0, 0.0]), np.diag([10.0, 10.0])
    estimate, std, nis = np.zeros((n_steps, 2)), np.zeros((n_steps, 2)), np.zeros(n_steps)
    for k in range(n_steps):
        x, P = kf_predict(x, P, F, Q)
        update = kf_update(x, P, z[k : k + 1], H, R)
        x, P = update.x, update.P
        estimate[k], std[k], nis[k] = x, np.sqrt(np.diag(P)), update.nis
    return {"truth": truth, "z": z, "estimate": estimate, "std": std, "nis": nis, "time": dt * np.arange(1, n_steps + 1)}


def _polar(x):
    r, angle = x[..., 0], x[..., 1]
    return np.stack([r * np.cos(angle), r * np.sin(angle)], axis=-1)


def polar_to_cartesian(rng: np.random.Generator, mean=(1.0, np.pi / 2), std=(0.02, 0.35), *, alpha: float = 1.0,
                       beta: float = 2.0, kappa: float = 1.0, n_monte_carlo: int = 20000) -> dict:
    """Propagate a Gaussian in (range [m], bearing [rad]) to Cartesian coordinates.

    Returns
    -------
    dict
        ``points`` (2L+1, 2) sigma points and ``transformed`` images,
        ``weights`` (UnscentedWeights), ``ukf_mean``/``ukf_cov``,
        ``ekf_mean``/``ekf_cov`` (first-order linearisation), ``mc_mean``/
        ``mc_cov`` and ``samples`` (a 2000-sample subset of the Monte Carlo
        images, for plotting).
    """
    mean = np.asarray(mean, dtype=float)
    P = np.diag(np.asarray(std, dtype=float) ** 2)
    w = unscented_weights(2, alpha=alpha, beta=beta, kappa=kappa)
    points = sigma_points(mean, P, w.lam)
    images = _polar(points)
    ukf_mean, ukf_cov, _ = unscented_moments(images, w)
    r, a = mean
    J = np.array([[np.cos(a), -r * np.sin(a)], [np.sin(a), r * np.cos(a)]])
    samples = _polar(rng.multivariate_normal(mean, P, size=n_monte_carlo))
    return {
        "points": points, "transformed": images, "weights": w, "prior_mean": mean, "prior_cov": P,
        "ukf_mean": ukf_mean, "ukf_cov": ukf_cov,
        "ekf_mean": _polar(mean), "ekf_cov": J @ P @ J.T,
        "mc_mean": samples.mean(axis=0), "mc_cov": np.cov(samples.T), "samples": samples[:2000],
    }
