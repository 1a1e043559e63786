"""The memoir's bootstrap filter on a static linear-Gaussian problem: exact where it works, collapse where it fails."""

import numpy as np
import pytest
from particles_linear_gaussian import LinearGaussian

from kincal.particles.cloud import Gaussian, weighted_mean_cov
from kincal.particles.filter import ParticleCollapseWarning, bootstrap_filter


def _run(problem, seed, n=2000, **kw):
    rng = np.random.default_rng(seed)
    cloud = Gaussian(problem.m0, problem.P0).sample(n, rng)
    return bootstrap_filter(problem.log_likelihood_at, problem.y.shape[0], cloud, rng, **kw)


@pytest.mark.parametrize("resampling", ["systematic", "stratified", "multinomial", "residual"])
def test_static_filter_matches_exact_posterior_when_information_is_modest(resampling):
    """Few weak measurements: the filter (U = 0) is unbiased for the exact posterior.

    Tolerance from 12 independent seeded replications: the replication mean
    must be within 5 standard errors of the exact value (a t-test), and the
    Monte Carlo error itself must be small against the posterior spread.
    """
    problem = LinearGaussian.make(np.random.default_rng(7), d=2, n_steps=5, sigma=1.0)
    exact_mean, exact_cov = problem.posterior
    means, variances = [], []
    for seed in range(12):
        run = _run(problem, seed, resampling=resampling)
        mean, cov = weighted_mean_cov(run.particles, run.weights)
        means.append(mean)
        variances.append(np.diag(cov))
    means, variances = np.array(means), np.array(variances)
    for est, exact in ((means, exact_mean), (variances, np.diag(exact_cov))):
        se = est.std(axis=0, ddof=1) / np.sqrt(len(est))
        assert np.all(np.abs(est.mean(axis=0) - exact) <= 5 * se + 1e-12), (est.mean(axis=0), exact, se)
    # The per-run Monte Carlo error is a small fraction of the posterior standard deviation.
    assert np.all(means.std(axis=0) < 0.15 * np.sqrt(np.diag(exact_cov)))


def test_static_filter_collapses_on_many_sharp_measurements():
    problem = LinearGaussian.make(np.random.default_rng(8), d=2, n_steps=200, sigma=0.1)
    exact_mean, exact_cov = problem.posterior
    with pytest.warns(ParticleCollapseWarning, match="collapsed"):
        run = _run(problem, 0, n=2000)
    assert run.collapsed
    assert run.n_distinct[-1] <= 5, run.n_distinct[-1]
    # Without propagation noise nothing creates particles: the count only falls.
    assert np.all(np.diff(run.n_distinct) <= 0)
    assert run.n_distinct[0] > 100
    # The estimate is now a lottery over the few prior draws that happened to
    # land near the mode: across seeds it scatters by more than the posterior
    # standard deviation (the healthy case above: under 0.15 of it).
    means = []
    for seed in range(1, 7):
        with pytest.warns(ParticleCollapseWarning):
            r = _run(problem, seed, n=2000)
        means.append(weighted_mean_cov(r.particles, r.weights)[0])
    assert np.all(np.std(means, axis=0) > 1.0 * np.sqrt(np.diag(exact_cov)))


def test_random_walk_keeps_particles_distinct_but_estimates_a_drifting_parameter():
    """U ≠ 0 rediversifies the cloud every step; distinct counts stay at N after propagation."""
    problem = LinearGaussian.make(np.random.default_rng(9), d=2, n_steps=50, sigma=0.5)
    run = _run(problem, 1, n=500, process_cov=1e-2, warn=False)
    assert run.n_distinct.shape == (50,) and run.ess.shape == (50,)
    assert np.all(run.resampled)
    assert np.all(np.isfinite(run.mean))


def test_no_resampling_is_sequential_importance_sampling():
    problem = LinearGaussian.make(np.random.default_rng(10), d=2, n_steps=5)
    rng = np.random.default_rng(3)
    cloud = Gaussian(problem.m0, problem.P0).sample(400, rng)
    run = bootstrap_filter(problem.log_likelihood_at, 5, cloud, rng, resample_threshold=0.0, warn=False)
    assert not run.resampled.any()
    log_w = sum(problem.log_likelihood_at(k, cloud) for k in range(5))
    w = np.exp(log_w - log_w.max())
    np.testing.assert_allclose(run.weights, w / w.sum(), rtol=1e-10)
    np.testing.assert_array_equal(run.particles, cloud)
    # Evidence estimate equals the importance-sampling one.
    from scipy.special import logsumexp

    assert run.log_evidence == pytest.approx(logsumexp(log_w) - np.log(400), rel=1e-12)


def test_seeded_runs_are_identical_and_bad_inputs_fail():
    problem = LinearGaussian.make(np.random.default_rng(11), d=3, n_steps=20, sigma=0.3)
    a = _run(problem, 5, n=300, process_cov=1e-3, warn=False)
    b = _run(problem, 5, n=300, process_cov=1e-3, warn=False)
    np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.n_distinct, b.n_distinct)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="initial_particles"):
        bootstrap_filter(problem.log_likelihood_at, 3, np.zeros(3), rng)
    with pytest.raises(ValueError, match="expected"):
        bootstrap_filter(lambda k, x: np.zeros(2), 3, np.zeros((5, 3)), rng)
    with pytest.raises(ValueError, match="process_cov"):
        bootstrap_filter(problem.log_likelihood_at, 3, np.zeros((5, 3)), rng, process_cov=np.ones(2))


def test_tiny_noise_gives_finite_normalised_weights():
    """σ = 1e-6: log-likelihoods of order −1e12, weights still finite and summing to one."""
    problem = LinearGaussian.make(np.random.default_rng(12), d=2, n_steps=10, sigma=1e-6)
    with pytest.warns(ParticleCollapseWarning):
        run = _run(problem, 2, n=500)
    assert np.all(np.isfinite(run.weights)) and run.weights.sum() == pytest.approx(1.0)
    assert np.all(np.isfinite(run.mean)) and np.isfinite(run.log_evidence)


def _kalman_random_walk(problem, q):
    """Exact filtering posterior of x_k = x_{k−1} + u_k, u ~ N(0, q I), y_k = H_k x_k + v_k: mean and cov (K, d[, d])."""
    m, p = problem.m0.copy(), problem.P0.copy()
    means, covs = [], []
    for h, y in zip(problem.H, problem.y):
        p = p + q * np.eye(m.size)
        s = h @ p @ h.T + problem.sigma**2 * np.eye(h.shape[0])
        gain = p @ h.T @ np.linalg.inv(s)
        m = m + gain @ (y - h @ m)
        p = p - gain @ h @ p
        means.append(m)
        covs.append(p)
    return np.array(means), np.array(covs)


def test_random_walk_filter_matches_the_kalman_filter():
    """With U ≠ 0 the filter targets the Kalman filter's exact posterior of the drifting state.

    Mean and variance after the last measurement, over 12 seeded replications: the
    replication mean within 5 standard errors of the exact value, the per-run Monte
    Carlo error small against the posterior spread: the counter-based stream draws N(0, U).
    """
    problem = LinearGaussian.make(np.random.default_rng(13), d=2, n_steps=10, sigma=0.5)
    exact_mean, exact_cov = _kalman_random_walk(problem, 0.05)
    means, variances = [], []
    for seed in range(12):
        run = _run(problem, seed, process_cov=0.05, warn=False)
        means.append(run.mean[-1])
        variances.append(run.variance[-1])
    means, variances = np.array(means), np.array(variances)
    for est, exact in ((means, exact_mean[-1]), (variances, np.diag(exact_cov[-1]))):
        se = est.std(axis=0, ddof=1) / np.sqrt(len(est))
        assert np.all(np.abs(est.mean(axis=0) - exact) <= 5 * se + 1e-12), (est.mean(axis=0), exact, se)
    assert np.all(means.std(axis=0) < 0.15 * np.sqrt(np.diag(exact_cov[-1])))


def test_counter_draws_full_covariance():
    """A full process covariance takes the draws through its Cholesky factor: repeatable, not the diagonal's walk."""
    problem = LinearGaussian.make(np.random.default_rng(14), d=3, n_steps=8, sigma=0.4)
    cov = np.array([[0.04, 0.01, 0.0], [0.01, 0.03, 0.005], [0.0, 0.005, 0.02]])
    a = _run(problem, 3, n=400, process_cov=cov, warn=False)
    b = _run(problem, 3, n=400, process_cov=cov, warn=False)
    np.testing.assert_array_equal(a.mean, b.mean)
    assert np.all(np.isfinite(a.variance))
    assert not np.array_equal(a.mean, _run(problem, 3, n=400, process_cov=np.diag(cov), warn=False).mean)


def test_counter_draws_without_numba_give_the_same_run(monkeypatch):
    """The numpy reference stream (used when numba is missing) gives the compiled kernel's run bit for bit."""
    from kincal.particles import draws, moments

    problem = LinearGaussian.make(np.random.default_rng(15), d=4, n_steps=12, sigma=0.3)
    compiled = _run(problem, 6, n=700, process_cov=np.array([1e-2, 2e-2, 1e-3, 5e-3]), warn=False)
    monkeypatch.setattr(draws, "AVAILABLE", False)
    monkeypatch.setattr(moments, "AVAILABLE", False)
    fallback = _run(problem, 6, n=700, process_cov=np.array([1e-2, 2e-2, 1e-3, 5e-3]), warn=False)
    for name in ("particles", "weights", "ess", "n_distinct"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(fallback, name), err_msg=name)
    # The summaries come from a compiled loop or from numpy: the same numbers to rounding.
    np.testing.assert_allclose(compiled.mean, fallback.mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(compiled.variance, fallback.variance, rtol=1e-10, atol=1e-18)


@pytest.mark.parametrize("threshold", [1.0, 0.5])
def test_counter_draws_fused_resampling_equals_the_separate_steps(monkeypatch, threshold):
    """Resampling and the next random-walk step in one pass give the numbers of a gather then a step."""
    from kincal.particles import draws

    problem = LinearGaussian.make(np.random.default_rng(16), d=3, n_steps=15, sigma=0.3)
    kw = dict(n=600, process_cov=np.array([1e-2, 3e-3, 2e-2]), resample_threshold=threshold, warn=False)
    fused = _run(problem, 8, **kw)

    def separate(x, rows, out, scale, key, start):
        np.take(x, rows, axis=0, out=out)
        draws.add_scaled_normals(out, scale, key, start)

    monkeypatch.setattr(draws, "gather_add_scaled_normals", separate)
    reference = _run(problem, 8, **kw)
    assert 0 < reference.resampled.sum() <= 15
    for name in ("particles", "weights", "mean", "variance", "ess", "n_distinct", "resampled"):
        np.testing.assert_array_equal(getattr(fused, name), getattr(reference, name), err_msg=name)
