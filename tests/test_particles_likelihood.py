"""Position likelihoods against scipy, batching, and extreme residuals."""

import numpy as np
import pytest
from scipy import stats

from kincal.particles.likelihood import PositionLikelihood, as_covariance3


def gaussian_log_likelihood(r, cov):
    return PositionLikelihood("gaussian", cov)(r)


def student_t_log_likelihood(r, scale, dof):
    return PositionLikelihood("student-t", scale, dof=dof)(r)


def outlier_log_likelihood(r, cov, eps, s):
    return PositionLikelihood("outliers", cov, outlier_fraction=eps, outlier_scale=s)(r)


def _spd(rng):
    a = rng.normal(size=(3, 3))
    return a @ a.T + 0.1 * np.eye(3)


def test_gaussian_matches_scipy():
    rng = np.random.default_rng(0)
    cov = _spd(rng)
    r = rng.normal(size=(50, 3))
    np.testing.assert_allclose(
        gaussian_log_likelihood(r, cov), stats.multivariate_normal(np.zeros(3), cov).logpdf(r), rtol=1e-10
    )


def test_student_t_matches_scipy():
    rng = np.random.default_rng(1)
    scale = _spd(rng)
    r = rng.normal(size=(50, 3)) * 3
    for dof in (1.0, 3.5, 30.0):
        np.testing.assert_allclose(
            student_t_log_likelihood(r, scale, dof),
            stats.multivariate_t(np.zeros(3), scale, df=dof).logpdf(r),
            rtol=1e-10,
        )


def test_student_t_tends_to_gaussian():
    rng = np.random.default_rng(2)
    cov = _spd(rng)
    r = rng.normal(size=(20, 3))
    np.testing.assert_allclose(student_t_log_likelihood(r, cov, 1e8), gaussian_log_likelihood(r, cov), atol=1e-6)


def test_outlier_mixture_matches_direct_sum():
    rng = np.random.default_rng(3)
    cov = _spd(rng)
    r = rng.normal(size=(40, 3)) * 5
    eps, s = 0.1, 20.0
    direct = np.log(
        (1 - eps) * stats.multivariate_normal(np.zeros(3), cov).pdf(r)
        + eps * stats.multivariate_normal(np.zeros(3), s * s * cov).pdf(r)
    )
    np.testing.assert_allclose(outlier_log_likelihood(r, cov, eps, s), direct, rtol=1e-10)
    np.testing.assert_allclose(outlier_log_likelihood(r, cov, 0.0, s), gaussian_log_likelihood(r, cov))


@pytest.mark.parametrize("kind", ["gaussian", "student-t", "outliers"])
def test_batched_over_particles_and_poses(kind):
    rng = np.random.default_rng(4)
    like = PositionLikelihood(kind=kind, cov=[1e-4, 2e-4, 3e-4])
    r = rng.normal(scale=0.02, size=(7, 5, 3))
    out = like(r)
    assert out.shape == (7, 5)
    for i in range(7):
        for k in range(5):
            assert out[i, k] == pytest.approx(float(like(r[i, k])), rel=1e-12)


@pytest.mark.parametrize("kind", ["gaussian", "student-t", "outliers"])
def test_tiny_sigma_stays_finite(kind):
    """σ = 1e-6 mm and residuals of 1 mm: log-densities of order −1e12, finite, ordered."""
    like = PositionLikelihood(kind=kind, cov=1e-12)
    r = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    out = like(r)
    assert np.all(np.isfinite(out))
    assert out[2] > out[0] > out[1]


def test_covariance_specs_and_errors():
    np.testing.assert_array_equal(as_covariance3(2.0), 2.0 * np.eye(3))
    np.testing.assert_array_equal(as_covariance3([1, 2, 3]), np.diag([1.0, 2, 3]))
    with pytest.raises(ValueError, match="positive definite"):
        as_covariance3(np.diag([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="3x3"):
        as_covariance3(np.eye(2))
    with pytest.raises(ValueError, match="unknown likelihood"):
        PositionLikelihood(kind="laplace")
    with pytest.raises(ValueError, match="dof"):
        PositionLikelihood(kind="student-t", dof=0.0)
    with pytest.raises(ValueError, match="outlier_fraction"):
        PositionLikelihood(kind="outliers", outlier_fraction=1.0)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        PositionLikelihood()(np.zeros((4, 2)))
    assert PositionLikelihood(kind="student-t").describe()["dof"] == 4.0
