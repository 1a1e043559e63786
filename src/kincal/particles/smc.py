"""SMC sampler for a static parameter posterior: adaptive tempering with MCMC rejuvenation.

A particle filter for a fixed parameter collapses (:mod:`kincal.particles.filter`).
The remedy is resample-move (Gilks & Berzuini 2001; Chopin 2002) with the data
introduced gradually: the sampler of Del Moral, Doucet & Jasra (2006) on the bridge

    π_λ(x) ∝ q0(x)^{1−λ} · [p(x) L(x)]^λ,      0 = λ_0 < λ_1 < … < λ_T = 1,

from a Gaussian reference q0 to the posterior ``p(x) L(x)`` (plain likelihood
tempering π_λ ∝ p L^λ when q0 is the prior).  Each step:

1. **adaptive temperature** (Jasra, Stephens, Doucet & Tsagaris 2011): the next λ
   by bisection, so that the ESS of the incremental weights ``exp((λ_{t+1} − λ_t) ℓ)``,
   ``ℓ = log p + log L − log q0``, is ``target_ess · N`` (or λ = 1 if reached first);
2. **resample**;
3. **move**: Metropolis–Hastings sweeps targeting π_λ until the particles
   decorrelate from their resampled positions, alternating an independent
   proposal ``N(μ̂, Σ̂)`` fitted to the cloud (Chopin 2002) and a random walk
   ``N(x, s² Σ̂)``, ``s`` from ``2.38/√d`` (Roberts, Gelman & Gilks 1997) adapted
   towards an acceptance rate of 0.234.

The product of the mean incremental weights estimates the evidence; the bridge
ends at exactly λ = 1, so the final cloud targets the posterior itself.

The calibration method ``"smc"`` passes the Laplace approximation (:mod:`kincal.particles.laplace`) as q0
and as the fixed ``proposal`` of the independent moves; why that is fast and still exact: the book's
"A fast SMC sampler that is still exact".
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from kincal.particles.cloud import Gaussian, weighted_mean_cov
from kincal.particles.resampling import effective_sample_size, get_resampler, normalize_log_weights
from kincal.progress import current_progress

__all__ = ["SMCRun", "TemperingWarning", "next_temperature", "smc_sampler"]

#: Acceptance rate the random-walk scale adapts towards (Roberts, Gelman & Gilks 1997).
TARGET_ACCEPTANCE = 0.234


class TemperingWarning(UserWarning):
    """The tempering schedule did not reach λ = 1 within the allowed steps."""


@dataclass(eq=False)
class SMCRun:
    """Output of :func:`smc_sampler`.

    Attributes
    ----------
    particles, weights : ndarray, shape (N, d) and (N,)
        Final cloud (equally weighted after the last resample-move, weighted if ``final_move=False``).
    temperatures : ndarray, shape (T + 1,)
        λ_0 = 0, …, λ_T (= 1.0 exactly when ``reached_one``).
    ess, acceptance, acceptance_independent, scale, n_sweeps : ndarray, shape (T,)
        Per step: ESS after the reweighting; mean acceptance of the random-walk and of the independent
        moves (NaN where unused); random-walk scale s at its end; Metropolis sweeps done.
    mean, variance : ndarray, shape (T, d)
        Weighted mean and per-dimension variance after each reweighting.
    log_evidence : float
        Estimate of log ∫ p(x) L(x) dx (relative to q0 when no prior is given).
    n_likelihood_evaluations : int
        Particle likelihood evaluations (each covers all measurements).
    reached_one : bool
    """

    particles: np.ndarray
    weights: np.ndarray
    temperatures: np.ndarray
    ess: np.ndarray
    acceptance: np.ndarray
    acceptance_independent: np.ndarray
    scale: np.ndarray
    n_sweeps: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    log_evidence: float
    n_likelihood_evaluations: int
    reached_one: bool


def _mean_correlation(before: np.ndarray, after: np.ndarray) -> float:
    """Correlation across particles between two clouds (N, d), averaged over the d coordinates
    (the mean sits well above the sampling noise of one coordinate's, about 1/√N)."""
    a = before - before.mean(axis=0)
    b = after - after.mean(axis=0)
    denom = np.sqrt(np.einsum("nd,nd->d", a, a) * np.einsum("nd,nd->d", b, b))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.einsum("nd,nd->d", a, b) / denom
    corr = np.where(denom > 0, corr, 0.0)
    return float(np.mean(corr))


def next_temperature(increment_log_weights, current: float, target_ess_fraction: float, *, rtol: float = 1e-10):
    """Next temperature of adaptive tempering, by bisection on the ESS.

    Parameters
    ----------
    increment_log_weights : ndarray, shape (N,)
        ``ℓ_i`` such that moving from λ to λ + δ multiplies weight i by
        ``exp(δ ℓ_i)``; the current weights are taken as uniform (the cloud
        was just resampled).  ``-inf`` entries (zero density) are allowed.
    current : float
        λ in [0, 1).
    target_ess_fraction : float in (0, 1)
        Wanted ESS / N after the reweighting.

    Returns
    -------
    lam : float
        1.0 exactly if the whole remaining increment keeps the ESS at or above
        target; otherwise λ + δ with ``ESS(δ) = target`` to relative precision
        ``rtol`` in δ (δ located first by decades, so increments as small as
        1e-300 are found — needed for likelihoods with σ = 1e-6 mm).
    ess_fraction : float
        ESS / N achieved.
    """
    ell = np.asarray(increment_log_weights, dtype=float)
    n = ell.size
    if np.any(np.isnan(ell)) or np.any(ell == np.inf):
        raise ValueError("incremental log-weights contain NaN or +inf")
    if not 0.0 <= current < 1.0:
        raise ValueError(f"current temperature must be in [0, 1), got {current}")
    finite = np.isfinite(ell)
    if not finite.any():
        raise ValueError("every particle has zero target density")
    # Shift for stability; -inf entries get zero weight for any δ > 0.
    ell = np.where(finite, ell - ell[finite].max(), -np.inf)

    def ess_fraction(delta):
        # ESS = (sum u)^2 / sum u^2 of the unnormalised weights u = exp(δ ℓ), ℓ <= 0: no division
        # per weight, so equal weights (u = 1, integer sums) give exactly 1 on any BLAS kernel.
        with np.errstate(invalid="ignore"):
            u = np.exp(np.where(finite, delta * ell, -np.inf))
        total = u.sum()
        return float(total * total / np.dot(u, u)) / n

    remaining = 1.0 - current
    top = ess_fraction(remaining)
    if top >= target_ess_fraction:
        return 1.0, top
    hi, lo = remaining, remaining
    # Locate the crossing to within a decade.
    while True:
        lo = lo / 10.0
        if lo < 1e-300:
            lo = 0.0
            break
        if ess_fraction(lo) >= target_ess_fraction:
            break
        hi = lo
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if ess_fraction(mid) >= target_ess_fraction:
            lo = mid
        else:
            hi = mid
        if hi - lo <= rtol * hi:
            break
    if lo == 0.0:
        lo = hi  # cannot keep the target ESS with any positive step; take the smallest found
    lam = current + lo
    if lam >= 1.0:
        return 1.0, ess_fraction(remaining)
    return lam, ess_fraction(lo)


class _Tempering:
    """The cloud's log-densities: ``log q0`` and ``ℓ = log p + log L − log q0``, counting the likelihood calls."""

    def __init__(self, log_likelihood, reference: Gaussian, log_prior):
        self.log_likelihood, self.reference, self.log_prior = log_likelihood, reference, log_prior
        self.n_evaluations = 0

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ll = np.asarray(self.log_likelihood(x), dtype=float)
        if ll.shape != (x.shape[0],):
            raise ValueError(f"log_likelihood returned shape {ll.shape}, expected ({x.shape[0]},)")
        if np.any(np.isnan(ll)) or np.any(ll == np.inf):
            raise ValueError("log_likelihood returned NaN or +inf")
        self.n_evaluations += x.shape[0]
        lq = self.reference.logpdf(x)
        return lq, ll if self.log_prior is None else ll + np.asarray(self.log_prior(x), dtype=float) - lq


def _move(x, lq, ell, lam, tempering, fit, proposal, kernel, n_moves, max_moves, move_correlation, scale,
          base_scale, rng):
    """Metropolis–Hastings sweeps targeting π_λ on the resampled cloud, in place.

    Returns the random-walk scale after adaptation and the acceptance rates of
    the random-walk and of the independent sweeps.
    """
    n, d = x.shape
    log_target = lq + lam * ell
    rates, rates_independent = [], []
    start = x.copy()
    for sweep in range(int(max_moves)):
        if sweep >= int(n_moves) and _mean_correlation(start, x) <= move_correlation:
            break
        independent = kernel == "independent" or (kernel == "mixed" and sweep % 2 == 0)
        if independent:
            candidate = proposal.sample(n, rng)
            log_q_ratio = proposal.logpdf(x) - proposal.logpdf(candidate)
        else:
            candidate = x + scale * (rng.standard_normal((n, d)) @ fit.chol.T)
            log_q_ratio = 0.0
        lq_p, ell_p = tempering(candidate)
        with np.errstate(invalid="ignore"):
            log_target_p = np.where(np.isfinite(ell_p), lq_p + lam * ell_p, -np.inf)
        accept = np.log(rng.random(n)) < log_target_p - log_target + log_q_ratio
        x[accept], lq[accept], ell[accept], log_target[accept] = (candidate[accept], lq_p[accept], ell_p[accept],
                                                                  log_target_p[accept])
        rate = float(accept.mean())
        if independent:
            rates_independent.append(rate)
        else:
            rates.append(rate)
            scale = float(np.clip(scale * np.exp(rate - TARGET_ACCEPTANCE), 1e-3 * base_scale, 10 * base_scale))
    return scale, rates, rates_independent


def _check_sampler(reference, n_particles, target_ess, n_moves, max_moves, max_steps, kernel, proposal) -> int:
    if not 0.0 < target_ess < 1.0:
        raise ValueError(f"target_ess must be in (0, 1), got {target_ess}")
    if int(n_particles) < 2:
        raise ValueError(f"n_particles must be at least 2, got {n_particles}")
    if int(n_moves) < 0 or int(max_moves) < int(n_moves) or int(max_steps) < 1:
        raise ValueError("need 0 <= n_moves <= max_moves and max_steps >= 1")
    if proposal is not None and proposal.dim != reference.dim:
        raise ValueError(f"proposal has dimension {proposal.dim}, the reference {reference.dim}")
    if kernel not in ("mixed", "independent", "random-walk"):
        raise ValueError(f"kernel must be 'mixed', 'independent' or 'random-walk', got {kernel!r}")
    return int(n_particles)


def smc_sampler(log_likelihood: Callable[[np.ndarray], np.ndarray], reference: Gaussian, rng: np.random.Generator, *,
                n_particles: int = 1000, log_prior: Callable[[np.ndarray], np.ndarray] | None = None,
                target_ess: float = 0.5, n_moves: int = 2, max_moves: int = 50, move_correlation: float = 0.1,
                kernel: str = "mixed", resampling: str = "systematic", max_steps: int = 500, final_move: bool = True,
                initial_scale: float | None = None, proposal: Gaussian | None = None,
                progress: Callable[[int, float], None] | None = None) -> SMCRun:
    """Sample ``p(x) L(x)`` by tempered SMC from the Gaussian ``reference`` q0.

    Parameters
    ----------
    log_likelihood : callable ``(particles (N, d)) -> (N,)``
        ``log L(x)``, all measurements at once.
    reference : ~kincal.particles.cloud.Gaussian
        q0, where the particles start (λ = 0).
    rng : numpy.random.Generator
        The only source of randomness.
    n_particles : int
    log_prior : callable ``(N, d) -> (N,)``, optional
        ``log p(x)``; None means the prior *is* q0 (pure likelihood tempering).
    target_ess : float in (0, 1)
        ESS fraction kept at each tempering step.
    n_moves, max_moves : int
        Least and most Metropolis sweeps after each resampling; between the two,
        sweeps go on until the correlation across particles between the
        resampled and the moved cloud, averaged over coordinates, is at most
        ``move_correlation`` (cf. Chopin & Papaspiliopoulos 2020, ch. 17).
    move_correlation : float
        Target correlation (0 to 1) for stopping the sweeps.
    kernel : {"mixed", "independent", "random-walk"}
        Independent Metropolis–Hastings with a Gaussian proposal (Chopin 2002;
        excellent on near-Gaussian posteriors), random-walk Metropolis
        ``N(x, s² Σ̂)`` (robust to skewed or heavy tails), or both alternately,
        independent first (default).
    resampling : {"systematic", "stratified", "multinomial", "residual"}
    max_steps : int
        Bound on tempering steps; a :class:`TemperingWarning` and ``reached_one``
        False if λ = 1 is not reached.
    final_move : bool
        Resample and move once more at λ = 1 (default): an equally weighted, rejuvenated cloud.
    initial_scale : float, optional
        Starting random-walk scale s (default ``2.38/√d``).
    proposal : ~kincal.particles.cloud.Gaussian, optional
        Fixed proposal of the independent moves (e.g. a Laplace approximation);
        default the Gaussian fitted to the weighted cloud at each step.
    progress : callable ``(step, temperature) -> None``, optional
        Called after each tempering step; default :func:`kincal.progress.current_progress`.

    Returns
    -------
    SMCRun
    """
    n = _check_sampler(reference, n_particles, target_ess, n_moves, max_moves, max_steps, kernel, proposal)
    resample = get_resampler(resampling)
    d = reference.dim
    base_scale = 2.38 / np.sqrt(d)
    scale = base_scale if initial_scale is None else float(initial_scale)
    tempering = _Tempering(log_likelihood, reference, log_prior)
    x = reference.sample(n, rng)
    lq, ell = tempering(x)
    lam, log_evidence, w = 0.0, 0.0, np.full(n, 1.0 / n)
    temperatures = [0.0]
    ess_hist, acc_hist, acc_ind_hist, scale_hist, sweeps_hist, means, variances = [], [], [], [], [], [], []
    progress = current_progress("smc") if progress is None else progress
    for _step in range(int(max_steps)):
        new_lam, _ = next_temperature(ell, lam, target_ess)
        with np.errstate(invalid="ignore"):
            incr = np.where(np.isfinite(ell), (new_lam - lam) * ell, -np.inf)
        w, log_incr = normalize_log_weights(incr - np.log(n))
        log_evidence += log_incr
        lam = new_lam
        temperatures.append(lam)
        if progress is not None:
            progress(len(temperatures) - 1, lam)
        ess_hist.append(effective_sample_size(w))
        mean, cov = weighted_mean_cov(x, w)
        means.append(mean)
        variances.append(np.diag(cov))
        rates, rates_ind = [], []
        if lam < 1.0 or final_move:  # resample, then move with π_λ-invariant kernels
            idx = resample(w, rng)
            x, lq, ell = x[idx], lq[idx], ell[idx]
            w = np.full(n, 1.0 / n)
            fit = Gaussian(mean, cov)  # Gaussian fit of the weighted cloud at λ
            scale, rates, rates_ind = _move(x, lq, ell, lam, tempering, fit, fit if proposal is None else proposal,
                                            kernel, n_moves, max_moves, move_correlation, scale, base_scale, rng)
        acc_ind_hist.append(float(np.mean(rates_ind)) if rates_ind else np.nan)
        sweeps_hist.append(len(rates) + len(rates_ind))
        acc_hist.append(float(np.mean(rates)) if rates else np.nan)
        scale_hist.append(scale)
        if lam == 1.0:
            break
    if lam != 1.0:
        warnings.warn(f"tempering stopped at λ = {lam:.3g} after {max_steps} steps; the cloud does not target "
                      "the posterior (raise max_steps or n_particles, or start closer to the posterior)",
                      TemperingWarning, stacklevel=2)
    return SMCRun(particles=x, weights=w, temperatures=np.asarray(temperatures), ess=np.asarray(ess_hist),
                  acceptance=np.asarray(acc_hist), acceptance_independent=np.asarray(acc_ind_hist),
                  scale=np.asarray(scale_hist), n_sweeps=np.asarray(sweeps_hist, dtype=np.int64),
                  mean=np.asarray(means), variance=np.asarray(variances), log_evidence=float(log_evidence),
                  n_likelihood_evaluations=int(tempering.n_evaluations), reached_one=bool(lam == 1.0))
