"""Chapter 6 exercises, their reference solutions and checkers: the paired sign test, the bootstrap
interval of a median ratio.

Test inputs: paired validation RMS values of two methods on simulated campaigns (log-normal,
rounded to 1 µm so that ties occur, as in real tables).
"""

from __future__ import annotations

import math

import numpy as np

from kincal.exercises.checking import Case, CheckResult, Mistake, check
from kincal.exercises.registry import exercise

__all__ = ["bootstrap_ratio_interval", "check_bootstrap_ratio_interval", "check_sign_test", "sign_test"]


# --------------------------------------------------------------- reference solutions


def sign_test(a, b):
    """Exact one-sided sign test of "a is lower than b" on paired trials.

    Parameters
    ----------
    a, b : ndarray, shape (n,)
        Paired values of a metric where lower is better (e.g. the validation
        RMS [mm] of two methods on the same n simulated campaigns).

    Returns
    -------
    n_lower : int
        Pairs with a < b.
    n_decided : int
        Pairs with a != b (ties are dropped).
    p_value : float
        P(X >= n_lower) for X ~ Binomial(n_decided, 1/2); 1.0 when n_decided = 0.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n_lower = int(np.sum(a < b))
    n_decided = int(np.sum(a != b))
    tail = sum(math.comb(n_decided, k) for k in range(n_lower, n_decided + 1))
    return n_lower, n_decided, tail / 2**n_decided


def bootstrap_ratio_interval(a, b, n_boot, seed):
    """Percentile bootstrap 95 % interval of the median ratio a/b over paired trials.

    Parameters
    ----------
    a, b : ndarray, shape (n,)
        Paired positive values (e.g. validation RMS [mm] of two methods).
    n_boot : int
        Number of bootstrap resamples.
    seed : int
        Seed: draw all the resampling indexes at once with
        np.random.default_rng(seed).integers(0, n, size=(n_boot, n)).

    Returns
    -------
    low, high : float
        exp of the 2.5 % and 97.5 % quantiles (np.quantile) of the medians
        of log(a/b) over the resamples (pairs drawn with replacement).
    """
    log_ratio = np.log(np.asarray(a, dtype=float) / np.asarray(b, dtype=float))
    n = log_ratio.size
    index = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
    medians = np.median(log_ratio[index], axis=1)  # one median per resample
    low, high = np.exp(np.quantile(medians, [0.025, 0.975]))
    return float(low), float(high)


# --------------------------------------------------------------- checkers


def _paired_trials(rng, n: int, effect: float, *, decimals: int = 3):
    """Validation RMS [mm] of two methods on n campaigns: b ~ lognormal, a = b · exp(effect + noise), rounded."""
    b = 0.02 * np.exp(rng.normal(0.0, 0.4, n))
    a = b * np.exp(effect + rng.normal(0.0, 0.3, n))
    return np.round(a, decimals), np.round(b, decimals)


def _sign_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = [
        Case((np.array([1.0, 2.0, 3.0, 4.0, 5.0]), np.array([2.0, 3.0, 4.0, 5.0, 6.0])), label="5 pairs, a always lower"),
        Case((np.array([1.0, 1.0, 2.0, 3.0]), np.array([1.0, 2.0, 2.0, 4.0])), label="4 pairs, 2 ties"),
        Case((np.full(6, 0.02), np.full(6, 0.02)), label="6 pairs, all tied"),
    ]
    for n, effect in ((12, -0.2), (40, -0.05), (25, 0.3), (100, 0.0)):
        a, b = _paired_trials(rng, n, effect, decimals=3 if n < 100 else 2)
        cases.append(Case((a, b), label=f"{n} paired trials rounded to {'1 µm' if n < 100 else '10 µm'} (ties), seed {seed}"))
    return cases


def _tail(n_lower, n):
    return sum(math.comb(n, k) for k in range(n_lower, n + 1)) / 2**n


@exercise("ex-mc-sign-test", 6, "sign_test", "Is method A better than method B? The paired sign test")
def check_sign_test(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``sign_test(a, b) -> (n_lower, n_decided, p_value)``."""

    def p_value(p):  # sign_test with another p-value p(n_lower, n_decided)
        return lambda a, b: (lambda k, n, _: (k, n, p(k, n)))(*sign_test(a, b))

    mistakes = [
        Mistake(lambda a, b: (k := int(np.sum(a < b)), len(a), _tail(k, len(a))), "You kept the tied pairs: a tie says nothing about which method is lower, so the sign test "
                           "drops it — n_decided counts the pairs with a != b only.", name="ties not dropped"),
        Mistake(p_value(lambda k, n: min(1.0, 2.0 * min(_tail(k, n), _tail(n - k, n)))), "You computed a two-sided p-value. The question is one-sided — is a *lower* than b? — so "
                           "p = P(X >= n_lower) only.", name="two-sided instead of one-sided"),
        Mistake(p_value(lambda k, n: _tail(k + 1, n)), "Your p-value is P(X > n_lower): the observed count itself belongs in the tail, "
                        "p = P(X >= n_lower).", name="P(X > k) instead of P(X >= k)"),
        Mistake(p_value(lambda k, n: sum(math.comb(n, j) for j in range(k + 1)) / 2**n), "You computed P(X <= n_lower), the evidence that a is *higher*. For \"a lower than b\" "
                            "the tail is P(X >= n_lower).", name="wrong tail"),
        Mistake(p_value(lambda k, n: 0.5 * math.erfc((k - n / 2) / math.sqrt(n / 2) if n else 0.0)), "You used the normal approximation. With a few tens of pairs it is off by a noticeable "
                        "amount; sum the binomial probabilities exactly (math.comb).", name="normal approximation"),
    ]
    return check(student_function, sign_test, _sign_cases(seed), rtol=1e-9, atol=1e-12, name="sign_test",
                 mistakes=mistakes, output_names=("n_lower", "n_decided", "p_value"))


def _bootstrap_cases(seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = []
    # Even n and n_boot with 0.025 (n_boot - 1) not an integer: the medians of the resamples take many values, so
    # sorting and indexing instead of np.quantile (which interpolates) is off at every seed.
    for n, effect, n_boot in ((10, -0.2, 500), (7, 0.1, 1000), (20, -0.5, 2000), (31, 0.0, 800), (40, -0.1, 999),
                              (120, 0.2, 1499), (200, 0.0, 1999)):
        a, b = _paired_trials(rng, n, effect, decimals=6)
        cases.append(Case((a, b, n_boot, int(rng.integers(0, 1000))),
                          label=f"{n} paired trials, {n_boot} resamples, seed {seed}"))
    return cases


def _interval(a, b, n_boot, seed, *, statistic=np.median, transform=np.log, back=np.exp, quantiles=(0.025, 0.975),
              percentile=False, transposed=False):
    values = transform(a / b)
    n = values.size
    rng = np.random.default_rng(seed)
    if transposed:
        stats = statistic(values[rng.integers(0, n, size=(n, n_boot))], axis=0)
    else:
        stats = statistic(values[rng.integers(0, n, size=(n_boot, n))], axis=1)
    q = np.percentile(stats, list(quantiles)) if percentile else np.quantile(stats, list(quantiles))
    low, high = back(q)
    return float(low), float(high)


def _identity(x):
    return x


@exercise("ex-mc-bootstrap", 6, "bootstrap_ratio_interval", "How sure is a median ratio? A bootstrap interval")
def check_bootstrap_ratio_interval(student_function, *, seed: int = 0) -> CheckResult:
    """Check ``bootstrap_ratio_interval(a, b, n_boot, seed) -> (low, high)``."""

    def ratio_of_medians(a, b, n_boot, seed):
        n = a.size
        index = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
        ratios = np.median(a[index], axis=1) / np.median(b[index], axis=1)
        low, high = np.quantile(ratios, [0.025, 0.975])
        return float(low), float(high)

    mistakes = [
        Mistake(lambda a, b, n_boot, seed: _interval(a, b, n_boot, seed, percentile=True, quantiles=(0.025, 0.975)),
                "np.percentile takes percents: np.percentile(x, [0.025, 0.975]) are the 0.025th and 0.975th percentiles, "
                "near the minimum. Use np.quantile(x, [0.025, 0.975]) or np.percentile(x, [2.5, 97.5]).",
                name="percentile given fractions"),
        Mistake(lambda a, b, n_boot, seed: _interval(a, b, n_boot, seed, quantiles=(0.05, 0.95)),
                "You took the 5 % and 95 % quantiles: that is a 90 % interval. A 95 % interval leaves 2.5 % on each side.",
                name="90 % instead of 95 % interval"),
        Mistake(lambda a, b, n_boot, seed: _interval(a, b, n_boot, seed, statistic=np.mean),
                "You bootstrapped the mean of log(a/b), not its median.", name="mean instead of median"),
        Mistake(lambda a, b, n_boot, seed: _interval(a, b, n_boot, seed, transform=_identity, back=_identity),
                "You took the medians of a/b itself. Work with log(a/b) (a ratio of 2 and of 1/2 are equally far "
                "from 1 there) and return exp of the quantiles; with an even number of pairs the two differ.",
                name="ratios without the log"),
        Mistake(lambda a, b, n_boot, seed: _interval(a, b, n_boot, seed, back=_identity),
                "You returned the interval of the median *log* ratio: take exp of the two quantiles.", name="exp forgotten"),
        Mistake(lambda a, b, n_boot, seed: _interval(a, b, n_boot, seed, transposed=True),
                "You drew the indexes as an (n, n_boot) array: the same generator then gives other resamples. Draw "
                "integers(0, n, size=(n_boot, n)) — one row per resample — and take the median along axis 1.",
                name="indexes drawn as (n, n_boot)"),
        Mistake(ratio_of_medians,
                "You bootstrapped the ratio of the medians, median(a)/median(b). The pairs share a campaign: compare "
                "them pair by pair, the median of a_i/b_i.", name="ratio of medians instead of median of ratios"),
    ]
    return check(student_function, bootstrap_ratio_interval, _bootstrap_cases(seed), rtol=1e-9, atol=1e-12,
                 name="bootstrap_ratio_interval", mistakes=mistakes, output_names=("low", "high"))
