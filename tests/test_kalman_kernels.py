"""The compiled Kalman updates (kincal.kalman.compiled, under the default kernel) equal the numpy reference.

Whole filter runs under both kernels are checked against recorded references in
``tests/test_filter_reference.py``; here the pieces, at a stated tolerance (the
same formulas in another order: relative differences of ~1e-15, checked at
1e-9 of each quantity, or 1e-11 of its scale for the UKF), the fallbacks to
numpy's errors, and which path runs.
"""

from __future__ import annotations

import numpy as np
import pytest

from kincal.calibration import calibrate
from kincal.kalman import compiled
from kincal.kalman import linear as L
from kincal.kalman.ukf import memoir_kappa, sigma_points, ukf_update, unscented_weights
from kincal.model.kinematics import use_kernel
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign


def _both(call):
    """``call()`` under the compiled kernel (the default), then under the numpy reference."""
    with use_kernel("numba"):
        fast = call()
    with use_kernel("numpy"):
        return fast, call()


def _update_problem(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    P = A @ A.T + 0.1 * np.eye(n)
    return (rng.normal(size=n), 0.5 * (P + P.T), rng.normal(size=3), rng.normal(size=(3, n)),
            np.diag([1e-4, 2e-4, 3e-4]), rng.normal(size=3))


@pytest.mark.parametrize("joseph", [True, False])
def test_ekf_updates_equal_the_reference(joseph):
    for n, seed in ((24, 0), (5, 1), (1, 2)):
        x, P, z, H, R, hx = _update_problem(n, seed)
        fast, reference = _both(lambda: L.kf_update(x, P, z, H, R, hx=hx, joseph=joseph))
        gain, ref_gain = _both(lambda: L.kf_gain(x, P, z, H, R, hx=hx))
        completed = L.kf_covariance(gain, P, H, R, joseph=joseph)
        linear, ref_linear = _both(lambda: L.kf_update(x, P, z, H, R, joseph=joseph))  # h(x) = H x
        for got in (fast, completed):
            for field in reference._fields:
                want = np.asarray(getattr(reference, field))
                np.testing.assert_allclose(getattr(got, field), want, rtol=1e-9, atol=1e-12 * np.abs(want).max(),
                                           err_msg=field)
            np.testing.assert_array_equal(got.P, got.P.T)
        for field in ref_gain._fields:
            np.testing.assert_allclose(getattr(gain, field), getattr(ref_gain, field), rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(linear.x, ref_linear.x, rtol=1e-9, atol=1e-12)


def test_ekf_updates_fall_back_to_numpy_errors():
    x, P, z, H, R, hx = _update_problem(4, 3)
    with pytest.raises(ValueError):  # wrong sizes: numpy's own error, nothing written out of bounds
        L.kf_update(x, P[:3, :3], z, H, R, hx=hx)
    with pytest.raises(ValueError):
        L.kf_update(x, P, z, H[:, :3], R, hx=hx)
    # S not positive definite, and m = 2: the numpy path's answer, the same as under the reference
    bad, ref_bad = _both(lambda: L.kf_update(x, P, z, np.zeros((3, 4)), -R, hx=hx))
    two, ref_two = _both(lambda: L.kf_update(x, P, z[:2], H[:2], R[:2, :2], hx=hx[:2]))
    np.testing.assert_allclose(bad.P, ref_bad.P, rtol=1e-12, atol=0)
    np.testing.assert_allclose(two.P, ref_two.P, rtol=1e-12, atol=0)


def _spd(rng, n, scale=1.0):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T / n + 0.1 * np.eye(n))


def _ukf_case(seed, n=24, kappa=0.0, nonlinear=True):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n) * 1e-3
    P = _spd(rng, n, 1e-4)
    weights = unscented_weights(n, kappa=kappa)
    with use_kernel("numpy"):
        points = sigma_points(x, P, weights.lam)
    H = rng.standard_normal((3, n)) * 100
    predicted = points @ H.T + (np.sin(points[:, :3]) * 10 if nonlinear else 0.0)
    z = rng.standard_normal(3) * 0.05
    R = _spd(rng, 3, 1e-4)
    return x, P, z, points, predicted, R, weights


def _close(a, b, rel=1e-11):
    a, b = np.asarray(a), np.asarray(b)
    np.testing.assert_allclose(a, b, rtol=0, atol=rel * max(np.abs(b).max(), 1e-300))


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("kappa", [0.0, memoir_kappa(24)])
def test_sigma_points_equal_the_reference(seed, kappa):
    x, P, *_, weights = _ukf_case(seed, kappa=kappa)
    fast, slow = _both(lambda: sigma_points(x, P, weights.lam))
    assert fast.shape == slow.shape == (49, 24)
    _close(fast - x, slow - x)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("joseph", [True, False])
@pytest.mark.parametrize("nonlinear", [True, False])
def test_ukf_update_equals_the_reference(seed, joseph, nonlinear):
    args = _ukf_case(seed, nonlinear=nonlinear)
    fast, slow = _both(lambda: ukf_update(*args, joseph=joseph))
    for name in ("x", "P", "innovation", "S", "K"):
        _close(getattr(fast, name), getattr(slow, name))
    assert fast.nis == pytest.approx(slow.nis, rel=1e-10)
    np.testing.assert_array_equal(fast.P, fast.P.T)
    np.testing.assert_array_equal(fast.S, fast.S.T)
    again = ukf_update(*args, joseph=joseph)  # the default kernel, run to run: the same numbers
    np.testing.assert_array_equal(again.P, ukf_update(*args, joseph=joseph).P)


def test_ukf_not_positive_definite_gives_the_reference_errors():
    x, P, z, points, predicted, R, weights = _ukf_case(1)
    bad = P.copy()
    bad[0, 0] = -1.0
    for kernel in ("numba", "numpy"):
        with use_kernel(kernel):
            with pytest.raises(ValueError, match="not positive definite"):
                sigma_points(x, bad, 0.0)
            with pytest.raises(np.linalg.LinAlgError):  # the Joseph solve cannot factor P
                ukf_update(x, bad, z, points, predicted, R, weights)


def test_the_compiled_updates_run_under_the_default_kernel_only(monkeypatch):
    calls = {"sigma": 0, "update": 0}
    sigma, update = compiled.ukf_sigma_points, compiled.ukf_update
    monkeypatch.setattr(compiled, "ukf_sigma_points", lambda *a: calls.__setitem__("sigma", calls["sigma"] + 1) or sigma(*a))
    monkeypatch.setattr(compiled, "ukf_update", lambda *a: calls.__setitem__("update", calls["update"] + 1) or update(*a))
    data, _ = simulate_campaign(rs10n(), truth="realistic", n_identification=10, n_validation=1, rng=4)
    with use_kernel("numpy"):
        calibrate(rs10n(), data, "ukf", rng=0)
    assert calls == {"sigma": 0, "update": 0}
    calibrate(rs10n(), data, "ukf", rng=0)
    assert calls == {"sigma": 10, "update": 10}
