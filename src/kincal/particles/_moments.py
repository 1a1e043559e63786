"""Weighted mean and per-dimension variance of a particle cloud in one compiled call (numba).

:func:`kincal.particles.bootstrap_filter` records its summaries (III.22) with
:func:`weighted_moments` under the compiled kernel (the default,
:mod:`kincal.model.kinematics`): the same two-pass formulas as the numpy reference
:func:`weighted_moments_numpy` (``m = Σ w_i x_i``, ``v = Σ w_i (x_i − m)²``)
without its (N, d) temporary — equal to rounding (sums in another order), not
bit for bit.  Without numba it is the numpy computation itself.
"""

from __future__ import annotations

import numpy as np

import importlib.util

__all__ = ["AVAILABLE", "weighted_moments", "weighted_moments_numpy"]

#: numba is installed (optional; imported and compiled at the first call of :func:`weighted_moments`).
AVAILABLE = importlib.util.find_spec("numba") is not None


def weighted_moments_numpy(x: np.ndarray, w: np.ndarray, mean: np.ndarray, var: np.ndarray, scratch=None) -> None:
    """The default path's summaries into ``mean`` and ``var`` (d,): BLAS products, one (N, d) scratch."""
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


def _compiled_kernel():
    if not _COMPILED:  # deferred: importing kincal.particles does not import numba
        import numba

        _COMPILED.append(numba.njit(cache=True, fastmath=False)(_kernel))
    return _COMPILED[0]


def weighted_moments(x: np.ndarray, w: np.ndarray, mean: np.ndarray, var: np.ndarray) -> None:
    """Weighted mean and variance of a cloud, written into ``mean`` and ``var``.

    Parameters
    ----------
    x : ndarray, shape (N, d), float64
        Particles.
    w : ndarray, shape (N,)
        Normalised weights.
    mean, var : ndarray, shape (d,), float64
        Outputs: ``Σ_i w_i x_i`` and ``Σ_i w_i (x_i − mean)²`` [units of x, and their squares].
    """
    if not AVAILABLE:
        weighted_moments_numpy(x, w, mean, var)
        return
    _compiled_kernel()(x, w, mean, var)
