"""The sequential (bootstrap) particle filter for parameters, as in the memoir (III.14)–(III.22).

The unknown parameter vector is treated as a state with random-walk dynamics
``X_k = X_{k−1} + U_k`` (III.14)/(III.18), one step per measurement.  At step
k every particle is propagated, weighted by the likelihood of measurement k
(III.20), the weights are normalised (III.21), the weighted mean is the
estimate (III.22), and the cloud is resampled (Gordon, Salmond & Smith 1993).

With ``U_k = 0`` the filter targets the static posterior ``p(X | y_1..y_K)``
exactly in the limit N → ∞, but with finite N each resampling step discards
particles and nothing creates new ones, so the cloud *collapses* onto a few
distinct values as measurements accumulate (sample impoverishment).  With
``U_k ≠ 0`` the cloud stays diverse but the filter then estimates a
parameter that drifts, and its spread reflects the artificial noise ``U``
rather than the posterior of a fixed parameter (Liu & West 2001 discuss
both effects).  This module implements the filter faithfully and records
the diagnostics that show it: effective sample size and the number of
distinct particles surviving each resampling.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from kincal.model.kinematics import active_kernel
from kincal.particles import _draws, _moments
from kincal.particles.cloud import robust_cholesky
from kincal.particles.resampling import get_resampler, normalize_log_weights

__all__ = ["DRAWS", "FilterRun", "ParticleCollapseWarning", "bootstrap_filter"]

#: Sources of the random-walk noise (the ``draws`` option of :func:`bootstrap_filter`).
DRAWS = ("generator", "counter")


class ParticleCollapseWarning(UserWarning):
    """The particle cloud has collapsed onto a handful of distinct particles."""


@dataclass(eq=False)
class FilterRun:
    """Output of :func:`bootstrap_filter`.

    Attributes
    ----------
    particles : ndarray, shape (N, d)
        The cloud after the last measurement, before its final resampling.
    weights : ndarray, shape (N,)
        Their normalised weights (III.21).
    mean, variance : ndarray, shape (K, d)
        Weighted mean (III.22) and per-dimension variance after each step.
    ess : ndarray, shape (K,)
        Effective sample size of the weights after each update.
    n_distinct : ndarray of int, shape (K,)
        Distinct particles in the cloud after each step (after resampling when
        it happens): particles that share an ancestor through resampling, with
        no propagation noise since, count once.
    resampled : ndarray of bool, shape (K,)
    log_evidence : float
        Estimate of ``log p(y_1..y_K)`` (sum of log mean incremental weights).
    collapse_threshold : int
        A step where ``n_distinct`` or ``ess`` is at or below this collapsed.
    """

    particles: np.ndarray
    weights: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    ess: np.ndarray
    n_distinct: np.ndarray
    resampled: np.ndarray
    log_evidence: float
    collapse_threshold: int
    extra: dict = field(default_factory=dict)

    @property
    def collapsed_steps(self) -> np.ndarray:
        """Indexes of the steps where the cloud collapsed."""
        return np.flatnonzero((self.n_distinct <= self.collapse_threshold) | (self.ess <= self.collapse_threshold))

    @property
    def collapsed(self) -> bool:
        return bool(self.collapsed_steps.size)


def _noise_factor(process_cov, d: int):
    """Random-walk noise generator factor: None, a std vector (d,) or a Cholesky factor (d, d)."""
    if process_cov is None:
        return None
    q = np.asarray(process_cov, dtype=float)
    if q.ndim == 0:
        q = float(q) * np.ones(d)
    if q.ndim == 1:
        if q.shape != (d,):
            raise ValueError(f"process_cov must have {d} variances, got shape {q.shape}")
        if np.any(q < 0) or not np.all(np.isfinite(q)):
            raise ValueError("process_cov variances must be finite and non-negative")
        return None if not np.any(q) else np.sqrt(q)
    if q.shape != (d, d):
        raise ValueError(f"process_cov must be a scalar, ({d},) or ({d}, {d}), got {q.shape}")
    if not np.any(q):
        return None
    if np.count_nonzero(q - np.diag(np.diag(q))) == 0:
        return _noise_factor(np.diag(q), d)
    return robust_cholesky(q, name="process_cov")


def bootstrap_filter(
    log_likelihood: Callable[[int, np.ndarray], np.ndarray],
    n_steps: int,
    initial_particles,
    rng: np.random.Generator,
    *,
    process_cov=None,
    resampling: str = "systematic",
    resample_threshold: float = 1.0,
    collapse_fraction: float = 0.01,
    warn: bool = True,
    draws: str = "generator",
) -> FilterRun:
    """Run the memoir's sequential particle filter over ``n_steps`` measurements.

    For ``k = 0 … n_steps−1``:

    1. propagate ``X_k^i = X_{k−1}^i + U_k^i``, ``U ~ N(0, process_cov)`` (III.18);
    2. log-weight ``log W_k^i = log Ŵ_{k−1}^i + log p(y_k | X_k^i)`` (III.20);
    3. normalise with log-sum-exp (III.21);
    4. record the weighted mean (III.22), variance, ESS;
    5. resample if ``ESS ≤ resample_threshold · N`` (1.0: every step, as the
       memoir).  The last resampling is only used to count the survivors: the
       returned cloud is the weighted one before it, which summarises the
       posterior with less Monte Carlo noise.

    Parameters
    ----------
    log_likelihood : callable ``(k, particles (N, d)) -> (N,)``
        Log-likelihood of measurement k for every particle.  The particles
        array belongs to the filter, which updates it in place at the next
        steps: copy it to keep it.
    n_steps : int
        Number of measurements K.
    initial_particles : ndarray, shape (N, d)
        Draws from the initial distribution ``p(X_0)``.
    rng : numpy.random.Generator
        The only randomness (propagation noise and resampling).
    process_cov : None, float, ndarray (d,) or (d, d)
        Covariance of ``U_k`` per step [units², mm² and rad²]; ``None`` or 0:
        no propagation noise (the static-parameter filter).
    resampling : {"systematic", "stratified", "multinomial", "residual"}
    resample_threshold : float in [0, 1]
        Resample when ``ESS ≤ threshold · N``; 1 resamples every step, 0 never
        (sequential importance sampling).
    collapse_fraction : float
        A step collapses when at most ``max(1, collapse_fraction · N)`` distinct
        particles survive its resampling, or its ESS is that low.
    warn : bool
        Emit a :class:`ParticleCollapseWarning` if any step collapsed.
    draws : {"generator", "counter"}
        Source of the random-walk noise ``U`` (resampling always uses ``rng``):

        * ``"generator"`` (default) — ``rng.standard_normal``, one (N, d)
          block per step: the stream of earlier kincal versions, so fixed
          seeds give the same numbers as before;
        * ``"counter"`` — a counter-based stream (SplitMix64 words, ziggurat
          normals; ``kincal.particles._draws``) keyed by one 64-bit word
          drawn from ``rng`` at the start: coordinate j of particle i at step
          k is element ``(k N + i) d + j``.  With numba installed it is
          computed by a compiled kernel and added to the particles in place
          (0.6 ms a step for N = 10⁴, d = 24, against 2.5–3.3 ms for
          ``"generator"``); without numba, by the numpy reference
          implementation (the same numbers, slower).  The same seed gives the
          same run whatever the number of threads, but a different run from
          ``"generator"`` (another sample of the same filter).

        Under the compiled kernel (the default; :mod:`kincal.model.kinematics`) the
        weighted mean and variance are computed by a compiled loop
        (``kincal.particles._moments``; equal to rounding).

    Returns
    -------
    FilterRun
    """
    x = np.array(initial_particles, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"initial_particles must have shape (N >= 2, d), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("initial_particles has non-finite values")
    n, d = x.shape
    n_steps = int(n_steps)
    if n_steps < 1:
        raise ValueError(f"n_steps must be at least 1, got {n_steps}")
    if not 0.0 <= resample_threshold <= 1.0:
        raise ValueError(f"resample_threshold must be in [0, 1], got {resample_threshold}")
    resample = get_resampler(resampling)
    if draws not in DRAWS:
        raise ValueError(f"unknown draws {draws!r}; choose from {', '.join(DRAWS)}")
    noise = _noise_factor(process_cov, d)
    if noise is not None and draws == "counter":
        _draws.check_range(0, n_steps * n * d)
        key = int(rng.integers(0, 2**64, dtype=np.uint64))  # the stream's key: rng stays the only randomness
    threshold = max(1, int(np.floor(collapse_fraction * n)))

    log_w = np.full(n, -np.log(n))
    ids = np.arange(n)  # identity of each particle's value, to count distinct ones
    means = np.empty((n_steps, d))
    variances = np.empty((n_steps, d))
    ess = np.empty(n_steps)
    n_distinct = np.empty(n_steps, dtype=np.int64)
    resampled = np.zeros(n_steps, dtype=bool)
    log_evidence = 0.0
    fused = noise is not None and draws == "counter" and noise.ndim == 1  # compiled, in place, no draw buffer
    # Reused buffers: the same draws, no fresh megabytes per step.
    u = np.empty((n, d)) if noise is not None and not fused else None
    compiled_moments = active_kernel() == "numba"  # the kernel chosen once (kincal.model.kinematics.use_kernel)
    scratch = None if compiled_moments else np.empty((n, d))
    spare = np.empty((n, d))  # the resampled cloud is gathered into it, then the two arrays swap
    moved = False  # x was resampled and propagated in one pass at the end of the previous step
    for k in range(n_steps):
        if noise is not None:
            if moved:
                moved = False
            elif fused:
                _draws.add_scaled_normals(x, noise, key, k * n * d)
            else:
                if draws == "counter":
                    u[...] = _draws.normals(key, k * n * d, n * d).reshape(n, d)
                else:
                    rng.standard_normal(out=u)
                if noise.ndim == 1:
                    np.multiply(u, noise, out=u)
                    np.add(x, u, out=x)  # x is the filter's own array (a copy or a gathered cloud)
                else:
                    np.add(x, u @ noise.T, out=x)
            ids = np.arange(n)
        ll = np.asarray(log_likelihood(k, x), dtype=float)
        if ll.shape != (n,):
            raise ValueError(f"log_likelihood returned shape {ll.shape} at step {k}, expected ({n},)")
        w, log_increment = normalize_log_weights(log_w + ll)
        log_evidence += log_increment
        if compiled_moments:  # one compiled pass, equal to rounding
            _moments.weighted_moments(x, w, means[k], variances[k])  # (III.22)
        else:
            _moments.weighted_moments_numpy(x, w, means[k], variances[k], scratch)  # (III.22)
        ess[k] = 1.0 / (w @ w)
        if ess[k] <= resample_threshold * n:
            idx = resample(w, rng)
            resampled[k] = True
            n_distinct[k] = np.count_nonzero(np.bincount(ids[idx], minlength=n))
            if k == n_steps - 1:
                break  # keep the weighted cloud: it summarises the posterior with less noise
            if fused:  # resampling and the next step's random walk in one pass (the same numbers)
                _draws.gather_add_scaled_normals(x, idx, spare, noise, key, (k + 1) * n * d)
                moved = True
            else:
                np.take(x, idx, axis=0, out=spare, mode="clip")  # idx is in range; "raise" would buffer out
            x, spare = spare, x
            ids = ids[idx]
            log_w = np.full(n, -np.log(n))
        else:
            with np.errstate(divide="ignore"):
                log_w = np.log(w)
            n_distinct[k] = np.count_nonzero(np.bincount(ids, minlength=n))
    run = FilterRun(
        particles=x,
        weights=w,
        mean=means,
        variance=variances,
        ess=ess,
        n_distinct=n_distinct,
        resampled=resampled,
        log_evidence=float(log_evidence),
        collapse_threshold=threshold,
    )
    if warn and run.collapsed:
        first = int(run.collapsed_steps[0])
        warnings.warn(
            f"particle cloud collapsed: at most {threshold} distinct particles of {n} at "
            f"{run.collapsed_steps.size} of {n_steps} steps (first at step {first}, minimum "
            f"{int(n_distinct.min())}); the weighted mean and covariance rest on a handful of particles",
            ParticleCollapseWarning,
            stacklevel=2,
        )
    return run
