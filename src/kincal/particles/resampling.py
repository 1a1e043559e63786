"""Resampling schemes and weight bookkeeping for particle methods.

Every resampler is a pure function ``scheme(weights, rng) -> indexes``: N
ancestor indexes for the normalised weights of N particles, ``particles[indexes]``
being the resampled cloud.  All four are unbiased, ``E[N_i] = N w_i``, and differ
in the variance of the copy counts (multinomial > residual > stratified;
systematic usually lowest): Kitagawa (1996), Liu & Chen (1998), Douc, Cappé &
Moulines (2005); the memoir's Figure 18.  Randomness comes only from ``rng``
(filterpy uses the global state, and its ``residual_resample`` computes
``w − floor(N w)`` instead of ``N w − floor(N w)``, which biases it).
:func:`normalize_log_weights` uses log-sum-exp, so likelihoods as sharp as
σ = 1e-6 mm give finite, normalised weights.
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["RESAMPLERS", "check_weights", "effective_sample_size", "get_resampler", "multinomial_resample",
           "normalize_log_weights", "residual_resample", "stratified_resample", "systematic_resample"]


def check_weights(weights) -> np.ndarray:
    """Validate normalised weights and return them as a float array (N,).

    Raises
    ------
    ValueError
        If the weights are not a non-empty 1-d array of finite, non-negative
        numbers summing to 1 (to 1e-8).
    """
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise ValueError(f"weights must be a non-empty 1-d array, got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        bad = int(np.argmax(~np.isfinite(w) | (w < 0)))
        raise ValueError(f"weights must be finite and non-negative; weight {bad} is {w[bad]}")
    total = w.sum()
    if abs(total - 1.0) > 1e-8:
        raise ValueError(f"weights must sum to 1, got {total!r} (normalise them first)")
    return w


def _cumulative(w: np.ndarray) -> np.ndarray:
    """Cumulative sum with the last entry forced to exactly 1 (no round-off overflow)."""
    c = np.cumsum(w)
    c[-1] = 1.0
    return c


def _search(cumulative: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Indexes i with cumulative[i-1] <= u < cumulative[i] (zero-weight particles never chosen).

    ``u`` is clamped below 1: a draw such as ``(N - 1 + u) / N`` can round up to exactly 1.0.
    """
    u = np.minimum(u, np.nextafter(1.0, 0.0))
    merge = _merge()
    if merge is not None and u.size:
        out = np.empty(u.size, dtype=np.intp)
        if merge(cumulative, u, out):  # sorted u: one linear merge, the same indexes as searchsorted
            return out
    return np.searchsorted(cumulative, u, side="right").astype(np.intp)


def _merge_kernel(cumulative, u, out):
    """``out[i] = searchsorted(cumulative, u[i], side="right")`` by one merge; False if u is not sorted."""
    j, n = 0, cumulative.size
    previous = u[0]
    for i in range(u.size):
        v = u[i]
        if v < previous:
            return False
        previous = v
        while j < n and cumulative[j] <= v:
            j += 1
        out[i] = j
    return True


_MERGE = []


def _merge():
    """The compiled merge when numba is already imported, else None: the indexes of searchsorted either way
    (16 against 190 µs for N = 10⁴), and a process that never uses numba never pays its import."""
    if not _MERGE:
        if "numba" not in sys.modules:
            return None
        _MERGE.append(sys.modules["numba"].njit(cache=True)(_merge_kernel))
    return _MERGE[0]


def _points(scheme: str, m: int, rng: np.random.Generator) -> np.ndarray:
    """m sorted points in [0, 1): independent (multinomial), one per stratum, or one shared offset (systematic)."""
    if scheme == "multinomial":
        return np.sort(rng.random(m))
    if scheme == "stratified":
        return (np.arange(m) + rng.random(m)) / m
    if scheme == "systematic":
        return (np.arange(m) + rng.random()) / m
    raise ValueError(f"residual_scheme must be 'multinomial', 'stratified' or 'systematic', got {scheme!r}")


def _resample(scheme: str, weights, rng) -> np.ndarray:
    w = check_weights(weights)
    return _search(_cumulative(w), _points(scheme, w.size, rng))


def multinomial_resample(weights, rng: np.random.Generator) -> np.ndarray:
    """Multinomial resampling: N independent draws from the normalised weights (N,).

    Returns sorted ancestor indexes (N,), ``counts ~ Multinomial(N, w)``.
    """
    return _resample("multinomial", weights, rng)


def stratified_resample(weights, rng: np.random.Generator) -> np.ndarray:
    """Stratified resampling (Kitagawa 1996): one uniform draw in each stratum ``[i/N, (i+1)/N)``.

    Returns sorted ancestor indexes (N,) for normalised weights (N,).
    """
    return _resample("stratified", weights, rng)


def systematic_resample(weights, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling (Kitagawa 1996): one uniform offset shared by all N strata.

    The points ``(i + u) / N``, ``u ~ U[0, 1)``, are compared with the
    cumulative weights: particle i receives ``floor(N w_i)`` or ``ceil(N w_i)``
    copies.  Returns sorted ancestor indexes (N,) for normalised weights (N,).
    """
    return _resample("systematic", weights, rng)


def residual_resample(weights, rng: np.random.Generator, *, residual_scheme: str = "multinomial") -> np.ndarray:
    """Residual resampling (Liu & Chen 1998), unbiased.

    Particle i first receives ``floor(N w_i)`` copies; the ``R = N − Σ floor(N w_i)``
    others are drawn from the residual weights ``(N w_i − floor(N w_i)) / R`` with
    ``residual_scheme`` ({"multinomial", "stratified", "systematic"}), so
    ``E[N_i] = N w_i``.  Returns sorted ancestor indexes (N,).
    """
    w = check_weights(weights)
    n = w.size
    scaled = n * w
    copies = np.floor(scaled).astype(np.intp)
    remaining = n - int(copies.sum())
    if remaining > 0:
        residual = scaled - copies
        u = _points(residual_scheme, remaining, rng)
        copies = copies + np.bincount(_search(_cumulative(residual / residual.sum()), u), minlength=n)
    return np.repeat(np.arange(n), copies)


#: Resampling schemes by name (the ``resampling`` option of the particle methods).
RESAMPLERS = {
    "systematic": systematic_resample,
    "stratified": stratified_resample,
    "multinomial": multinomial_resample,
    "residual": residual_resample,
}


def get_resampler(name: str):
    """The resampling function registered as ``name`` in :data:`RESAMPLERS`."""
    try:
        return RESAMPLERS[name]
    except KeyError:
        raise ValueError(f"unknown resampling scheme {name!r}; choose from {', '.join(RESAMPLERS)}") from None


def effective_sample_size(weights) -> float:
    """Effective sample size ``1 / sum w_i^2`` of normalised weights (Kong, Liu & Wong 1994).

    Equals N for uniform weights and 1 when one particle carries all the mass.
    """
    w = np.asarray(weights, dtype=float)
    return float(1.0 / np.dot(w, w))


def normalize_log_weights(log_weights) -> tuple[np.ndarray, float]:
    """Normalised weights from log-weights, with the log-sum-exp trick (III.21).

    Parameters
    ----------
    log_weights : array_like, shape (N,)
        Unnormalised log-weights; ``-inf`` (zero weight) is allowed, NaN and
        ``+inf`` are not.

    Returns
    -------
    weights : ndarray, shape (N,)
        ``exp(l_i - logsumexp(l))``: finite, non-negative, summing to 1; the
        largest weight is at least ``1/N``.
    log_total : float
        ``log sum_i exp(l_i)``.

    Raises
    ------
    ValueError
        If a log-weight is NaN or ``+inf``, or all are ``-inf`` (zero-sum weights).
    """
    lw = np.asarray(log_weights, dtype=float)
    if lw.ndim != 1 or lw.size == 0:
        raise ValueError(f"log_weights must be a non-empty 1-d array, got shape {lw.shape}")
    m = lw.max()  # NaN if any log-weight is NaN, else +inf if any is +inf: one pass checks both
    if np.isnan(m) or m == np.inf:
        bad = int(np.argmax(np.isnan(lw) | (lw == np.inf)))
        raise ValueError(f"log-weight {bad} is {lw[bad]}: likelihood evaluation failed")
    if m == -np.inf:
        raise ValueError("every log-weight is -inf: all particles have zero likelihood")
    w = np.exp(lw - m)
    s = w.sum()
    return w / s, float(m + np.log(s))
