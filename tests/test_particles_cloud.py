"""Weighted clouds: Gaussian reference, weighted moments and quantiles, robust Cholesky."""

import numpy as np
import pytest
from scipy import stats

from kincal.particles.cloud import Gaussian, robust_cholesky, summarize_cloud, weighted_mean_cov, weighted_quantiles


def test_gaussian_logpdf_and_sampling():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(4, 4))
    cov = a @ a.T + np.eye(4)
    g = Gaussian(rng.normal(size=4), cov)
    x = rng.normal(size=(30, 4))
    np.testing.assert_allclose(g.logpdf(x), stats.multivariate_normal(g.mean, cov).logpdf(x), rtol=1e-10)
    draws = g.sample(20000, np.random.default_rng(1))
    np.testing.assert_allclose(np.cov(draws.T), cov, atol=0.1 * np.abs(cov).max())
    np.testing.assert_array_equal(g.sample(5, np.random.default_rng(3)), g.sample(5, np.random.default_rng(3)))


def test_robust_cholesky_handles_singular_matrices():
    v = np.array([[1.0, 2.0, 3.0]]).T
    singular = v @ v.T
    lower = robust_cholesky(singular)
    assert np.allclose(np.triu(lower, 1), 0.0)
    np.testing.assert_allclose(lower @ lower.T, singular, atol=1e-9)
    with pytest.raises(ValueError, match="zero"):
        robust_cholesky(np.zeros((2, 2)))


def test_weighted_moments_equal_duplicated_cloud():
    """Integer weights behave like duplicated particles."""
    rng = np.random.default_rng(2)
    x = rng.normal(size=(6, 3))
    copies = np.array([1, 3, 2, 1, 4, 1])
    w = copies / copies.sum()
    dup = np.repeat(x, copies, axis=0)
    mean, cov = weighted_mean_cov(x, w)
    np.testing.assert_allclose(mean, dup.mean(axis=0))
    np.testing.assert_allclose(cov, np.cov(dup.T, bias=True))


def test_weighted_quantiles_reduce_to_hazen_for_equal_weights():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(101, 2))
    w = np.full(101, 1 / 101)
    p = [0.025, 0.5, 0.975]
    np.testing.assert_allclose(weighted_quantiles(x, w, p), np.quantile(x, p, axis=0, method="hazen"))


def test_credible_interval_coverage_of_a_normal_cloud():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(200000, 1))
    s = summarize_cloud(x, np.full(x.shape[0], 1 / x.shape[0]), credible_level=0.9)
    assert s["lower"][0] == pytest.approx(stats.norm.ppf(0.05), abs=0.02)
    assert s["upper"][0] == pytest.approx(stats.norm.ppf(0.95), abs=0.02)
    with pytest.raises(ValueError, match="credible_level"):
        summarize_cloud(x, np.full(x.shape[0], 1 / x.shape[0]), credible_level=1.0)
