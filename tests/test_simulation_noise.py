"""Noise models (kincal.simulation.noise): location, spread, distribution, parser.

Tolerances are derived from the sample size: a z = 5 band on the sampling
distribution of each statistic (false-failure probability < 1e-6 per check),
and Kolmogorov–Smirnov tests against the stated distribution at alpha = 1e-6.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from kincal.simulation.noise import (
    Gaussian,
    GaussianOutliers,
    Laplace,
    NoiseSpecError,
    StudentT,
    TrackerAccuracy,
    parse_noise,
)

Z = 5.0
ALPHA = 1e-6
M = 60_000  # positions per test (3 M scalar errors)
TRACKER = np.array([3000.0, 0.0, 0.0])


def errors(model, seed, m=M, positions=None):
    rng = np.random.default_rng(seed)
    p = np.zeros((m, 3)) if positions is None else positions
    return model.sample(rng, p, TRACKER) - p


def assert_mean_zero(e, std):
    n = e.shape[0]
    assert np.all(np.abs(e.mean(axis=0)) <= Z * std / math.sqrt(n)), (e.mean(axis=0), std)


def assert_variance(e, var, fourth_moment):
    """Sample variance within Z sd of its sampling distribution, Var(s²) ≈ (μ4 − σ⁴)/n."""
    n = e.shape[0]
    tol = Z * np.sqrt((fourth_moment - var**2) / n)
    assert np.all(np.abs(e.var(axis=0, ddof=1) - var) <= tol), (e.var(axis=0, ddof=1), var, tol)


def assert_ks(sample, cdf):
    assert stats.kstest(sample, cdf).pvalue > ALPHA


def test_gaussian_location_spread_and_distribution():
    sigma = np.array([0.01, 0.02, 0.005])
    model = Gaussian(tuple(sigma))
    e = errors(model, 1)
    assert_mean_zero(e, sigma)
    assert_variance(e, sigma**2, 3 * sigma**4)
    for k in range(3):
        assert_ks(e[:, k], stats.norm(scale=sigma[k]).cdf)
    assert np.allclose(model.std(np.zeros((2, 3))), sigma)


def test_gaussian_default_is_the_memoirs_R():
    model = parse_noise("gaussian:0.01")
    assert model.describe()["covariance_mm2"] == pytest.approx([1e-4] * 3)


def test_student_t_scale_is_the_scale_not_the_std():
    model = StudentT(scale=0.01, nu=3.0)
    e = errors(model, 2).reshape(-1)
    dist = stats.t(df=3.0, scale=0.01)
    n = e.size
    # Location by the median (sd 1 / (2 f(0) sqrt(n))), spread by the quartiles.
    assert abs(np.median(e)) <= Z / (2 * dist.pdf(0.0) * math.sqrt(n))
    for p in (0.25, 0.75):
        q = dist.ppf(p)
        sd = math.sqrt(p * (1 - p) / n) / dist.pdf(q)
        assert abs(np.quantile(e, p) - q) <= Z * sd
    assert_ks(e, dist.cdf)
    assert model.std(np.zeros(3))[0] == pytest.approx(0.01 * math.sqrt(3.0))


def test_student_t_heavy_tails_have_no_std():
    model = StudentT(scale=0.01, nu=1.5)
    assert np.isinf(model.std(np.zeros(3))).all()
    assert model.describe()["std_mm"] is None
    assert_ks(errors(model, 3, m=20_000)[:, 0], stats.t(df=1.5, scale=0.01).cdf)


def test_laplace_sigma_is_the_std():
    sigma = 0.01
    e = errors(Laplace(sigma), 4)
    assert_mean_zero(e, sigma)
    assert_variance(e, sigma**2, 6 * sigma**4)  # Laplace kurtosis 6
    for k in range(3):
        assert_ks(e[:, k], stats.laplace(scale=sigma / math.sqrt(2)).cdf)


def test_outliers_mixture():
    s, f, so = 0.01, 0.05, 1.0
    model = GaussianOutliers(s, f, so)
    e = errors(model, 5)
    var = (1 - f) * s**2 + f * so**2
    mu4 = 3 * ((1 - f) * s**4 + f * so**4)
    assert_mean_zero(e, math.sqrt(var))
    assert_variance(e, var, mu4)
    for k in range(3):
        assert_ks(e[:, k], lambda x: (1 - f) * stats.norm.cdf(x / s) + f * stats.norm.cdf(x / so))
    # A measurement is an outlier as a whole: count those with |e| > 0.1 mm on
    # any axis (inliers: 10 sigma, never); binomial band on the fraction.
    flagged = np.mean(np.any(np.abs(e) > 0.1, axis=1))
    p_detect = 1 - (2 * stats.norm.cdf(0.1 / so) - 1) ** 3
    expected = f * p_detect
    assert abs(flagged - expected) <= Z * math.sqrt(expected * (1 - expected) / M)


def test_tracker_accuracy_grows_with_distance_as_stated():
    model = TrackerAccuracy(0.015, 0.006)  # MPE: sigma = U / 2
    near = TRACKER + np.array([-1000.0, 0.0, 0.0])  # 1 m
    far = TRACKER + np.array([-6000.0, 0.0, 0.0])  # 6 m
    for point, distance in ((near, 1.0), (far, 6.0)):
        positions = np.broadcast_to(point, (M, 3)).copy()
        e = errors(model, 6, positions=positions)
        sigma = (0.015 + 0.006 * distance) / 2
        assert np.allclose(model.std(positions, TRACKER), sigma)
        assert_mean_zero(e, sigma)
        assert_variance(e, sigma**2, 3 * sigma**4)
        assert_ks(e[:, 1] / sigma, stats.norm.cdf)


def test_tracker_sigma_interpretation():
    model = parse_noise("tracker:0.015:0.006:sigma")
    assert model.std(np.zeros((1, 3)), np.array([2000.0, 0.0, 0.0]))[0, 0] == pytest.approx(0.015 + 0.012)


def test_tracker_needs_the_tracker_position():
    with pytest.raises(ValueError, match="tracker position"):
        TrackerAccuracy().sample(np.random.default_rng(0), np.zeros((2, 3)))


def test_sample_keeps_shape_and_is_seeded():
    model = parse_noise("student-t:0.01:3")
    p = np.arange(24.0).reshape(2, 4, 3)
    a = model.sample(np.random.default_rng(9), p)
    b = model.sample(np.random.default_rng(9), p)
    assert a.shape == p.shape and np.array_equal(a, b)


def test_sample_rejects_global_state():
    with pytest.raises(TypeError, match="Generator"):
        Gaussian().sample(np.random, np.zeros((1, 3)))


@pytest.mark.parametrize("spec, cls, attrs", [
    ("gaussian:0.01", Gaussian, {"sigma": (0.01, 0.01, 0.01)}),
    ("gaussian:0.01,0.02,0.03", Gaussian, {"sigma": (0.01, 0.02, 0.03)}),
    ("student-t:0.01:3", StudentT, {"scale": 0.01, "nu": 3.0}),
    ("outliers:0.01:0.05:1.0", GaussianOutliers, {"sigma": 0.01, "fraction": 0.05, "outlier_sigma": 1.0}),
    ("laplace:0.01", Laplace, {"sigma": 0.01}),
    ("tracker:0.015:0.006", TrackerAccuracy, {"a": 0.015, "b": 0.006, "interpretation": "mpe"}),
    (" Tracker:0.015:0.006:sigma ", TrackerAccuracy, {"interpretation": "sigma"}),
])
def test_parse_noise(spec, cls, attrs):
    model = parse_noise(spec)
    assert isinstance(model, cls)
    for key, value in attrs.items():
        assert getattr(model, key) == value
    assert parse_noise(model.spec) == model
    assert model.describe()["spec"] == model.spec


@pytest.mark.parametrize("spec, message", [
    ("", "non-empty"),
    ("gauss:0.01", "unknown model 'gauss'"),
    ("gaussian", r"gaussian takes SIGMA \| SX,SY,SZ .* got 0 field"),
    ("gaussian:0.01:3", "got 2 field"),
    ("gaussian:0.01,0.02", "one sigma or three"),
    ("gaussian:abc", "sigma must be a number, got 'abc'"),
    ("gaussian:-0.01", "non-negative"),
    ("gaussian:nan", "must be finite"),
    ("student-t:0.01", "student-t takes SCALE:NU"),
    ("student-t:0.01:0", "degrees of freedom"),
    ("outliers:0.01:1.5:1.0", r"fraction must be in \[0, 1\]"),
    ("laplace:x", "sigma must be a number"),
    ("tracker:0.015:0.006:typical", "interpretation must be 'mpe' or 'sigma'"),
])
def test_parse_noise_errors(spec, message):
    with pytest.raises(NoiseSpecError, match=message):
        parse_noise(spec)
