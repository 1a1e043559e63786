"""Chapter 3 exercises, their reference solutions and checkers: systematic resampling, ESS, one
tempering step, the independent Metropolis–Hastings acceptance.

The checkers compare with :mod:`kincal.particles` and, for the acceptance, with the Gaussian
log-density of :func:`scipy.stats.multivariate_normal`.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from scipy.stats import multivariate_normal

from kincal.exercises.checking import Case, CheckResult, Mistake, check, random_spd
from kincal.exercises.registry import exercise
from kincal.particles import effective_sample_size, normalize_log_weights
from kincal.particles import next_temperature as _package_next_temperature
from kincal.particles import systematic_resample as _package_systematic_resample

__all__ = ["check_ess_from_log_weights", "check_independent_mh_log_acceptance", "check_next_temperature",
           "check_systematic_resample", "ess_from_log_weights", "independent_mh_log_acceptance", "next_temperature",
           "systematic_resample"]


# --------------------------------------------------------------- reference solutions


def systematic_resample(weights, u):
    """Systematic resampling with the uniform draw given explicitly.

    Parameters
    ----------
    weights : ndarray, shape (N,)
        Normalised weights.
    u : float
        One uniform draw in [0, 1).

    Returns
    -------
    indexes : ndarray of int, shape (N,)
        Ancestor of each new particle: the i with
        cumsum(w)[i-1] <= (k + u)/N < cumsum(w)[i].
    """
    N = len(weights)
    positions = (np.arange(N) + u) / N
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0  # guard against round-off
    indexes = np.searchsorted(cumulative, positions, side="right")
    # (N - 1 + u) / N rounds to 1.0 when u is within 2⁻⁵³ of 1: keep the last index in range.
    return np.minimum(indexes, N - 1)


def ess_from_log_weights(log_weights):
    """Effective sample size 1 / Σ w_i² from unnormalised log-weights.

    Parameters
    ----------
    log_weights : ndarray, shape (N,)
        Unnormalised log-weights (may be very negative, e.g. −1e5).

    Returns
    -------
    ess : float
        Between 1 and N.
    """
    lw = np.asarray(log_weights, dtype=float)
    w = np.exp(lw - lw.max())  # log-sum-exp trick: no underflow to 0/0
    w = w / w.sum()
    return float(1.0 / np.sum(w**2))


def next_temperature(log_likelihoods, current, target_ess_fraction):
    """Next temperature of adaptive tempering: bisection so that ESS / N = target.

    Parameters
    ----------
    log_likelihoods : ndarray, shape (N,)
        ℓ_i of equally weighted particles; going from λ to λ + δ multiplies
        weight i by exp(δ ℓ_i).
    current : float
        Current temperature λ in [0, 1).
    target_ess_fraction : float
        Wanted ESS / N in (0, 1).

    Returns
    -------
    lam : float
        1.0 if the whole remaining step keeps ESS / N ≥ target, else
        current + δ with ESS(δ) / N = target (δ to within 1e-12).
    """
    ell = np.asarray(log_likelihoods, dtype=float)
    N = ell.size

    def ess_fraction(delta):
        return ess_from_log_weights(delta * ell) / N

    if ess_fraction(1.0 - current) >= target_ess_fraction:
        return 1.0
    lo, hi = 0.0, 1.0 - current
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        if ess_fraction(mid) >= target_ess_fraction:
            lo = mid
        else:
            hi = mid
    return current + lo


def independent_mh_log_acceptance(x, candidate, log_target_x, log_target_candidate, mean, cov):
    """Log acceptance probability of an independent Metropolis–Hastings move, Gaussian proposal.

    The proposal q = N(mean, cov) (e.g. the Laplace approximation) does not depend on the
    current particle, so its density does not cancel:
    log α = min(0, log π(x') − log π(x) + log q(x) − log q(x')).

    Parameters
    ----------
    x : ndarray, shape (N, d)
        Current particles.
    candidate : ndarray, shape (N, d)
        Candidates x' drawn from q.
    log_target_x, log_target_candidate : ndarray, shape (N,)
        Unnormalised log target log π at x and x' (may be near −1e4, or −inf
        outside the support).
    mean : ndarray, shape (d,)
        Mean of the proposal.
    cov : ndarray, shape (d, d)
        Covariance of the proposal (positive definite).

    Returns
    -------
    log_alpha : ndarray, shape (N,)
        In [−inf, 0].
    """
    L = np.linalg.cholesky(cov)

    def log_q(points):  # Gaussian log-density up to its constant, which cancels in the ratio
        z = np.linalg.solve(L, (points - mean).T)  # (d, N)
        return -0.5 * np.sum(z**2, axis=0)

    log_ratio = log_target_candidate - log_target_x + log_q(x) - log_q(candidate)
    return np.minimum(0.0, log_ratio)


# --------------------------------------------------------------- checkers


def _systematic_reference(weights, u):
    """The package's systematic resampling, driven by a generator whose ``random()`` draw is ``u``."""
    return _package_systematic_resample(weights, SimpleNamespace(random=lambda: float(u)))


@exercise("ex-pf-systematic", 3, "systematic_resample", "Systematic resampling with an explicit uniform draw")
def check_systematic_resample(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``systematic_resample(weights, u) -> indexes (N,)`` (integers)."""
    rng = np.random.default_rng(seed)
    cases = [
        Case((np.full(4, 0.25), 0.5), label="uniform weights: every particle once"),
        Case((np.array([0.0, 0.0, 1.0, 0.0]), 0.3), label="all the weight on particle 2"),
        Case((np.array([0.0, 0.5, 0.5]), 0.0), label="u = 0 and a zero-weight first particle"),
        Case((np.array([0.1, 0.2, 0.3, 0.4]), 0.99), label="u close to 1"),
    ]
    for n in (1, 7, 50, 500):
        w = rng.dirichlet(np.full(n, 0.5))
        cases.append(Case((w, float(rng.random())), label=f"N = {n}, random weights, seed {seed}"))
    mistakes = [
        Mistake(lambda w, u: np.bincount(_systematic_reference(w, u), minlength=len(w)), "You returned how many copies each particle gets. Return instead the ancestor index of each "
                        "new particle — e.g. np.repeat(np.arange(N), counts) — so that particles[indexes] resamples."),
        Mistake(lambda w, u: np.searchsorted(np.cumsum(w), (np.arange(len(w)) + u) / len(w), side="left"),
                "A particle with zero weight was selected: with side='left', searchsorted picks particle i when "
                      "the position equals cumsum(w)[i]; use side='right' (cumsum(w)[i-1] ≤ position < cumsum(w)[i])."),
        Mistake(lambda w, u: np.searchsorted(np.cumsum(w), np.arange(len(w)) / len(w) + u, side="right"),
                "The positions are (k + u) / N: the offset u is divided by N too, so they stay "
                                 "inside [0, 1)."),
    ]
    hints = {"shape": "One index per new particle: as many indexes as weights, N.",
             "value": "Each position (k + u)/N, k = 0 … N−1, picks the first particle i whose cumulative weight "
                      "cumsum(w)[i] exceeds it."}
    return check(student_function, _systematic_reference, cases, rtol=0.0, atol=0.0, name="systematic_resample",
                 mistakes=mistakes, hints=hints)


def _ess_reference(log_weights):
    return effective_sample_size(normalize_log_weights(log_weights)[0])


@exercise("ex-pf-ess", 3, "ess_from_log_weights", "The effective sample size, from log-weights")
def check_ess_from_log_weights(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``ess_from_log_weights(log_weights) -> float``, including log-weights far below −745."""
    rng = np.random.default_rng(seed)
    cases = [
        Case((np.zeros(10),), label="equal weights: ESS = N"),
        Case((np.log(np.array([0.7, 0.1, 0.1, 0.1])),), label="normalised weights, in logs"),
        Case((rng.normal(0.0, 1.0, 20),), label=f"N = 20, log-weights ~ N(0, 1), seed {seed}"),
        Case((np.array([0.0, -np.inf, -1.0, -2.0]),), label="a zero weight (log-weight −inf)"),
        Case((rng.normal(0.0, 30.0, 100),), label=f"N = 100, widely spread log-weights (σ = 30), seed {seed}"),
        Case((-1e4 + rng.normal(0.0, 1.0, 50),), label="log-likelihoods near −1e4: exp underflows to 0"),
        Case((1e3 + rng.normal(0.0, 1.0, 50),), label="log-weights near +1000: exp overflows to inf"),
    ]
    mistakes = [
        Mistake(lambda lw: float(np.sum((np.exp(lw - np.max(lw)) / np.sum(np.exp(lw - np.max(lw))))**2)), "You returned Σ w_i², which is 1/ESS: the ESS is 1 / Σ w_i²."),
        Mistake(lambda lw: float(1.0 / np.sum(np.exp(lw - np.max(lw))**2)), "The weights must be normalised (divided by their sum) before 1 / Σ w_i²."),
        Mistake(lambda lw: _ess_reference(lw) / len(lw), "You returned ESS / N; return the ESS itself (between 1 and N)."),
    ]
    hints = {"nan": "Work in the log domain: w = exp(lw − max(lw)) is at most 1 and at least one entry is exactly 1, "
                    "so nothing overflows and the sum is never 0; then normalise (the log-sum-exp trick, (III.21))."}
    return check(student_function, _ess_reference, cases, rtol=1e-9, atol=1e-12, name="ess_from_log_weights",
                 mistakes=mistakes, hints=hints)


def _tempering_reference(log_likelihoods, current, target_ess_fraction):
    return _package_next_temperature(log_likelihoods, current, target_ess_fraction)[0]


@exercise("ex-pf-tempering", 3, "next_temperature", "One adaptive tempering step, by bisection")
def check_next_temperature(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``next_temperature(log_likelihoods, current, target_ess_fraction) -> float``."""
    rng = np.random.default_rng(seed)

    def loglik(n, sigma):
        # Gaussian log-likelihood of 3 residuals per particle, as for one SMR position (III.20).
        residuals = rng.normal(0.0, 1.0, size=(n, 3)) * sigma
        return -0.5 * np.sum(residuals**2, axis=1)

    cases = [
        Case((loglik(200, 0.1), 0.0, 0.5), label="a weak likelihood: the whole step to λ = 1 keeps ESS ≥ N/2"),
        Case((loglik(200, 3.0), 0.0, 0.5), label="N = 200, moderate likelihood, from λ = 0"),
        Case((loglik(200, 3.0), 0.4, 0.5), label="the same, from λ = 0.4"),
        Case((loglik(500, 30.0), 0.0, 0.3), label="N = 500, sharp likelihood, target ESS = 0.3 N"),
        Case((loglik(500, 300.0), 0.25, 0.8), label="N = 500, very sharp likelihood (small step), target 0.8 N"),
        Case((loglik(100, 10.0) - 1e5, 0.9, 0.5), label="log-likelihoods near −1e5 (underflow trap)"),
    ]
    mistakes = [Mistake(lambda ell, current, target: _tempering_reference(ell, current, target) - current,
                        "You returned the step δ; return the new temperature current + δ.")]

    def validate(output, case):
        current = case.args[1]
        if not current <= float(output) <= 1.0:
            return f"The new temperature must lie in [current, 1] = [{current}, 1]; got {output}."
        return None

    hints = {"value": "Bisect on δ in [0, 1 − current]: the ESS of the weights exp(δ ℓ_i) falls as δ grows. Keep "
                      "the half where ESS(δ)/N ≥ target as the lower end; stop when the interval is below 1e-12. "
                      "First test δ = 1 − current: if it keeps the ESS above target, return 1.0 exactly."}
    return check(student_function, _tempering_reference, cases, rtol=1e-7, atol=1e-9, name="next_temperature",
                 mistakes=mistakes, validate=validate, hints=hints)


def _log_proposal(points, mean, cov):
    return np.atleast_1d(multivariate_normal(mean, cov).logpdf(points))


def _independent_mh_reference(x, candidate, log_target_x, log_target_candidate, mean, cov, *, proposal=1.0,
                               capped=True):
    """min(0, log π(x') − log π(x) + proposal · (log q(x) − log q(x'))); ``proposal`` and ``capped`` make the mistakes."""
    with np.errstate(invalid="ignore"):
        log_ratio = log_target_candidate - log_target_x
        if proposal:
            log_ratio = log_ratio + proposal * (_log_proposal(x, mean, cov) - _log_proposal(candidate, mean, cov))
    return np.minimum(0.0, log_ratio) if capped else log_ratio


def _mh_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = []

    def add(d, n, label, shift=0.0, outside=0, same=False, scales=None):
        scales = np.ones(d) if scales is None else scales
        target_cov = random_spd(rng, d) * np.outer(scales, scales)
        target_mean = rng.normal(size=d) * scales
        chol = np.linalg.cholesky(target_cov)
        # A Laplace-like proposal: close to the target, not equal (mean off, 30 % wider).
        mean = target_mean + 0.3 * chol @ rng.normal(size=d)
        cov = 1.3 * target_cov
        x = target_mean + rng.normal(size=(n, d)) @ chol.T
        candidate = x.copy() if same else mean + rng.normal(size=(n, d)) @ np.linalg.cholesky(cov).T

        def log_target(points):
            z = np.linalg.solve(chol, (points - target_mean).T)
            # a heavier-than-Gaussian tail, so that the proposal is not exactly the target
            return shift - 0.5 * np.sum(z**2, axis=0) - 0.05 * np.sum(z**4, axis=0)

        lt_x, lt_c = log_target(x), log_target(candidate)
        if outside:
            lt_c[rng.choice(n, outside, replace=False)] = -np.inf
        cases.append(Case((x, candidate, lt_x, lt_c, mean, cov), label=label))

    add(2, 6, f"d = 2, N = 6, seed {seed}")
    add(6, 50, "d = 6, N = 50, a log target near −1e4 (the log-likelihood of many SMR positions)", shift=-1e4)
    add(24, 200, "d = 24 (the RS10N's DH deviations), parameters in mm and rad (scales 1e-4 to 1), N = 200",
        scales=np.tile([1e-4, 1e-1, 1e-4, 1e-1], 6))
    add(4, 40, "d = 4, N = 40, 5 candidates outside the support (log target −inf)", outside=5)
    add(3, 10, "candidate = current particle: always accepted (log α = 0)", same=True)
    add(5, 30, "d = 5, N = 30, log target near +1000 (exp overflows)", shift=1e3)
    return cases


@exercise("ex-pf-independent-mh", 3, "independent_mh_log_acceptance",
          "The acceptance of an independent Metropolis–Hastings move (the Laplace proposal)")
def check_independent_mh_log_acceptance(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``independent_mh_log_acceptance(x, candidate, log_target_x, log_target_candidate, mean, cov)``.

    Reference: the proposal's log-density from :func:`scipy.stats.multivariate_normal`.
    """
    mistakes = [
        Mistake(lambda *args: _independent_mh_reference(*args, proposal=0.0), "You used the random-walk ratio π(x')/π(x). That is right for a *symmetric* proposal "
                             "x' = x + noise; an independent proposal x' ~ q does not cancel: multiply by "
                             "q(x)/q(x'), i.e. add log q(x) − log q(x').", name="random-walk ratio"),
        Mistake(lambda *args: _independent_mh_reference(*args, proposal=-1.0), "The proposal ratio is upside down: α = min(1, π(x') q(x) / (π(x) q(x'))) — the density "
                          "of the *current* particle under q goes in the numerator (it is the probability of "
                          "proposing the reverse move).", name="proposal ratio inverted"),
        Mistake(lambda *args: _independent_mh_reference(*args, capped=False), "Some of your values are positive: a probability is at most 1, so log α = min(0, log "
                            "ratio).", name="not capped at 0"),
        Mistake(lambda *args: np.exp(_independent_mh_reference(*args)), "You returned the acceptance probability α; return its log (in [−inf, 0]), which is "
                             "what np.log(u) < log α compares with.", name="α instead of log α"),
    ]
    hints = {"nan": "Stay in logs: exp(−1e4) is 0 and exp(1e3) is inf, so π(x')/π(x) computed from exponentials "
                    "is 0/0 or inf/inf. Subtract the log targets instead. A candidate with log π = −inf has "
                    "log α = −inf (never accepted), not NaN.",
             "exception": "Shapes: x and candidate are (N, d); solve with the Cholesky factor L of cov, "
                          "z = np.linalg.solve(L, (points − mean).T), then log q = −½ Σ z² over axis 0 (the "
                          "normalising constant cancels in the ratio).",
             "shape": "One log acceptance probability per particle: shape (N,)."}
    return check(student_function, _independent_mh_reference, _mh_cases(seed), rtol=1e-8, atol=1e-7,
                 name="independent_mh_log_acceptance", mistakes=mistakes, hints=hints)
