import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints
from hypothesis import given, settings
from hypothesis import strategies as st

from kincal.kalman import kf_update, memoir_kappa, sigma_points, ukf_update, unscented_weights


def random_spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + n * np.eye(n))


@pytest.mark.parametrize("L,alpha,beta,kappa", [(24, 1.0, 2.0, 0.0), (24, 1.0, 2.0, 3 - 24), (5, 0.5, 2.0, 1.0), (3, 1e-3, 2.0, 0.0)])
def test_weights_match_II24_to_II38_and_filterpy(L, alpha, beta, kappa):
    w = unscented_weights(L, alpha, beta, kappa)
    lam = alpha**2 * (L + kappa) - L
    assert w.lam == pytest.approx(lam)
    assert w.mean.shape == w.covariance.shape == (2 * L + 1,)
    assert w.mean.sum() == pytest.approx(1.0)
    assert w.mean[0] == pytest.approx(lam / (L + lam))
    assert w.covariance[0] == pytest.approx(lam / (L + lam) + 1 - alpha**2 + beta)
    np.testing.assert_allclose(w.mean[1:], 1 / (2 * (L + lam)))
    ref = MerweScaledSigmaPoints(L, alpha=alpha, beta=beta, kappa=kappa)
    np.testing.assert_allclose(w.mean, ref.Wm, rtol=1e-12)
    np.testing.assert_allclose(w.covariance, ref.Wc, rtol=1e-12)


def test_memoir_kappa_and_invalid_spread():
    assert memoir_kappa(24) == -21
    with pytest.raises(ValueError, match="L \\+ lambda"):
        unscented_weights(4, alpha=1.0, kappa=-4.0)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 8))
def test_sigma_points_reproduce_mean_and_covariance(seed, L):
    rng = np.random.default_rng(seed)
    x, P = rng.normal(size=L), random_spd(rng, L)
    w = unscented_weights(L, alpha=0.7, kappa=1.0)
    pts = sigma_points(x, P, w.lam)
    assert pts.shape == (2 * L + 1, L)
    np.testing.assert_allclose(w.mean @ pts, x, atol=1e-10)
    d = pts - x
    np.testing.assert_allclose((d.T * w.covariance) @ d, P, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["default", "memoir"]), st.booleans())
def test_ukf_update_equals_kf_update_on_a_linear_measurement(seed, kappa, joseph):
    rng = np.random.default_rng(seed)
    L, m = 6, 3
    x, P = rng.normal(size=L), random_spd(rng, L)
    H, R = rng.normal(size=(m, L)), random_spd(rng, m, 0.1)
    z = rng.normal(size=m)
    w = unscented_weights(L, kappa=0.0 if kappa == "default" else memoir_kappa(L))
    pts = sigma_points(x, P, w.lam)
    ours = ukf_update(x, P, z, pts, pts @ H.T, R, w, joseph=joseph)
    ref = kf_update(x, P, z, H, R)
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-9)
    np.testing.assert_allclose(ours.P, ref.P, atol=1e-9)
    assert ours.nis == pytest.approx(ref.nis, rel=1e-8)


def test_joseph_ukf_stays_positive_definite_on_a_long_static_run():
    # 20000 updates of a 24-state static problem with a mildly nonlinear h:
    # P shrinks by orders of magnitude and must stay symmetric positive definite.
    rng = np.random.default_rng(3)
    L = 24
    w = unscented_weights(L)
    A = rng.normal(size=(50, 3, L))
    x, P = np.zeros(L), np.eye(L)
    R = 1e-4 * np.eye(3)
    truth = rng.normal(size=L) * 0.1
    for k in range(20000):
        H = A[k % 50]
        z = H @ truth + 0.01 * np.sin(H @ truth) + rng.normal(0, 0.01, 3)
        pts = sigma_points(x, P, w.lam)
        up = ukf_update(x, P, z, pts, pts @ H.T + 0.01 * np.sin(pts @ H.T), R, w)
        x, P = up.x, up.P
    np.linalg.cholesky(P)
    assert np.array_equal(P, P.T)
    assert np.linalg.eigvalsh(P).max() < 1e-4


def test_sigma_points_and_the_joseph_solve_are_the_plain_formulas_bit_for_bit():
    """Issue 18: on the numpy reference, the sigma points written into one array are the
    concatenation they replace, in its column-major layout (the UKF's products depend on the layout
    at the rounding level); the Joseph form's solve refuses a covariance that is not positive definite.
    (The compiled kernel's sigma points agree to rounding: tests/test_kalman_kernels.py.)"""
    from kincal.kalman.ukf import _solve_spd
    from kincal.model.kinematics import use_kernel

    rng = np.random.default_rng(18)
    for L in (1, 3, 24):
        A = rng.normal(size=(L, L))
        P, x = A @ A.T + L * np.eye(L), rng.normal(size=L)
        lam = unscented_weights(L).lam
        root = np.linalg.cholesky((L + lam) * P)
        plain = np.concatenate([x[None, :], x + root.T, x - root.T], axis=0)
        with use_kernel("numpy"):
            points = sigma_points(x, P, lam)
        assert np.array_equal(points, plain)
        layout = lambda a: (a.flags.c_contiguous, a.flags.f_contiguous)  # noqa: E731
        assert layout(points) == layout(plain)
        B = rng.normal(size=(L, 3))
        np.testing.assert_allclose(P @ _solve_spd(P, B), B, rtol=0, atol=1e-10 * np.abs(B).max())
    with pytest.raises(np.linalg.LinAlgError):
        _solve_spd(-np.eye(3), np.ones((3, 1)))
