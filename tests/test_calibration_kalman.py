import numpy as np
import pytest

from conftest import campaign
from filterpy.kalman import KalmanFilter

from kincal.calibration import calibrate, method_function
from kincal.calibration.base import Problem
from kincal.calibration.spec import DEFAULT_PRIOR_STD
from kincal.model.dataset import Dataset
from kincal.analysis.metrics import evaluate, noise_floor
from kincal.model.error_model import CalibrationModel

FILTERS = ["ekf-memoir", "ekf", "iekf", "ukf"]


def linear_dataset(robot, seed, n=40, noise=0.01):
    """Measurements exactly linear in the deviations: nominal + J(0) x + noise."""
    rng = np.random.default_rng(seed)
    ident, _, truth = campaign(robot, seed, n=n)
    model = CalibrationModel(robot, ident.joints)
    J = model.jacobian()
    y = model.nominal_positions + J @ truth + rng.normal(0, noise, (n, 3))
    return Dataset(ident.joints, y, robot=robot.name, true_positions=model.nominal_positions + J @ truth), J, truth


def test_ekf_memoir_with_q0_is_the_closed_form_linear_bayes_solution(robot):
    data, J, _ = linear_dataset(robot, 10)
    res = calibrate(robot, data, "ekf-memoir", process_std=0.0, joseph=True)
    # Information form: (P0^-1 + sum J^T R^-1 J) x = sum J^T R^-1 y
    y = data.positions - CalibrationModel(robot, data.joints).nominal_positions
    Js = J.reshape(-1, 24)
    info = np.eye(24) / 1e-4 + Js.T @ Js / 1e-4
    x = np.linalg.solve(info, Js.T @ y.ravel() / 1e-4)
    np.testing.assert_allclose(res.estimate, x, atol=1e-9)
    np.testing.assert_allclose(res.covariance, np.linalg.inv(info), atol=1e-12)


class LinearModel:
    """Test double of CalibrationModel with an exactly linear map p(x) = c + A x."""

    def __init__(self, A, c):
        self.A, self.c = A, c  # (M, 3, p), (M, 3)
        self.names = tuple(f"x{i}" for i in range(A.shape[-1]))
        self.units = ("mm",) * A.shape[-1]
        self.groups = ("dh",)
        self.joints = np.arange(A.shape[0], dtype=float)[:, None]
        self.nominal_positions = c

    n_params = property(lambda self: self.A.shape[-1])
    n_poses = property(lambda self: self.A.shape[0])

    def positions(self, x):
        return self.c + np.einsum("mij,...j->...mi", self.A, np.asarray(x, float))

    def jacobian(self, x=None):
        return self.A.copy()

    def linearise(self, x=None):
        return self.positions(np.zeros(self.n_params) if x is None else x), self.A.copy()

    def for_joints(self, joints):
        k = np.asarray(joints, int)[:, 0]
        return LinearModel(self.A[k], self.c[k])

    def index(self, name):
        return self.names.index(name)


@pytest.mark.parametrize("method", FILTERS)
def test_filters_equal_the_linear_kf_on_a_linear_problem(method):
    rng = np.random.default_rng(12)
    M, p = 30, 6
    A = rng.normal(size=(M, 3, p)) * np.array([1, 10, 100, 1, 10, 100])
    c = rng.normal(size=(M, 3))
    truth = rng.normal(size=p)
    y = c + A @ truth + rng.normal(0, 0.1, (M, 3))
    P0, Q, R = 2.0 * np.eye(p), 0.01 * np.eye(p), 0.01 * np.eye(3)
    problem = Problem(model=LinearModel(A, c), measured=y, mask=np.ones(p, bool), rng=rng)
    if method == "ekf-memoir":
        res = method_function(method)(problem, prior_covariance=2.0, process_covariance=0.01, measurement_std=0.1)
    else:
        res = method_function(method)(problem, prior_covariance=P0, process_covariance=Q, measurement_std=0.1)
    reference = KalmanFilter(dim_x=p, dim_z=3)  # independent implementation (filterpy)
    reference.x, reference.P, reference.Q, reference.R = np.zeros(p), P0.copy(), Q, R
    for k in range(M):
        reference.predict()
        reference.update(y[k] - c[k], H=A[k])
        np.testing.assert_allclose(res.history["estimate"][k], reference.x, rtol=0, atol=1e-8)
        np.testing.assert_allclose(res.history["variance"][k], np.diag(reference.P), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(res.covariance, reference.P, rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("method", ["ekf", "iekf", "lm"])
def test_realistic_campaign_reaches_the_noise_floor(robot, seed, method):
    ident, valid, truth = campaign(robot, seed)
    res = calibrate(robot, ident, method)
    ev = evaluate(robot, valid, res.estimate)
    floor = noise_floor(CalibrationModel(robot, ident.joints).jacobian(truth),
                        CalibrationModel(robot, valid.joints).jacobian(truth), 1e-4 * np.eye(3))
    assert ev["truth"]["before"]["rms"] > 100 * floor["rms_vs_truth"]  # the campaign is not trivial
    assert ev["truth"]["after"]["rms"] < 1.5 * floor["rms_vs_truth"]
    assert ev["measured"]["after"]["rms"] < 1.5 * floor["rms_vs_measured"]


def test_memoir_tuning_is_much_worse_than_per_parameter_scaling(robot):
    ident, valid, _ = campaign(robot, 3)
    memoir = evaluate(robot, valid, calibrate(robot, ident, "ekf-memoir").estimate)["truth"]["after"]["rms"]
    scaled = evaluate(robot, valid, calibrate(robot, ident, "ekf").estimate)["truth"]["after"]["rms"]
    assert scaled * 10 < memoir


@pytest.mark.parametrize("method", FILTERS)
def test_history_and_diagnostics(robot, method):
    ident, _, _ = campaign(robot, 4, n=30)
    res = calibrate(robot, ident, method)
    assert res.history["estimate"].shape == (30, 24)
    assert res.history["variance"].shape == (30, 24)
    np.testing.assert_array_equal(res.history["estimate"][-1], res.estimate)
    assert np.all(np.diff(res.history["variance"][:, 0]) <= 1e-15) or method == "ekf-memoir"
    d = res.diagnostics.as_dict()
    assert d["identifiability"]["rank"] == 23
    assert d["identifiability"]["unidentifiable_directions"] == ["d2 - d3"]
    assert 0 <= d["nis_fraction_in_95"] <= 1
    np.linalg.cholesky(res.covariance)
    summary = res.summary()
    assert summary["parameters"][13]["name"] == "d2"


def test_ukf_memoir_kappa(robot):
    ident, valid, _ = campaign(robot, 5, n=40)
    # the former default prior (1 mm, 0.01 rad): with the wider default (2 mm, 0.05 rad) the
    # negative-weight sigma points of kappa = 3 - L spread further and this campaign gains only ~70x
    res = calibrate(robot, ident, "ukf", kappa="memoir", prior_std={"mm": 1.0, "rad": 0.01})
    w = res.diagnostics.family.weights
    assert res.options["kappa_value"] == -21
    assert w.lam == pytest.approx(3 - 24)  # L + lambda = 3 (alpha = 1)
    assert w.w0_mean == pytest.approx(-7.0) and w.wj == pytest.approx(1 / 6)
    np.linalg.cholesky(res.covariance)
    ev = evaluate(robot, valid, res.estimate)["truth"]
    assert ev["after"]["rms"] * 100 < ev["before"]["rms"]


@pytest.mark.parametrize("method", FILTERS + ["lse", "lm"])
def test_mask_fixes_unidentified_parameters_at_zero(robot, method):
    ident, _, _ = campaign(robot, 6, n=40)
    keep = [n for n in robot.parameter_names if n not in ("d3", "theta6", "a5")]
    res = calibrate(robot, ident, method, mask=keep)
    for name in ("d3", "theta6", "a5"):
        i = robot.parameter_names.index(name)
        assert res.estimate[i] == 0.0
        assert not res.mask[i]
        assert np.all(res.covariance[i] == 0) and np.all(res.covariance[:, i] == 0)
        assert np.all(res.history["estimate"][:, i] == 0)
    assert res.diagnostics.identifiability.rank == 21  # d2 - d3 removed with d3
    assert res.diagnostics.identifiability.null_directions() == []


def test_filters_keep_the_prior_along_the_unidentifiable_direction(robot):
    ident, _, _ = campaign(robot, 7, n=60)
    i2, i3 = robot.parameter_names.index("d2"), robot.parameter_names.index("d3")
    res = calibrate(robot, ident, "ekf-memoir", joseph=True, process_std=0.0)  # Jacobian at nominal: exact null direction
    v = np.zeros(24)
    v[[i2, i3]] = [1, -1]
    v /= np.sqrt(2)
    assert abs(v @ res.estimate) < 1e-9  # prior mean 0 along d2 - d3
    assert v @ res.covariance @ v == pytest.approx(1e-4, rel=1e-6)  # prior variance untouched
    lse = calibrate(robot, ident, "lse")
    assert lse.estimate[i2] == pytest.approx(lse.estimate[i3], abs=1e-9)  # minimum-norm split


def test_bad_options_fail_before_computation(robot):
    ident, _, _ = campaign(robot, 8, n=10)
    with pytest.raises(ValueError, match="unknown calibration method 'ekff'"):
        calibrate(robot, ident, "ekff")
    with pytest.raises(ValueError, match="has no option"):
        calibrate(robot, ident, "ekf", alpha=1.0)
    with pytest.raises(ValueError, match="not positive definite"):
        calibrate(robot, ident, "ekf", measurement_covariance=np.diag([1e-4, 1e-4, -1e-4]))
    with pytest.raises(ValueError, match="not positive definite"):
        calibrate(robot, ident, "ukf", prior_covariance=-np.eye(24))
    with pytest.raises(ValueError, match="semi-definite"):
        calibrate(robot, ident, "iekf", process_covariance=-np.eye(24))
    with pytest.raises(ValueError, match="prior_std for d2"):
        calibrate(robot, ident, "ekf", prior_std={"d2": -1.0})
    with pytest.raises(ValueError, match="prior_covariance variances must be positive"):
        calibrate(robot, ident, "ekf-memoir", prior_covariance=0.0)
    with pytest.raises(ValueError, match="L \\+ lambda"):
        calibrate(robot, ident, "ukf", kappa=-30)
    bad = Dataset(ident.joints[:, :5], ident.positions)
    with pytest.raises(ValueError, match="5 joint columns"):
        calibrate(robot, bad, "ekf")
    with pytest.raises(KeyError, match="no parameter 'd7'"):
        calibrate(robot, ident, "ekf", mask=["d7"])


def test_ukf_equals_filterpy_unscented_kalman_filter_on_the_calibration_problem(robot):
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    from kincal.calibration.kalman import PoseEvaluator

    ident, _, _ = campaign(robot, 9, n=15)
    ours = calibrate(robot, ident, "ukf", joseph=False)  # (II.38), as filterpy
    problem = Problem(model=CalibrationModel(robot, ident.joints), measured=ident.positions,
                      mask=np.ones(24, bool), rng=np.random.default_rng(0))
    evaluator = PoseEvaluator(problem)
    prior = np.where(np.array(robot.parameter_units) == "mm", DEFAULT_PRIOR_STD["mm"], DEFAULT_PRIOR_STD["rad"])
    f = UnscentedKalmanFilter(dim_x=24, dim_z=3, dt=1.0, fx=lambda x, dt: x, hx=None,
                              points=MerweScaledSigmaPoints(24, alpha=1.0, beta=2.0, kappa=0.0))
    f.x, f.P, f.R, f.Q = np.zeros(24), np.diag(prior**2), 1e-4 * np.eye(3), np.zeros((24, 24))
    for k in range(len(ident)):
        f.predict()
        f.update(ident.positions[k], hx=lambda x, k=k: evaluator.positions(k, x[None, :])[0])
        np.testing.assert_allclose(ours.history["estimate"][k], f.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.covariance, f.P, rtol=1e-6, atol=1e-14)
