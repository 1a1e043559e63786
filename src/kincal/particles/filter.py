"""The sequential (bootstrap) particle filter for parameters, as in the memoir (III.14)–(III.22).

The parameter vector is a state with random-walk dynamics ``X_k = X_{k−1} + U_k``
(III.14)/(III.18), one step per measurement: propagate, weight by the
likelihood of measurement k (III.20), normalise (III.21), take the weighted
mean (III.22), resample (Gordon, Salmond & Smith 1993).  With ``U = 0`` each
resampling discards particles and nothing creates new ones, so the cloud
*collapses* onto a few distinct values (sample impoverishment); with ``U ≠ 0``
it stays diverse but estimates a drifting parameter whose spread reflects U
(Liu & West 2001).  The filter records what shows both: the effective sample
size and the distinct particles surviving each step.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from kincal.model.kinematics import active_kernel
from kincal.particles import draws as counter_draws
from kincal.particles.moments import weighted_moments, weighted_moments_numpy
from kincal.particles.cloud import robust_cholesky
from kincal.particles.resampling import effective_sample_size, get_resampler, normalize_log_weights

__all__ = ["FilterRun", "ParticleCollapseWarning", "bootstrap_filter"]


class ParticleCollapseWarning(UserWarning):
    """The particle cloud has collapsed onto a handful of distinct particles."""


@dataclass(eq=False)
class FilterRun:
    """Output of :func:`bootstrap_filter`.

    Attributes
    ----------
    particles, weights : ndarray, shape (N, d) and (N,)
        The cloud after the last measurement, before its final resampling, and its weights (III.21).
    mean, variance : ndarray, shape (K, d)
        Weighted mean (III.22) and per-dimension variance after each step.
    ess, n_distinct, resampled : ndarray, shape (K,)
        ESS after each update; distinct particles after each step (copies of one
        ancestor with no propagation noise since count once); whether it resampled.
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

    @property
    def collapsed_steps(self) -> np.ndarray:
        """Indexes of the steps where the cloud collapsed."""
        return np.flatnonzero((self.n_distinct <= self.collapse_threshold) | (self.ess <= self.collapse_threshold))

    @property
    def collapsed(self) -> bool:
        return bool(self.collapsed_steps.size)


def _noise_factor(process_cov, d: int):
    """Random-walk factor: None (no noise), a σ vector (d,) or a Cholesky factor (d, d)."""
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


class _RandomWalk:
    """The random walk ``U_k`` of every step, from the counter-based stream of :mod:`kincal.particles.draws`.

    Its key is one word drawn from the filter's ``rng``, so ``rng`` stays the only randomness.  With a
    diagonal covariance the draws are added in place by one compiled pass, and a resampling is fused
    with the next step.
    """

    def __init__(self, process_cov, n: int, d: int, n_steps: int, rng: np.random.Generator):
        self.factor, self.size = _noise_factor(process_cov, d), n * d
        if self.factor is not None:
            counter_draws.check_range(0, n_steps * n * d)
            self.key = int(rng.integers(0, 2**64, dtype=np.uint64))
        self.fused = self.factor is not None and self.factor.ndim == 1

    def step(self, x: np.ndarray, k: int) -> None:
        """``x += U_k`` in place (x is the filter's own array)."""
        if self.fused:
            counter_draws.add_scaled_normals(x, self.factor, self.key, k * self.size)
            return
        u = counter_draws.normals(self.key, k * self.size, self.size).reshape(x.shape)
        np.add(x, u @ self.factor.T, out=x)  # a full covariance: its Cholesky factor

    def resample_and_step(self, x, idx, out, k: int) -> bool:
        """``out = x[idx]``, then step k+1 in the same pass where fused; True when the step is done."""
        if self.fused:
            counter_draws.gather_add_scaled_normals(x, idx, out, self.factor, self.key, (k + 1) * self.size)
            return True
        np.take(x, idx, axis=0, out=out, mode="clip")  # idx is in range; "raise" would buffer out
        return False


def _check_cloud(initial_particles, n_steps, resample_threshold) -> tuple[np.ndarray, int]:
    x = np.array(initial_particles, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"initial_particles must have shape (N >= 2, d), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("initial_particles has non-finite values")
    if int(n_steps) < 1:
        raise ValueError(f"n_steps must be at least 1, got {int(n_steps)}")
    if not 0.0 <= resample_threshold <= 1.0:
        raise ValueError(f"resample_threshold must be in [0, 1], got {resample_threshold}")
    return x, int(n_steps)


def bootstrap_filter(log_likelihood: Callable[[int, np.ndarray], np.ndarray], n_steps: int, initial_particles,
                     rng: np.random.Generator, *, process_cov=None, resampling: str = "systematic",
                     resample_threshold: float = 1.0, collapse_fraction: float = 0.01,
                     warn: bool = True) -> FilterRun:
    """Run the memoir's sequential particle filter over ``n_steps`` measurements.

    For ``k = 0 … n_steps−1``: propagate ``X_k^i = X_{k−1}^i + U_k^i``,
    ``U ~ N(0, process_cov)`` (III.18), drawn from the counter-based stream of :mod:`kincal.particles.draws`
    (element ``(k N + i) d + j`` for coordinate j of particle i at step k, keyed by one word of ``rng``:
    several times cheaper than ``rng.standard_normal``, ``environment.md``); log-weight ``log W_k^i = log Ŵ_{k−1}^i +
    log p(y_k | X_k^i)`` (III.20); normalise with log-sum-exp (III.21); record
    the weighted mean (III.22), variance and ESS; resample if ``ESS ≤
    resample_threshold · N``.  The last resampling only counts the survivors:
    the returned cloud is the weighted one before it.

    Parameters
    ----------
    log_likelihood : callable ``(k, particles (N, d)) -> (N,)``
        Log-likelihood of measurement k for every particle.  The particles array
        belongs to the filter, which updates it in place: copy it to keep it.
    n_steps : int
        Number of measurements K.
    initial_particles : ndarray, shape (N, d)
        Draws from the initial distribution ``p(X_0)``.
    rng : numpy.random.Generator
        The only randomness (the key of the propagation noise, and resampling).
    process_cov : None, float, ndarray (d,) or (d, d)
        Covariance of ``U_k`` per step [mm², rad²]; None or 0: the static-parameter filter.
    resampling : {"systematic", "stratified", "multinomial", "residual"}
    resample_threshold : float in [0, 1]
        Resample when ``ESS ≤ threshold · N``; 1 every step, 0 never (sequential importance sampling).
    collapse_fraction : float
        A step collapses when at most ``max(1, collapse_fraction · N)`` distinct
        particles survive it, or its ESS is that low.
    warn : bool
        Emit a :class:`ParticleCollapseWarning` if any step collapsed.

    Returns
    -------
    FilterRun
    """
    x, n_steps = _check_cloud(initial_particles, n_steps, resample_threshold)
    n, d = x.shape
    resample = get_resampler(resampling)
    walk = _RandomWalk(process_cov, n, d, n_steps, rng)
    threshold = max(1, int(np.floor(collapse_fraction * n)))
    log_w = np.full(n, -np.log(n))
    ids = np.arange(n)  # identity of each particle's value, to count distinct ones
    means, variances = np.empty((n_steps, d)), np.empty((n_steps, d))
    ess, n_distinct = np.empty(n_steps), np.empty(n_steps, dtype=np.int64)
    resampled = np.zeros(n_steps, dtype=bool)
    log_evidence = 0.0
    compiled_moments = active_kernel() == "numba"  # the kernel chosen once (kincal.model.kinematics.use_kernel)
    scratch = None if compiled_moments else np.empty((n, d))
    spare = np.empty((n, d))  # the resampled cloud is gathered into it, then the two arrays swap
    moved = False  # x was resampled and propagated in one pass at the end of the previous step
    for k in range(n_steps):
        if walk.factor is not None:
            if not moved:
                walk.step(x, k)
            moved = False
            ids = np.arange(n)
        ll = np.asarray(log_likelihood(k, x), dtype=float)
        if ll.shape != (n,):
            raise ValueError(f"log_likelihood returned shape {ll.shape} at step {k}, expected ({n},)")
        w, log_increment = normalize_log_weights(log_w + ll)
        log_evidence += log_increment
        if compiled_moments:  # (III.22), equal to rounding
            weighted_moments(x, w, means[k], variances[k])
        else:
            weighted_moments_numpy(x, w, means[k], variances[k], scratch)
        ess[k] = effective_sample_size(w)
        if ess[k] <= resample_threshold * n:
            idx = resample(w, rng)
            resampled[k] = True
            n_distinct[k] = np.count_nonzero(np.bincount(ids[idx], minlength=n))
            if k == n_steps - 1:
                break  # keep the weighted cloud: it summarises the posterior with less noise
            moved = walk.resample_and_step(x, idx, spare, k)
            x, spare = spare, x
            ids = ids[idx]
            log_w = np.full(n, -np.log(n))
        else:
            with np.errstate(divide="ignore"):
                log_w = np.log(w)
            n_distinct[k] = np.count_nonzero(np.bincount(ids, minlength=n))
    run = FilterRun(particles=x, weights=w, mean=means, variance=variances, ess=ess, n_distinct=n_distinct,
                    resampled=resampled, log_evidence=float(log_evidence), collapse_threshold=threshold)
    if warn and run.collapsed:
        warnings.warn(f"particle cloud collapsed: at most {threshold} distinct particles of {n} at "
                      f"{run.collapsed_steps.size} of {n_steps} steps (first at step {int(run.collapsed_steps[0])}, "
                      f"minimum {int(n_distinct.min())}); the weighted mean and covariance rest on a handful of "
                      "particles", ParticleCollapseWarning, stacklevel=2)
    return run
