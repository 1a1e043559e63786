"""Laplace approximation: exact on a linear-Gaussian problem; curvatures and weights equal finite differences."""

import numpy as np
import pytest

from kincal.calibration import calibrate
from kincal.calibration.base import Problem
from kincal.calibration.particle import CalibrationTarget, default_prior
from kincal.model.error_model import CalibrationModel
from kincal.particles.cloud import Gaussian
from kincal.particles.laplace import irls_weights, laplace_approximation, residual_curvature
from kincal.particles.likelihood import PositionLikelihood
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign


def _linear_problem(rng, *, n_poses=20, d=4, sigma=0.1):
    H = rng.normal(size=(n_poses, 3, d))
    x_true = rng.normal(size=d)
    y = H @ x_true + sigma * rng.normal(size=(n_poses, 3))
    return H, y, sigma


def test_laplace_is_the_exact_posterior_of_a_linear_gaussian_problem():
    rng = np.random.default_rng(0)
    H, y, sigma = _linear_problem(rng)
    d = H.shape[-1]
    prior = Gaussian(0.3 * np.ones(d), np.diag(np.linspace(0.5, 2.0, d)) ** 2)
    fit = laplace_approximation(lambda x: (H @ x, H), y, PositionLikelihood(cov=sigma**2), prior)
    Hs = H.reshape(-1, d)
    info = np.linalg.inv(prior.cov) + Hs.T @ Hs / sigma**2
    cov = np.linalg.inv(info)
    mean = cov @ (np.linalg.solve(prior.cov, prior.mean) + Hs.T @ y.ravel() / sigma**2)
    assert fit.converged
    np.testing.assert_allclose(fit.mode, mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fit.gaussian.cov, cov, rtol=1e-8, atol=1e-14)


def _numeric_hessian(f, r, h=1e-4):
    out = np.empty((3, 3))
    eye = np.eye(3) * h
    for i in range(3):
        for j in range(3):
            out[i, j] = (f(r + eye[i] + eye[j]) - f(r + eye[i] - eye[j]) - f(r - eye[i] + eye[j])
                         + f(r - eye[i] - eye[j])) / (4 * h * h)
    return out


@pytest.mark.parametrize("kind", ["gaussian", "student-t", "outliers"])
def test_curvature_and_weights_equal_finite_differences(kind):
    """Unit R: −∇ log p(r) = w r, and the curvature is the Hessian of −log p wherever that is PSD."""
    like = PositionLikelihood(kind=kind, cov=1.0, dof=4.0, outlier_fraction=0.1, outlier_scale=5.0)
    rng = np.random.default_rng(3)
    for r in rng.normal(size=(6, 3)) * 0.7:  # d² mostly below ν = 4: log-concave region
        f = lambda v: -float(like(v[None])[0])  # noqa: E731
        grad = np.array([(f(r + h) - f(r - h)) / 2e-6 for h in np.eye(3) * 1e-6])
        w = irls_weights(like, np.array([r @ r]))[0]
        np.testing.assert_allclose(grad, w * r, rtol=1e-6, atol=1e-8)
        hess = _numeric_hessian(f, r)
        if np.linalg.eigvalsh(hess).min() > 1e-6:
            np.testing.assert_allclose(residual_curvature(like, r[None])[0], hess, rtol=1e-5, atol=1e-6)
    far = np.array([[8.0, 0.0, 0.0]])  # a gross residual: not log-concave, the curvature is clipped to PSD
    assert np.linalg.eigvalsh(residual_curvature(like, far)[0]).min() >= 0.0


def test_mode_of_the_calibration_posterior_has_zero_gradient():
    robot = rs10n()
    ident, _ = simulate_campaign(robot, truth="realistic", n_identification=30, n_validation=1, rng=4)
    model = CalibrationModel(robot, ident.joints)
    problem = Problem(model=model, measured=ident.positions, mask=np.ones(24, bool), rng=np.random.default_rng(0))
    like = PositionLikelihood(cov=1e-4)
    target = CalibrationTarget(problem, like)
    prior = default_prior(problem)
    fit = laplace_approximation(target.linearise, problem.measured, like, prior)
    assert fit.converged
    # Directional derivatives of the exact log-posterior along the Laplace axes vanish at the mode.
    axes = fit.gaussian.chol.T  # rows: one posterior standard deviation along each axis
    log_post = lambda x: target.log_likelihood(x[None])[0] + prior.logpdf(x)  # noqa: E731
    slopes = np.array([(log_post(fit.mode + 1e-3 * a) - log_post(fit.mode - 1e-3 * a)) / 2e-3 for a in axes])
    assert np.max(np.abs(slopes)) < 1e-2  # per posterior σ; a mismatch of one σ would give slopes ~1
    # And the curvature along them is one (the Laplace covariance is the inverse Hessian, Gauss–Newton exact here).
    second = np.array([(log_post(fit.mode + 0.1 * a) - 2 * log_post(fit.mode) + log_post(fit.mode - 0.1 * a)) / 0.01
                       for a in axes])
    np.testing.assert_allclose(-second, 1.0, atol=0.05)


def test_smc_start_option_is_checked():
    robot = rs10n()
    ident, _ = simulate_campaign(robot, truth="realistic", n_identification=10, n_validation=1, rng=1)
    with pytest.raises(ValueError, match="initialisation"):
        calibrate(robot, ident, "smc", initialisation="mode", n_particles=50)
