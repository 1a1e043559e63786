"""Weighted mean and per-dimension variance of a particle cloud, (III.22), in one compiled pass.

The bootstrap filter's per-step summaries: :func:`weighted_moments` (numba,
under the compiled kernel) computes the two-pass formulas of
:func:`weighted_moments_numpy` (``m = Σ w_i x_i``, ``v = Σ w_i (x_i − m)²``)
without the (N, d) temporary, equal to rounding (sums in another order): 0.1
against 0.29 ms a step for N = 10⁴, d = 24, about 6 % of the filter.
"""

from __future__ import annotations

import importlib.util

import numpy as np

__all__ = ["AVAILABLE", "weighted_moments", "weighted_moments_numpy"]

#: numba is installed (imported and compiled at the first call of :func:`weighted_moments`).
AVAILABLE = importlib.util.find_spec("numba") is not None


def weighted_moments_numpy(x: np.ndarray, w: np.ndarray, mean: np.ndarray, var: np.ndarray, scratch=None) -> None:
    """Weighted mean and variance (d,) of particles ``x`` (N, d), weights ``w`` (N,), into ``mean`` and ``var``."""
    scratch = np.empty_like(x) if scratch is None else scratch
    mean[...] = w @ x
    np.subtract(x, mean, out=scratch)
    var[...] = w @ np.square(scratch, out=scratch)


def _kernel(x, w, mean, var):
    n, d = x.shape
    for j in range(d):
        mean[j] = 0.0
        var[j] = 0.0
    for i in range(n):
        wi = w[i]
        for j in range(d):
            mean[j] += wi * x[i, j]
    for i in range(n):
        wi = w[i]
        for j in range(d):
            t = x[i, j] - mean[j]
            var[j] += wi * (t * t)


_COMPILED = []


def weighted_moments(x: np.ndarray, w: np.ndarray, mean: np.ndarray, var: np.ndarray) -> None:
    """:func:`weighted_moments_numpy` by one compiled loop (float64 arrays; numpy without numba)."""
    if not AVAILABLE:
        weighted_moments_numpy(x, w, mean, var)
        return
    if not _COMPILED:  # deferred: importing kincal.particles does not import numba
        import numba

        _COMPILED.append(numba.njit(cache=True, fastmath=False)(_kernel))
    _COMPILED[0](x, w, mean, var)
