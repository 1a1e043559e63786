"""Tempered SMC sampler: exact posterior on a linear-Gaussian problem, temperature schedule, seeds, numerics."""

import numpy as np
import pytest
from particles_linear_gaussian import LinearGaussian
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from kincal.particles.cloud import Gaussian, weighted_mean_cov
from kincal.particles.smc import TemperingWarning, next_temperature, smc_sampler


def _sharp_problem(seed=8):
    # The problem on which the memoir's static filter collapses (test_particles_filter).
    return LinearGaussian.make(np.random.default_rng(seed), d=2, n_steps=200, sigma=0.1)


def _evidence(problem):
    """Exact log ∫ p(x) L(x) dx for the *unnormalised* likelihood the helper uses (no 2πσ² factors)."""
    Hs = problem.H.reshape(-1, problem.H.shape[-1])
    cov = Hs @ problem.P0 @ Hs.T + problem.sigma**2 * np.eye(Hs.shape[0])
    log_py = multivariate_normal(Hs @ problem.m0, cov).logpdf(problem.y.ravel())
    return log_py + 0.5 * Hs.shape[0] * np.log(2 * np.pi * problem.sigma**2)


def _assert_within_5_standard_errors(runs, exact_mean, exact_cov):
    """Weighted mean and variance of each seeded run; their averages within 5 standard errors of the exact ones."""
    moments = [weighted_mean_cov(run.particles, run.weights) for run in runs]
    means = np.array([mean for mean, _ in moments])
    variances = np.array([np.diag(cov) for _, cov in moments])
    for est, exact in ((means, exact_mean), (variances, np.diag(exact_cov))):
        se = est.std(axis=0, ddof=1) / np.sqrt(len(est))
        assert np.all(np.abs(est.mean(axis=0) - exact) <= 5 * se), (est.mean(axis=0), exact, se)
    return means, variances


@pytest.mark.parametrize("kernel", ["mixed", "random-walk"])
def test_smc_matches_exact_posterior_where_the_filter_collapses(kernel):
    """Mean and variance within 5 standard errors over 8 seeded replications, and a small MC error."""
    problem = _sharp_problem()
    exact_mean, exact_cov = problem.posterior
    prior = Gaussian(problem.m0, problem.P0)
    runs = []
    n_particles = 1000 if kernel == "mixed" else 500  # the random walk needs more sweeps: keep the test fast
    for seed in range(8):
        run = smc_sampler(
            problem.log_likelihood, prior, np.random.default_rng(seed), n_particles=n_particles, kernel=kernel
        )
        assert run.reached_one
        runs.append(run)
    means, variances = _assert_within_5_standard_errors(runs, exact_mean, exact_cov)
    sd = np.sqrt(np.diag(exact_cov))
    assert np.all(means.std(axis=0) < 0.15 * sd)
    assert np.all(np.abs(variances / np.diag(exact_cov) - 1.0) < 0.35)


def test_smc_evidence_and_reference_bridge():
    """Starting from a reference q0 ≠ prior (shifted, wider) still targets prior × likelihood."""
    problem = LinearGaussian.make(np.random.default_rng(3), d=3, n_steps=30, sigma=0.3)
    exact_mean, exact_cov = problem.posterior
    prior = Gaussian(problem.m0, problem.P0)
    reference = Gaussian(exact_mean + 2 * np.sqrt(np.diag(exact_cov)), 9 * exact_cov)
    estimates, evidences = [], []
    for seed in range(6):
        run = smc_sampler(
            problem.log_likelihood, reference, np.random.default_rng(seed), n_particles=800, log_prior=prior.logpdf
        )
        estimates.append(weighted_mean_cov(run.particles, run.weights)[0])
        evidences.append(run.log_evidence)
    sd = np.sqrt(np.diag(exact_cov))
    estimates = np.array(estimates)
    se = estimates.std(axis=0, ddof=1) / np.sqrt(len(estimates))
    assert np.all(np.abs(estimates.mean(axis=0) - exact_mean) <= 5 * se + 0.02 * sd)
    exact_log_z = _evidence(problem)
    ev = np.array(evidences)
    assert abs(ev.mean() - exact_log_z) <= 5 * ev.std(ddof=1) / np.sqrt(len(ev)) + 0.05


def test_tempering_reaches_exactly_one_with_target_ess():
    problem = _sharp_problem(seed=9)
    run = smc_sampler(
        problem.log_likelihood, Gaussian(problem.m0, problem.P0), np.random.default_rng(0), n_particles=500, target_ess=0.6
    )
    temps = run.temperatures
    assert temps[0] == 0.0 and temps[-1] == 1.0
    assert np.all(np.diff(temps) > 0)
    assert len(temps) > 3  # the data are not absorbed in one step
    # Every intermediate step keeps the ESS at the target (bisection), the last at least at it.
    np.testing.assert_allclose(run.ess[:-1] / 500, 0.6, atol=1e-6)
    assert run.ess[-1] / 500 >= 0.6 - 1e-9
    assert np.all(run.n_sweeps >= 2)


def test_next_temperature_bisection():
    rng = np.random.default_rng(1)
    ell = -0.5 * rng.chisquare(3, size=1000) * 1e4
    lam, ess = next_temperature(ell, 0.0, 0.5)
    assert 0 < lam < 1 and ess == pytest.approx(0.5, abs=1e-6)
    w = np.exp(lam * (ell - ell.max()))
    w /= w.sum()
    assert 1 / np.sum(w**2) / 1000 == pytest.approx(0.5, abs=1e-6)
    # A flat likelihood finishes at once, exactly at 1.
    assert next_temperature(np.zeros(10), 0.3, 0.5) == (1.0, 1.0)
    # Increments as small as needed for σ = 1e-6 mm (log-likelihoods ~ −1e12).
    lam, ess = next_temperature(ell * 1e8, 0.0, 0.5)
    assert 0 < lam < 1e-6 and ess == pytest.approx(0.5, abs=1e-6)
    # Zero-density particles are allowed.
    ell2 = ell.copy()
    ell2[:10] = -np.inf
    lam2, _ = next_temperature(ell2, 0.0, 0.5)
    assert 0 < lam2 < 1
    with pytest.raises(ValueError, match="NaN"):
        next_temperature(np.array([0.0, np.nan]), 0.0, 0.5)


def test_tiny_noise_sigma_stays_finite_and_correct():
    """σ = 1e-6 (a likelihood 1e12 times sharper than the prior): finite weights, correct posterior mean."""
    problem = LinearGaussian.make(np.random.default_rng(5), d=2, n_steps=20, sigma=1e-6)
    exact_mean, exact_cov = problem.posterior
    run = smc_sampler(
        problem.log_likelihood, Gaussian(problem.m0, problem.P0), np.random.default_rng(2), n_particles=400, max_steps=400
    )
    assert run.reached_one and run.temperatures[-1] == 1.0
    assert np.all(np.isfinite(run.weights)) and np.all(np.isfinite(run.particles))
    mean, _ = weighted_mean_cov(run.particles, run.weights)
    assert np.all(np.abs(mean - exact_mean) < 0.5 * np.sqrt(np.diag(exact_cov)))


def test_seeded_runs_identical_and_max_steps_warns():
    problem = LinearGaussian.make(np.random.default_rng(6), d=2, n_steps=50, sigma=0.2)
    prior = Gaussian(problem.m0, problem.P0)
    a = smc_sampler(problem.log_likelihood, prior, np.random.default_rng(4), n_particles=300)
    b = smc_sampler(problem.log_likelihood, prior, np.random.default_rng(4), n_particles=300)
    np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(a.temperatures, b.temperatures)
    assert a.log_evidence == b.log_evidence
    with pytest.warns(TemperingWarning, match="stopped"):
        c = smc_sampler(problem.log_likelihood, prior, np.random.default_rng(4), n_particles=300, max_steps=1)
    assert not c.reached_one and c.temperatures[-1] < 1.0
    with pytest.raises(ValueError, match="target_ess"):
        smc_sampler(problem.log_likelihood, prior, np.random.default_rng(4), target_ess=1.0)
    with pytest.raises(ValueError, match="kernel"):
        smc_sampler(problem.log_likelihood, prior, np.random.default_rng(4), kernel="hmc")


def test_evidence_matches_importance_sampling_identity_on_one_step():
    """With a flat-enough likelihood λ jumps to 1 at once and the evidence is the IS estimate."""
    problem = LinearGaussian.make(np.random.default_rng(7), d=2, n_steps=1, sigma=50.0)
    prior = Gaussian(problem.m0, problem.P0)
    rng = np.random.default_rng(8)
    run = smc_sampler(problem.log_likelihood, prior, rng, n_particles=2000, final_move=False)
    assert list(run.temperatures) == [0.0, 1.0]
    x = prior.sample(2000, np.random.default_rng(8))
    assert run.log_evidence == pytest.approx(logsumexp(problem.log_likelihood(x)) - np.log(2000), rel=1e-12)


def test_fixed_wrong_proposal_and_reference_still_give_the_exact_posterior():
    """A Laplace-like start that is off (shifted 1σ, too narrow) changes the speed, never the target."""
    problem = _sharp_problem(seed=10)
    exact_mean, exact_cov = problem.posterior
    sd = np.sqrt(np.diag(exact_cov))
    wrong = Gaussian(exact_mean + sd, 0.5 * exact_cov)
    prior = Gaussian(problem.m0, problem.P0)
    runs = []
    for seed in range(8):
        run = smc_sampler(problem.log_likelihood, wrong, np.random.default_rng(seed), n_particles=1000,
                          log_prior=prior.logpdf, proposal=wrong, n_moves=1)
        assert run.reached_one
        runs.append(run)
    _, variances = _assert_within_5_standard_errors(runs, exact_mean, exact_cov)
    assert np.all(np.abs(variances.mean(axis=0) / np.diag(exact_cov) - 1.0) < 0.15)
    with pytest.raises(ValueError, match="dimension"):
        smc_sampler(problem.log_likelihood, prior, np.random.default_rng(0), proposal=Gaussian(np.zeros(3), np.eye(3)))


def test_laplace_started_smc_matches_quadrature_on_a_curved_posterior():
    """A banana-shaped 2-D posterior, where the Laplace Gaussian is wrong: moments equal a grid quadrature's."""
    rng = np.random.default_rng(12)
    b, sigma = 1.5, 0.2
    t = rng.normal(size=(40, 2))
    x_true = np.array([0.6, -0.2])

    def h(x):  # (N, 2) -> (N, 40): y_k = t_k · (x1, x2 + b x1²)
        u = np.stack([x[..., 0], x[..., 1] + b * x[..., 0] ** 2], axis=-1)
        return u @ t.T

    y = h(x_true[None])[0] + sigma * rng.normal(size=40) * 4.0  # weak data: a curved posterior
    sigma_eff = 4.0 * sigma
    prior = Gaussian(np.zeros(2), np.eye(2))

    def log_likelihood(x):
        return -0.5 * np.sum((y - h(x)) ** 2, axis=-1) / sigma_eff**2

    grid = np.linspace(-4, 4, 801)
    g1, g2 = np.meshgrid(grid, grid, indexing="ij")
    pts = np.stack([g1.ravel(), g2.ravel()], axis=-1)
    lp = log_likelihood(pts) + prior.logpdf(pts)
    w = np.exp(lp - lp.max())
    w /= w.sum()
    exact_mean = w @ pts
    exact_var = w @ (pts - exact_mean) ** 2
    # A deliberately crude Gaussian start around the grid mode (what a Laplace fit would give).
    mode = pts[np.argmax(lp)]
    start = Gaussian(mode, np.diag(exact_var) * 0.5)
    means, variances = [], []
    for seed in range(8):
        run = smc_sampler(log_likelihood, start, np.random.default_rng(seed), n_particles=1000,
                          log_prior=prior.logpdf, proposal=start, n_moves=1)
        assert run.reached_one
        mean, cov = weighted_mean_cov(run.particles, run.weights)
        means.append(mean)
        variances.append(np.diag(cov))
    means, variances = np.array(means), np.array(variances)
    for est, exact in ((means, exact_mean), (variances, exact_var)):
        se = est.std(axis=0, ddof=1) / np.sqrt(len(est))
        assert np.all(np.abs(est.mean(axis=0) - exact) <= 5 * se + 0.02 * np.sqrt(exact_var)), (est.mean(0), exact, se)
