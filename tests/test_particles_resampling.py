"""Resampling schemes: particle count, unbiasedness, determinism, log-weight numerics."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from kincal.particles.resampling import (
    RESAMPLERS,
    effective_sample_size,
    get_resampler,
    normalize_log_weights,
    residual_resample,
)

SCHEMES = sorted(RESAMPLERS)


def _weights(raw):
    w = np.asarray(raw, dtype=float)
    return w / w.sum()


@settings(max_examples=60, deadline=None)
@given(
    raw=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=80).filter(lambda v: sum(v) > 1e-6),
    seed=st.integers(0, 2**32 - 1),
    scheme=st.sampled_from(SCHEMES),
)
def test_resamplers_keep_count_and_never_pick_zero_weights(raw, seed, scheme):
    w = _weights(raw)
    idx = get_resampler(scheme)(w, np.random.default_rng(seed))
    assert idx.shape == w.shape
    assert idx.dtype.kind == "i"
    assert np.all((idx >= 0) & (idx < w.size))
    assert np.all(w[idx] > 0), "a zero-weight particle was resampled"


@pytest.mark.parametrize("scheme", SCHEMES)
def test_resamplers_are_unbiased(scheme):
    """Mean copies over R seeded draws equal N w within 5 standard errors.

    The standard error uses the larger of the observed variance of the counts
    and the multinomial variance N w (1 − w), an upper bound for all four
    schemes (Douc, Cappé & Moulines 2005; systematic counts are floor or ceil
    of N w, variance f(1 − f) ≤ N w (1 − w)), so rarely drawn particles are
    not given a zero tolerance.
    """
    rng = np.random.default_rng(20240501)
    n = 12
    w = _weights(rng.gamma(0.7, size=n) + np.r_[0.0, 1e-3, np.zeros(n - 2)])
    resample = RESAMPLERS[scheme]
    repeats = 3000
    counts = np.empty((repeats, n))
    for r in range(repeats):
        counts[r] = np.bincount(resample(w, rng), minlength=n)
    assert np.all(counts.sum(axis=1) == n)
    mean = counts.mean(axis=0)
    expected = n * w
    variance = np.maximum(counts.var(axis=0, ddof=1), expected * (1.0 - w))
    tol = 5.0 * np.sqrt(variance / repeats)
    assert np.all(np.abs(mean - expected) <= tol), (scheme, mean - expected, tol)


def test_systematic_and_residual_counts_are_floor_or_ceil_of_nw():
    rng = np.random.default_rng(3)
    w = _weights(rng.random(50))
    n = w.size
    for scheme in ("systematic", "residual"):
        for _ in range(200):
            c = np.bincount(RESAMPLERS[scheme](w, rng), minlength=n)
            assert np.all(c >= np.floor(n * w))
            if scheme == "systematic":
                assert np.all(c <= np.ceil(n * w))


def test_variance_ordering_multinomial_above_residual_and_systematic():
    """Residual and systematic resampling add less noise than multinomial (Douc et al. 2005)."""
    rng = np.random.default_rng(11)
    w = _weights(rng.random(40) ** 3)
    var = {}
    for scheme in SCHEMES:
        counts = np.array([np.bincount(RESAMPLERS[scheme](w, rng), minlength=w.size) for _ in range(1500)])
        var[scheme] = counts.var(axis=0).sum()
    assert var["residual"] < var["multinomial"]
    assert var["stratified"] < var["multinomial"]
    assert var["systematic"] < var["multinomial"]


@pytest.mark.parametrize("scheme", SCHEMES)
def test_resamplers_are_deterministic_given_the_seed(scheme):
    w = _weights(np.random.default_rng(0).random(100))
    a = RESAMPLERS[scheme](w, np.random.default_rng(42))
    b = RESAMPLERS[scheme](w, np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)


def test_filterpy_residual_resample_is_biased_ours_is_not():
    """filterpy 2.0 normalises w − floor(N w) instead of N w − floor(N w).

    With w = (3, 3, 1, 1)/8 and N = 4, the residuals it normalises are negative
    for particles 0 and 1, and its cumulative sum reaches 1 before particle 2:
    particles 2 and 3 (expected 0.5 copies each) never get one, whatever the
    random numbers.  (filterpy draws from the global ``np.random`` state; the
    outcome here does not depend on it.)
    """
    filterpy_resampling = pytest.importorskip("filterpy.monte_carlo.resampling")
    w = np.array([3, 3, 1, 1]) / 8.0
    theirs = np.array([np.bincount(filterpy_resampling.residual_resample(w), minlength=4) for _ in range(200)])
    assert np.all(theirs[:, 2:] == 0)
    rng = np.random.default_rng(5)
    ours = np.array([np.bincount(residual_resample(w, rng), minlength=4) for _ in range(4000)])
    se = np.sqrt(4 * w * (1 - w) / len(ours))  # multinomial bound on the variance
    assert np.all(np.abs(ours.mean(axis=0) - 4 * w) <= 5 * se)


def test_residual_inner_schemes_and_bad_inputs():
    rng = np.random.default_rng(0)
    w = _weights(rng.random(30))
    for inner in ("multinomial", "stratified", "systematic"):
        assert residual_resample(w, rng, residual_scheme=inner).size == 30
    with pytest.raises(ValueError, match="residual_scheme"):
        residual_resample(w, rng, residual_scheme="bogus")
    with pytest.raises(ValueError, match="sum to 1"):
        RESAMPLERS["systematic"](np.array([0.5, 0.2]), rng)
    with pytest.raises(ValueError, match="non-negative"):
        RESAMPLERS["systematic"](np.array([1.5, -0.5]), rng)
    with pytest.raises(ValueError, match="unknown resampling"):
        get_resampler("nope")


def test_effective_sample_size_limits():
    assert effective_sample_size(np.full(50, 0.02)) == pytest.approx(50)
    one_hot = np.zeros(50)
    one_hot[7] = 1.0
    assert effective_sample_size(one_hot) == 1.0
    w = _weights(np.random.default_rng(1).random(50))
    assert 1.0 <= effective_sample_size(w) <= 50


def test_normalize_log_weights_survives_sharp_likelihoods():
    """σ = 1e-6 mm and mm-sized residuals give log-weights of order −1e12: still finite weights."""
    rng = np.random.default_rng(4)
    residuals = rng.normal(scale=1.0, size=(1000, 3))  # mm
    log_w = -0.5 * np.sum(residuals**2, axis=1) / (1e-6) ** 2
    w, log_total = normalize_log_weights(log_w)
    assert np.all(np.isfinite(w)) and np.isfinite(log_total)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    assert w.max() == 1.0 and w.argmax() == np.argmax(log_w)
    w2, _ = normalize_log_weights(np.r_[-np.inf, 0.0, np.log(3.0)])
    np.testing.assert_allclose(w2, [0.0, 0.25, 0.75])


def test_normalize_log_weights_rejects_bad_input():
    with pytest.raises(ValueError, match="all particles have zero likelihood"):
        normalize_log_weights(np.full(3, -np.inf))
    with pytest.raises(ValueError, match="likelihood evaluation failed"):
        normalize_log_weights(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="likelihood evaluation failed"):
        normalize_log_weights(np.array([0.0, np.inf]))


class _AlmostOneRng:
    """A stand-in generator whose uniform draw is the largest double below 1."""

    def random(self, size=None):
        value = np.nextafter(1.0, 0.0)
        return value if size is None else np.full(size, value)

    def uniform(self, low=0.0, high=1.0, size=None):
        return low + (high - low) * self.random(size)


@pytest.mark.parametrize("scheme", ["systematic_resample", "stratified_resample"])
def test_draw_rounding_up_to_one_stays_in_range(scheme):
    """(N - 1 + u) / N rounds to 1.0 for u = 1 - 2**-53: the index must still be < N (found in review)."""
    import kincal.particles.resampling as resampling

    for weights in ([0.5, 0.5], [0.2, 0.8, 0.0]):
        idx = getattr(resampling, scheme)(np.array(weights), _AlmostOneRng())
        assert idx.max() < len(weights)
        assert np.all(np.array(weights)[idx] > 0)


def test_normalize_log_weights_total_is_scipy_logsumexp():
    lw = np.random.default_rng(2).normal(scale=300.0, size=100)
    lw[3] = -np.inf
    w, total = normalize_log_weights(lw)
    assert total == pytest.approx(logsumexp(lw), rel=1e-12)
    np.testing.assert_allclose(w, np.exp(lw - logsumexp(lw)), rtol=1e-12, atol=1e-300)


def test_compiled_search_gives_the_searchsorted_indexes(monkeypatch):
    """The merge used when numba is installed returns numpy's searchsorted indexes exactly."""
    from kincal.particles import resampling as R

    numba = pytest.importorskip("numba")  # imported: the compiled merge is then used
    assert numba is not None and R._merge() is not None
    rng = np.random.default_rng(21)
    for n in (1, 2, 17, 5000):
        w = rng.dirichlet(np.full(n, 0.3))
        w[rng.random(n) < 0.3] = 0.0  # zero-weight particles are never chosen
        if w.sum() == 0:
            w[0] = 1.0
        w /= w.sum()
        c = R._cumulative(w)
        for u in (np.sort(rng.random(n)), (np.arange(n) + rng.random()) / n, np.full(n, c[0]), rng.random(n)):
            expected = np.searchsorted(c, np.minimum(u, np.nextafter(1.0, 0.0)), side="right")
            np.testing.assert_array_equal(R._search(c, u), expected)  # unsorted u: the searchsorted fallback
        for scheme in R.RESAMPLERS.values():
            compiled = scheme(w, np.random.default_rng(n))
            monkeypatch.setattr(R, "_merge", lambda: None)
            reference = scheme(w, np.random.default_rng(n))
            monkeypatch.undo()
            np.testing.assert_array_equal(compiled, reference)
