"""The reference solutions against independent implementations (filterpy, the package, closed forms)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kincal.exercises import solutions as s
from kincal.kinematics import forward_kinematics, joint_frames, smr_positions
from kincal.robot import Robot, rs10n

filterpy_kalman = pytest.importorskip("filterpy.kalman")


def spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + 0.5 * np.eye(n))


def test_craig_link_equals_one_link_forward_kinematics():
    rng = np.random.default_rng(11)
    for _ in range(5):
        alpha, theta = rng.uniform(-np.pi, np.pi, 2)
        a, d = rng.uniform(-500, 500, 2)
        robot = Robot(name="one link", convention="modified", dh=[[alpha, a, d, 0.0]], joint_types=("R",),
                      joint_limits=[[-np.pi, np.pi]])
        np.testing.assert_allclose(s.craig_link_transform(alpha, a, theta, d), forward_kinematics(robot, [theta])[0],
                                   atol=1e-10)
        standard = robot.replace(convention="standard")
        np.testing.assert_allclose(s.standard_dh_transform(theta, d, a, alpha),
                                   forward_kinematics(standard, [theta])[0], atol=1e-10)


def test_jacobian_columns_equal_finite_differences():
    rng = np.random.default_rng(12)
    robot = rs10n()
    q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(4, 6))
    frames, p = joint_frames(robot, q), smr_positions(robot, q)
    h = 1e-6
    for i in range(1, 7):
        dtheta, dd = s.jacobian_columns(frames, p, i)
        for column, offset in ((dtheta, 18), (dd, 12)):
            x = np.zeros(24)
            x[offset + i - 1] = h
            fd = (smr_positions(robot, q, x) - smr_positions(robot, q, -x)) / (2 * h)
            np.testing.assert_allclose(column, fd, atol=1e-5)


@pytest.mark.parametrize("n, m", [(1, 1), (3, 2), (6, 3)])
def test_kalman_solutions_equal_filterpy(n, m):
    rng = np.random.default_rng(13 + n)
    x, P, H, R = rng.normal(size=n), spd(rng, n), rng.normal(size=(m, n)), spd(rng, m, 0.1)
    z = rng.normal(size=m)
    kf = filterpy_kalman.KalmanFilter(dim_x=n, dim_z=m)
    kf.x, kf.P, kf.H, kf.R = x.copy(), P.copy(), H.copy(), R.copy()
    kf.update(z)  # filterpy's update uses the Joseph form
    np.testing.assert_allclose(s.kalman_gain(P, H, R), kf.K, rtol=1e-10)
    x_new, P_new = s.ekf_update(x, P, z, H @ x, H, R)
    np.testing.assert_allclose(x_new, kf.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P_new, kf.P, rtol=1e-10, atol=1e-12)


def test_ekf_update_equals_filterpy_ekf_with_a_nonlinear_prediction():
    rng = np.random.default_rng(14)
    n, m = 4, 3
    x, P, H, R = rng.normal(size=n), spd(rng, n), rng.normal(size=(m, n)), spd(rng, m, 0.1)
    hx = H @ x + np.sin(x[:m])
    z = hx + rng.normal(size=m)
    ekf = filterpy_kalman.ExtendedKalmanFilter(dim_x=n, dim_z=m)
    ekf.x, ekf.P, ekf.R = x.copy(), P.copy(), R.copy()
    ekf.update(z, HJacobian=lambda _x: H, Hx=lambda _x: hx)
    x_new, P_new = s.ekf_update(x, P, z, hx, H, R)
    np.testing.assert_allclose(x_new, ekf.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P_new, ekf.P, rtol=1e-10, atol=1e-12)


def test_joseph_equals_short_form_at_the_optimal_gain_only():
    rng = np.random.default_rng(15)
    P, H, R = spd(rng, 5), rng.normal(size=(2, 5)), spd(rng, 2, 0.1)
    K = s.kalman_gain(P, H, R)
    short = (np.eye(5) - K @ H) @ P
    np.testing.assert_allclose(s.joseph_update(P, K, H, R), short, atol=1e-12)
    assert not np.allclose(s.joseph_update(P, 0.5 * K, H, R), (np.eye(5) - 0.5 * K @ H) @ P, atol=1e-6)
    assert np.linalg.eigvalsh(s.joseph_update(P, 3.0 * K, H, R)).min() > 0


@pytest.mark.parametrize("L, alpha, beta, kappa", [(1, 1.0, 2.0, 0.0), (4, 0.5, 2.0, 1.0), (24, 1.0, 2.0, -21.0),
                                                   (7, 1e-3, 2.0, 0.0)])
def test_ukf_weights_equal_filterpy(L, alpha, beta, kappa):
    points = filterpy_kalman.MerweScaledSigmaPoints(L, alpha=alpha, beta=beta, kappa=kappa)
    Wm, Wc = s.ukf_weights(L, alpha, beta, kappa)
    np.testing.assert_allclose(Wm, points.Wm, rtol=1e-12)
    np.testing.assert_allclose(Wc, points.Wc, rtol=1e-12)
    assert np.isclose(Wm.sum(), 1.0)


def test_kalman_solutions_equal_the_package_kalman_module():
    kalman = pytest.importorskip("kincal.kalman")
    rng = np.random.default_rng(16)
    x, P, H, R = rng.normal(size=5), spd(rng, 5), rng.normal(size=(3, 5)), spd(rng, 3, 0.1)
    hx, z = rng.normal(size=3), rng.normal(size=3)
    update = kalman.kf_update(x, P, z, H, R, hx=hx)
    x_new, P_new = s.ekf_update(x, P, z, hx, H, R)
    np.testing.assert_allclose(s.kalman_gain(P, H, R), update.K, rtol=1e-10)
    np.testing.assert_allclose(x_new, update.x, rtol=1e-10)
    np.testing.assert_allclose(P_new, update.P, rtol=1e-10, atol=1e-14)
    weights = kalman.unscented_weights(24, 1.0, 2.0, -21.0)
    Wm, Wc = s.ukf_weights(24, 1.0, 2.0, -21.0)
    np.testing.assert_allclose(Wm, weights.mean)
    np.testing.assert_allclose(Wc, weights.covariance)


@settings(max_examples=50, deadline=None)
@given(n=st.integers(1, 60), seed=st.integers(0, 2**32 - 1), u=st.floats(0.0, 1.0, exclude_max=True))
def test_systematic_resample_copies_floor_or_ceil_of_n_w(n, seed, u):
    w = np.random.default_rng(seed).dirichlet(np.ones(n))
    idx = s.systematic_resample(w, u)
    assert idx.shape == (n,) and idx.dtype.kind == "i" and np.all(np.diff(idx) >= 0)
    counts = np.bincount(idx, minlength=n)
    assert np.all(counts >= np.floor(n * w) - 1e-9) and np.all(counts <= np.ceil(n * w) + 1e-9)


def test_ess_from_log_weights_closed_forms():
    assert s.ess_from_log_weights(np.zeros(7)) == pytest.approx(7.0)
    assert s.ess_from_log_weights(np.array([0.0, -np.inf, -np.inf])) == pytest.approx(1.0)
    # two weights p, 1 - p: ESS = 1 / (p² + (1 - p)²), independent of a common shift
    p = 0.2
    lw = np.log([p, 1 - p]) - 1e5
    assert s.ess_from_log_weights(lw) == pytest.approx(1.0 / (p**2 + (1 - p) ** 2))


def test_next_temperature_hits_the_target_ess():
    rng = np.random.default_rng(17)
    ell = -0.5 * np.sum((5.0 * rng.normal(size=(300, 3))) ** 2, axis=1)
    lam = s.next_temperature(ell, 0.2, 0.5)
    assert 0.2 < lam < 1.0
    assert s.ess_from_log_weights((lam - 0.2) * ell) / 300 == pytest.approx(0.5, abs=1e-6)
    assert s.next_temperature(1e-6 * ell, 0.0, 0.5) == 1.0


def test_delta_e_statistics_against_a_loop():
    rng = np.random.default_rng(18)
    predicted, measured = rng.normal(size=(25, 3)) * 100, rng.normal(size=(25, 3)) * 100
    e = [float(np.sqrt(sum((a - b) ** 2 for a, b in zip(p, m)))) for p, m in zip(predicted, measured)]
    stats = s.delta_e_statistics(predicted, measured)
    assert stats["mean"] == pytest.approx(np.mean(e)) and stats["max"] == pytest.approx(max(e))
    assert stats["rms"] == pytest.approx(np.sqrt(np.mean(np.square(e)))) and stats["std"] == pytest.approx(np.std(e))
    metrics = pytest.importorskip("kincal.metrics")
    reference = metrics.error_statistics(metrics.delta_e(predicted, measured))
    for key in ("mean", "rms", "max", "std"):
        assert stats[key] == pytest.approx(reference[key])


def test_noise_floor_closed_form_when_validating_on_the_identification_poses():
    # Jv = J and R = σ² I: trace(Σ J C Jᵀ) = σ² trace(C Σ JᵀJ / σ²) · σ² = σ² p, so floor = σ sqrt(p / M).
    rng = np.random.default_rng(19)
    M, p, sigma = 30, 7, 0.02
    J = rng.normal(0, 50, size=(M, 3, p))
    ratio = s.noise_floor_ratio(0.1, J, J, sigma**2 * np.eye(3))
    assert ratio == pytest.approx(0.1 / (sigma * np.sqrt(p / M)), rel=1e-10)


def test_noise_floor_equals_the_package_metrics():
    metrics = pytest.importorskip("kincal.metrics")
    rng = np.random.default_rng(20)
    J, Jv = rng.normal(0, 50, size=(20, 3, 6)), rng.normal(0, 50, size=(12, 3, 6))
    R = spd(rng, 3, 1e-4)
    floor = metrics.noise_floor(J, Jv, R)["rms_vs_truth"]
    assert s.noise_floor_ratio(0.05, J, Jv, R) == pytest.approx(0.05 / floor, rel=1e-8)


def test_noise_floor_matches_monte_carlo_least_squares():
    # The floor is the RMS prediction error of weighted least squares under Gaussian noise.
    rng = np.random.default_rng(21)
    M, Mv, p = 25, 15, 5
    J, Jv = rng.normal(0, 10, size=(M, 3, p)), rng.normal(0, 10, size=(Mv, 3, p))
    sigma = 0.05
    A = J.reshape(-1, p)
    trials = 4000
    noise = rng.normal(0, sigma, size=(trials, 3 * M))
    errors = np.linalg.lstsq(A, noise.T, rcond=None)[0].T  # estimate − truth, (trials, p)
    predicted = np.einsum("kip,tp->tki", Jv, errors)
    observed = np.sqrt(np.mean(np.sum(predicted**2, axis=-1)))
    assert s.noise_floor_ratio(observed, J, Jv, sigma**2 * np.eye(3)) == pytest.approx(1.0, abs=0.05)
