"""The compiled sigma points and UKF update (kincal.kalman._numba) against the numpy reference.

``tests/test_filter_reference.py`` checks that whole ``ukf`` runs under ``use_kernel("numba")``
reproduce the recorded references; this checks the pieces to rounding, the fallbacks, and that
the compiled path is the one taken under the fast configuration and not by default.
"""

import numpy as np
import pytest

from kincal.calibration import calibrate
from kincal.kalman import _numba
from kincal.kalman.ukf import memoir_kappa, sigma_points, ukf_update, unscented_weights
from kincal.kinematics import use_kernel
from kincal.robot import rs10n
from kincal.simulation import simulate_campaign

pytestmark = pytest.mark.skipif(not _numba.AVAILABLE, reason="numba is not installed")


def _spd(rng, n, scale=1.0):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T / n + 0.1 * np.eye(n))


def _case(seed, n=24, kappa=0.0, nonlinear=True):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n) * 1e-3
    P = _spd(rng, n, 1e-4)
    weights = unscented_weights(n, kappa=kappa)
    points = sigma_points(x, P, weights.lam, compiled=False)
    H = rng.standard_normal((3, n)) * 100
    predicted = points @ H.T + (np.sin(points[:, :3]) * 10 if nonlinear else 0.0)
    z = rng.standard_normal(3) * 0.05
    R = _spd(rng, 3, 1e-4)
    return x, P, z, points, predicted, R, weights


def _close(a, b, rel=1e-11):
    a, b = np.asarray(a), np.asarray(b)
    np.testing.assert_allclose(a, b, rtol=0, atol=rel * max(np.abs(b).max(), 1e-300))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kappa", [0.0, memoir_kappa(24)])
def test_sigma_points_equal_numpy(seed, kappa):
    x, P, *_ , weights = _case(seed, kappa=kappa)
    slow = sigma_points(x, P, weights.lam, compiled=False)
    fast = sigma_points(x, P, weights.lam, compiled=True)
    assert fast.shape == slow.shape == (49, 24)
    _close(fast - x, slow - x)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("joseph", [True, False])
@pytest.mark.parametrize("nonlinear", [True, False])
def test_update_equals_numpy(seed, joseph, nonlinear):
    args = _case(seed, nonlinear=nonlinear)
    slow = ukf_update(*args, joseph=joseph, compiled=False)
    fast = ukf_update(*args, joseph=joseph, compiled=True)
    for name in ("x", "P", "innovation", "S", "K"):
        _close(getattr(fast, name), getattr(slow, name))
    assert fast.nis == pytest.approx(slow.nis, rel=1e-10)
    np.testing.assert_array_equal(fast.P, fast.P.T)
    np.testing.assert_array_equal(fast.S, fast.S.T)


def test_repeatable():
    args = _case(7)
    a, b = ukf_update(*args, compiled=True), ukf_update(*args, compiled=True)
    for name in ("x", "P", "innovation", "S", "K"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.nis == b.nis
    np.testing.assert_array_equal(sigma_points(args[0], args[1], 0.0, compiled=True),
                                  sigma_points(args[0], args[1], 0.0, compiled=True))


def test_not_positive_definite_falls_back_to_numpy_error():
    x, P, *_ = _case(1)
    bad = P.copy()
    bad[0, 0] = -1.0
    with pytest.raises(ValueError, match="not positive definite"):
        sigma_points(x, bad, 0.0, compiled=True)
    with pytest.raises(ValueError, match="not positive definite"):
        sigma_points(x, bad, 0.0, compiled=False)
    # a P that cannot be factored in the Joseph solve: numpy's LinAlgError, as without the kernel
    x, P, z, points, predicted, R, weights = _case(2)
    with pytest.raises(np.linalg.LinAlgError):
        ukf_update(x, bad, z, points, predicted, R, weights, compiled=True)
    with pytest.raises(np.linalg.LinAlgError):
        ukf_update(x, bad, z, points, predicted, R, weights, compiled=False)


def test_non_position_measurement_takes_numpy():
    x, P, z, points, predicted, R, weights = _case(3)
    pred2, z2, R2 = predicted[:, :2], z[:2], R[:2, :2]
    fast = ukf_update(x, P, z2, points, pred2, R2, weights, compiled=True)
    slow = ukf_update(x, P, z2, points, pred2, R2, weights, compiled=False)
    np.testing.assert_array_equal(fast.P, slow.P)  # bit-identical: the numpy path
    np.testing.assert_array_equal(fast.x, slow.x)


@pytest.fixture(scope="module")
def campaign():
    ident, _ = simulate_campaign(rs10n(), truth="realistic", n_identification=20, n_validation=1, rng=4)
    return ident


def _counting(monkeypatch):
    calls = {"sigma": 0, "update": 0}
    sigma, update = _numba.ukf_sigma_points, _numba.ukf_update

    def counted_sigma(*args):
        calls["sigma"] += 1
        return sigma(*args)

    def counted_update(*args):
        calls["update"] += 1
        return update(*args)

    monkeypatch.setattr(_numba, "ukf_sigma_points", counted_sigma)
    monkeypatch.setattr(_numba, "ukf_update", counted_update)
    return calls


def test_compiled_path_taken_under_numba_only(monkeypatch, campaign):
    calls = _counting(monkeypatch)
    slow = calibrate(rs10n(), campaign, "ukf", rng=0)
    assert calls == {"sigma": 0, "update": 0}
    with use_kernel("numba"):
        fast = calibrate(rs10n(), campaign, "ukf", rng=0)
        again = calibrate(rs10n(), campaign, "ukf", rng=0)
    assert calls == {"sigma": 2 * len(campaign), "update": 2 * len(campaign)}
    np.testing.assert_array_equal(fast.estimate, again.estimate)
    np.testing.assert_allclose(fast.estimate, slow.estimate, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fast.covariance, slow.covariance, rtol=1e-8, atol=1e-14)


def test_hayati_chain_stays_on_numpy(monkeypatch):
    calls = _counting(monkeypatch)
    hayati = rs10n().replace(hayati=(3,))
    data, _ = simulate_campaign(hayati, truth="realistic", n_identification=10, n_validation=1, rng=5)
    with use_kernel("numba"):
        calibrate(hayati, data, "ukf", rng=0)
    assert calls == {"sigma": 0, "update": 0}


@pytest.mark.parametrize("options", [{"joseph": False}, {"kappa": "memoir"}, {"process_std": 1e-6}],
                         ids=["II.38", "memoir-kappa", "process-noise"])
def test_whole_runs_equal_numpy_to_rounding(campaign, options):
    slow = calibrate(rs10n(), campaign, "ukf", rng=0, **options)
    with use_kernel("numba"):
        fast = calibrate(rs10n(), campaign, "ukf", rng=0, **options)
    # to rounding, relative to each quantity's scale (the memoir's κ, a negative W0, amplifies rounding
    # about as much as the compiled kinematics alone does: ~3e-11 of the covariance's scale)
    np.testing.assert_allclose(fast.estimate, slow.estimate, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fast.covariance, slow.covariance, rtol=0, atol=1e-9 * np.abs(slow.covariance).max())
    np.testing.assert_allclose(fast.history["nis"], slow.history["nis"], rtol=0,
                               atol=1e-8 * np.abs(slow.history["nis"]).max())
