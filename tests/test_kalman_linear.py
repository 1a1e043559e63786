import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from kincal.kalman import check_covariance, kf_predict, kf_update


def random_spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + n * np.eye(n))


def random_problem(seed, n=5, m=3):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=n), random_spd(rng, n), rng.normal(size=m), rng.normal(size=(m, n)),
            random_spd(rng, m, 0.1), rng)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_ekf_update_equals_filterpy_extended_kalman_filter(seed):
    x, P, z, H, R, rng = random_problem(seed)
    hx = H @ x + rng.normal(size=3) * 0.1  # a nonlinear h: h(x) differs from H x
    ours = kf_update(x, P, z, H, R, hx=hx)
    theirs = ExtendedKalmanFilter(dim_x=5, dim_z=3)
    theirs.x, theirs.P, theirs.R = x.copy(), P.copy(), R.copy()
    theirs.update(z, lambda _: H, lambda _: hx)
    np.testing.assert_allclose(ours.x, theirs.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ours.P, theirs.P, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ours.S, theirs.S, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ours.K, theirs.K, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ours.innovation, theirs.y, rtol=0, atol=1e-10)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_kf_sequence_equals_filterpy_kalman_filter(seed):
    rng = np.random.default_rng(seed)
    n, m = 4, 2
    F = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    Q = random_spd(rng, n, 0.01)
    H = rng.normal(size=(m, n))
    R = random_spd(rng, m, 0.1)
    x, P = rng.normal(size=n), random_spd(rng, n)
    kf = KalmanFilter(dim_x=n, dim_z=m)
    kf.x, kf.P, kf.F, kf.Q, kf.H, kf.R = x.copy(), P.copy(), F, Q, H, R
    for z in rng.normal(size=(10, m)):
        x, P = kf_predict(x, P, F, Q)
        update = kf_update(x, P, z, H, R)
        x, P = update.x, update.P
        kf.predict()
        kf.update(z)
        np.testing.assert_allclose(x, kf.x, atol=1e-9)
        np.testing.assert_allclose(P, kf.P, atol=1e-9)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_kf_with_a_control_input_equals_filterpy(seed):
    """The memoir's (II.1) with its control term ``B u_k``: the predicted state and covariance of filterpy's KF."""
    rng = np.random.default_rng(seed)
    n, k = 4, 2
    F, B = np.eye(n) + 0.1 * rng.normal(size=(n, n)), rng.normal(size=(n, k))
    Q, x, P = random_spd(rng, n, 0.01), rng.normal(size=n), random_spd(rng, n)
    kf = KalmanFilter(dim_x=n, dim_z=1, dim_u=k)
    kf.x, kf.P, kf.F, kf.Q, kf.B = x.copy(), P.copy(), F, Q, B
    for u in rng.normal(size=(5, k)):
        x, P = kf_predict(x, P, F, Q, u=u, B=B)
        kf.predict(u=u)
        np.testing.assert_allclose(x, kf.x, atol=1e-9)
        np.testing.assert_allclose(P, kf.P, atol=1e-9)


def test_joseph_and_short_forms_agree_and_nis_is_the_mahalanobis_distance():
    x, P, z, H, R, _ = random_problem(1)
    a = kf_update(x, P, z, H, R, joseph=True)
    b = kf_update(x, P, z, H, R, joseph=False)
    np.testing.assert_allclose(a.P, b.P, atol=1e-12)
    np.testing.assert_allclose(a.x, b.x, atol=1e-14)
    nu = z - H @ x
    assert a.nis == pytest.approx(nu @ np.linalg.solve(H @ P @ H.T + R, nu), rel=1e-12)
    assert np.array_equal(a.P, a.P.T)


def test_gain_limits_of_II8():
    # R -> 0: the update reproduces the measurement exactly (H invertible);
    # P -> 0: the measurement is ignored.
    rng = np.random.default_rng(2)
    H = rng.normal(size=(3, 3))
    x, z = rng.normal(size=3), rng.normal(size=3)
    exact = kf_update(x, random_spd(rng, 3), z, H, 1e-12 * np.eye(3))
    np.testing.assert_allclose(H @ exact.x, z, atol=1e-8)
    ignored = kf_update(x, 1e-14 * np.eye(3), z, H, np.eye(3))
    np.testing.assert_allclose(ignored.x, x, atol=1e-12)


def test_check_covariance_rejects_bad_matrices():
    with pytest.raises(ValueError, match="not positive definite"):
        check_covariance(np.diag([1.0, -1.0]), 2, "R")
    with pytest.raises(ValueError, match="not symmetric"):
        check_covariance(np.array([[1.0, 0.5], [0.0, 1.0]]), 2, "R")
    with pytest.raises(ValueError, match="shape"):
        check_covariance(np.eye(3), 2, "R")
    with pytest.raises(ValueError, match="semi-definite"):
        check_covariance(np.diag([0.0, -1.0]), 2, "Q", semidefinite=True)
    check_covariance(np.zeros((2, 2)), 2, "Q", semidefinite=True)


@pytest.mark.parametrize("log_condition", [0, 3, 6, 9, 12])
def test_closed_form_3x3_inverse_is_as_accurate_as_lapack(log_condition):
    """symmetrise_and_invert3 (the filters' S⁻¹) against numpy's LU inverse on SPD matrices up to cond 1e12:
    the same backward error (‖S X − I‖), so no accuracy is traded for speed."""
    from kincal.kalman.linear import symmetrise_and_invert3

    rng = np.random.default_rng(log_condition)
    for _ in range(50):
        Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        values = np.logspace(0, -log_condition, 3) * 10.0 ** rng.uniform(-4, 4)
        S = (Q * values) @ Q.T
        S = 0.5 * (S + S.T)
        ours, lapack = symmetrise_and_invert3(S)[1], np.linalg.inv(S)
        residual = np.linalg.norm(S @ ours - np.eye(3))
        assert residual <= max(10 * np.linalg.norm(S @ lapack - np.eye(3)), 1e-12 * 10.0**log_condition)
        np.testing.assert_allclose(ours, ours.T, rtol=0, atol=0)


def test_memoir_short_covariance_update_keeps_the_tiny_variances_positive():
    """The memoir's EKF, (III.12) P = (I − K J) P, on a campaign where θ2's posterior variance is
    ~4e-10 rad² beside ~1e-3 mm² lengths: the short form must not turn it negative (an adjugate
    3x3 inverse did), and it agrees with the Joseph form to rounding in each variance's own scale."""
    from kincal.calibration import calibrate
    from kincal.formats.robots import load_robot
    from kincal.simulation import simulate_campaign

    robot = load_robot("rs10n")
    truth = {"a1": 0.3, "a2": -0.2, "d4": 0.25, "theta2": 1e-3}
    ident, _ = simulate_campaign(robot, truth=truth, n_identification=30, n_validation=1, rng=3)
    mask = list(truth)
    short = calibrate(robot, ident, "ekf-memoir", mask=mask)
    joseph = calibrate(robot, ident, "ekf-memoir", mask=mask, joseph=True)
    m = short.mask
    P, PJ = short.covariance[np.ix_(m, m)], joseph.covariance[np.ix_(m, m)]
    np.testing.assert_allclose(np.diag(P), np.diag(PJ), rtol=1e-4)
    d = np.sqrt(np.diag(PJ))
    assert np.linalg.eigvalsh(P / np.outer(d, d)).min() > 0


def test_the_fast_update_helpers_give_the_formulas_bit_for_bit():
    """Issue 18's helpers are the same operations as the plain formulas: symmetrise_and_invert3 is
    symmetrise then the inverse of the symmetrised matrix, kf_update is kf_gain then
    kf_covariance — equal bit for bit (np.array_equal), including a non-symmetric input."""
    from kincal.kalman.linear import kf_covariance, kf_gain, symmetrise, symmetrise_and_invert3

    rng = np.random.default_rng(18)
    for _ in range(200):
        S = random_spd(rng, 3, 10.0 ** rng.uniform(-6, 3)) + 1e-12 * rng.normal(size=(3, 3))  # slightly asymmetric
        S_sym, S_inv = symmetrise_and_invert3(S)
        assert np.array_equal(S_sym, symmetrise(S)) and np.array_equal(S_inv, symmetrise_and_invert3(symmetrise(S))[1])
    for seed in range(20):
        x, P, z, H, R, rng = random_problem(seed, n=24)
        hx = H @ x + rng.normal(size=3) * 0.1
        for joseph in (True, False):
            fused = kf_update(x, P, z, H, R, hx=hx, joseph=joseph)
            split = kf_covariance(kf_gain(x, P, z, H, R, hx=hx), P, H, R, joseph=joseph)
            for a, b in zip(fused, split):
                assert np.array_equal(a, b)
    bad = np.diag([1.0, -1.0, 1.0])  # not positive definite: numpy's inverse
    assert np.array_equal(symmetrise_and_invert3(bad)[1], np.linalg.inv(bad))
