"""Registered particle methods (pf-memoir, smc, ekf+pf) on the RS10N calibration problem."""

import json
import warnings

import numpy as np
import pytest

from kincal.calibration import available_methods, calibrate
from kincal.calibration.particle import CalibrationTarget
from kincal.model.error_model import CalibrationModel
from kincal.particles.filter import ParticleCollapseWarning
from kincal.particles.likelihood import PositionLikelihood
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign

MASK = ["a1", "a2", "d4", "theta2"]  # well-identified parameters: a near-Gaussian posterior
SIGMA = 0.01  # mm, the memoir's R = 1e-4 I3


@pytest.fixture(scope="module")
def campaign():
    """30 poses; the true arm deviates only in the masked parameters, so the masked model is well specified."""
    truth = {"a1": 0.3, "a2": -0.2, "d4": 0.25, "theta2": 1e-3}
    ident, _ = simulate_campaign(rs10n(), truth=truth, n_identification=30, n_validation=1, rng=3)
    return ident


def _laplace(robot, dataset, names, prior_std):
    """Gauss–Newton MAP and Laplace covariance of the masked posterior (the model is linear to ~1e-6 here)."""
    model = CalibrationModel(robot, dataset.joints)
    idx = [model.index(n) for n in names]
    x = np.zeros(model.n_params)
    prior_var = np.asarray(prior_std) ** 2
    for _ in range(10):
        J = model.jacobian(x)[..., idx].reshape(-1, len(idx))
        r = (dataset.positions - model.positions(x)).ravel()
        A = J.T @ J / SIGMA**2 + np.diag(1 / prior_var)
        x[idx] += np.linalg.solve(A, J.T @ r / SIGMA**2 - x[idx] / prior_var)
    return x[idx], np.linalg.inv(A), idx


def test_methods_are_registered():
    assert {"pf-memoir", "smc", "ekf+pf"} <= set(available_methods())


def test_smc_matches_the_laplace_posterior(campaign):
    robot = rs10n()
    mean, cov, idx = _laplace(robot, campaign, MASK, [2.0, 2.0, 2.0, 0.05])
    sd = np.sqrt(np.diag(cov))
    res = calibrate(robot, campaign, "smc", mask=MASK, rng=0, n_particles=2000, start=mean, reference_covariance=4 * cov)
    assert res.diagnostics.family.reached_one and res.history["temperature"][-1] == 1.0
    # Monte Carlo tolerance: N_eff ≥ N/5 after the moves -> SE ≤ sd/20; 4 SE.
    assert np.all(np.abs(res.estimate[idx] - mean) <= 0.2 * sd), (res.estimate[idx] - mean) / sd
    np.testing.assert_allclose(res.std[idx] / sd, 1.0, atol=0.28)
    others = np.setdiff1d(np.arange(24), idx)
    assert np.all(res.estimate[others] == 0) and np.all(res.covariance[others] == 0)
    ci = res.diagnostics.family.credible_interval
    assert ci.level == 0.95
    lo, hi = np.array(ci.lower)[idx], np.array(ci.upper)[idx]
    np.testing.assert_allclose((hi - lo) / (2 * 1.959964 * sd), 1.0, atol=0.3)
    json.dumps(res.summary())  # JSON-ready


def test_static_pf_memoir_matches_the_laplace_posterior_when_started_close(campaign):
    """U = 0 and an initial cloud twice as wide as the posterior: no collapse, correct mean and spread."""
    robot = rs10n()
    mean, cov, idx = _laplace(robot, campaign, MASK, [2.0, 2.0, 2.0, 0.05])
    sd = np.sqrt(np.diag(cov))
    res = calibrate(
        robot, campaign, "pf-memoir", mask=MASK, rng=0, n_particles=4000, start=mean, prior_covariance=4 * cov, process_std=0
    )
    assert not res.diagnostics.family.collapsed
    assert np.all(np.abs(res.estimate[idx] - mean) <= 0.2 * sd)
    np.testing.assert_allclose(res.std[idx] / sd, 1.0, atol=0.3)
    assert res.history["ess"].shape == (30,) and res.history["n_distinct"].shape == (30,)


def test_pf_memoir_as_published_collapses(campaign):
    """The memoir's settings (U = Q = 1e-4, R = 1e-4 I3) on all 24 parameters collapse at once."""
    with pytest.warns(ParticleCollapseWarning):
        res = calibrate(rs10n(), campaign, "pf-memoir", rng=0, n_particles=500)
    d = res.diagnostics.as_dict()
    assert d["collapsed"] and d["min_distinct"] <= 5 and d["median_ess"] < 5
    assert np.all(np.isfinite(res.estimate))


def test_tiny_sigma_gives_finite_normalised_weights(campaign):
    """σ = 1e-6 mm (R = 1e-12 mm²)."""
    robot = rs10n()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ParticleCollapseWarning)
        res = calibrate(robot, campaign, "pf-memoir", mask=MASK, rng=1, n_particles=300, measurement_std=1e-6)
    assert np.all(np.isfinite(res.estimate)) and np.all(np.isfinite(res.covariance))
    assert np.all(res.history["ess"] >= 1.0 - 1e-12)
    target = CalibrationTarget(res_problem(robot, campaign), PositionLikelihood(cov=1e-12))
    ll = target.log_likelihood(np.random.default_rng(0).normal(scale=0.1, size=(50, 24)))
    assert np.all(np.isfinite(ll))


def res_problem(robot, dataset):
    from kincal.calibration.base import Problem

    model = CalibrationModel(robot, dataset.joints)
    return Problem(model=model, measured=dataset.positions, mask=np.ones(24, bool), rng=np.random.default_rng(0))


def test_target_per_pose_and_all_poses_agree(campaign):
    robot = rs10n()
    problem = res_problem(robot, campaign)
    target = CalibrationTarget(problem, PositionLikelihood(cov=1e-4), chunk=64)  # force chunking
    x = np.random.default_rng(2).normal(scale=1e-3, size=(7, 24))
    per_pose = sum(target.log_likelihood_at(k, x) for k in range(target.n_poses))
    np.testing.assert_allclose(target.log_likelihood(x), per_pose, rtol=1e-12)


@pytest.mark.parametrize("method", ["pf-memoir", "smc"])
def test_seeded_runs_are_identical(campaign, method):
    kw = dict(mask=MASK, n_particles=200)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ParticleCollapseWarning)
        a = calibrate(rs10n(), campaign, method, rng=7, **kw)
        b = calibrate(rs10n(), campaign, method, rng=7, **kw)
        c = calibrate(rs10n(), campaign, method, rng=8, **kw)
    np.testing.assert_array_equal(a.estimate, b.estimate)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert not np.array_equal(a.estimate, c.estimate)


def test_ekf_pf_starts_from_the_ekf(campaign):
    robot = rs10n()
    ekf = calibrate(robot, campaign, "ekf", mask=MASK)
    res = calibrate(robot, campaign, "ekf+pf", mask=MASK, rng=0, ekf_method="ekf", particle_method="smc", n_particles=500)
    assert res.diagnostics.ekf.method == "ekf"
    np.testing.assert_array_equal(res.history["ekf_estimate"], ekf.estimate)
    assert res.options["particle_method"] == "smc"
    assert res.diagnostics.family.reached_one
    sd = ekf.std[ekf.mask]
    # Same data, same Gaussian noise: the EKF and the posterior mean agree to a fraction of a standard deviation.
    assert np.all(np.abs(res.estimate[ekf.mask] - ekf.estimate[ekf.mask]) < 0.5 * sd)
    with pytest.warns(ParticleCollapseWarning):
        memoir = calibrate(robot, campaign, "ekf+pf", mask=MASK, rng=0, n_particles=200)
    assert memoir.diagnostics.ekf.method == "ekf-memoir"
    json.dumps(memoir.summary())


def test_bad_options_fail_before_computing(campaign):
    robot = rs10n()
    with pytest.raises(ValueError, match="particle_method"):
        calibrate(robot, campaign, "ekf+pf", particle_method="ukf")
    with pytest.raises(ValueError, match="no option"):
        calibrate(robot, campaign, "ekf+pf", particle_method="smc", process_cov=1.0)
    with pytest.raises(ValueError, match="no option"):
        calibrate(robot, campaign, "smc", bogus=1)
    with pytest.raises(ValueError, match="unknown likelihood"):
        calibrate(robot, campaign, "smc", likelihood="cauchy")
    with pytest.raises(ValueError, match="start must be finite with 24"):
        calibrate(robot, campaign, "pf-memoir", mask=MASK, start=np.zeros(5))


@pytest.mark.parametrize("likelihood", ["student-t", "outliers"])
def test_non_gaussian_likelihoods_run(campaign, likelihood):
    robot = rs10n()
    mean, cov, idx = _laplace(robot, campaign, MASK, [2.0, 2.0, 2.0, 0.05])
    res = calibrate(
        robot, campaign, "smc", mask=MASK, rng=0, n_particles=300, likelihood=likelihood, start=mean, reference_covariance=4 * cov
    )
    assert res.diagnostics.family.reached_one and res.diagnostics.family.likelihood.kind == likelihood
    assert np.all(np.abs(res.estimate[idx] - mean) < 3 * np.sqrt(np.diag(cov)))


def test_pf_memoir_is_repeatable_and_healthy_near_the_laplace_mean(campaign):
    """pf-memoir through calibrate: a healthy cloud near the Laplace mean, the same estimate from the same seed."""
    robot = rs10n()
    mean, cov, idx = _laplace(robot, campaign, MASK, [2.0, 2.0, 2.0, 0.05])
    sd = np.sqrt(np.diag(cov))
    common = dict(mask=MASK, n_particles=4000, start=mean, prior_covariance=4 * cov, process_std=(0.02 * sd).tolist())
    first = calibrate(robot, campaign, "pf-memoir", rng=0, **common)
    assert not first.diagnostics.family.collapsed
    assert np.all(np.abs(first.estimate[idx] - mean) <= 0.25 * sd), (first.estimate[idx] - mean) / sd
    np.testing.assert_array_equal(calibrate(robot, campaign, "pf-memoir", rng=0, **common).estimate, first.estimate)
    assert not np.array_equal(calibrate(robot, campaign, "pf-memoir", rng=1, **common).estimate, first.estimate)
    with pytest.raises(ValueError, match="draws"):
        calibrate(robot, campaign, "pf-memoir", rng=0, draws="counter", **common)
