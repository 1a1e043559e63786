import numpy as np
import pytest

from conftest import campaign
from kincal.calibration import calibrate
from kincal.model.dataset import Dataset
from kincal.analysis.metrics import delta_e, error_statistics, evaluate, fisher_covariance, noise_floor, parameter_error
from kincal.model.error_model import CalibrationModel


def test_delta_e_and_statistics():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    e = delta_e(a, b)
    np.testing.assert_allclose(e, np.sqrt(((a - b) ** 2).sum(-1)))
    s = error_statistics(e)
    assert s["rms"] == pytest.approx(np.sqrt(np.mean(e**2)))
    assert s["max"] == e.max() and s["n"] == 7
    assert s["mean"] <= s["rms"] <= s["max"]
    with pytest.raises(ValueError):
        error_statistics([])


def test_evaluate_before_is_the_nominal_error(robot):
    ident, _, truth = campaign(robot, 30, n=20)
    ev = evaluate(robot, ident, truth)
    nominal = CalibrationModel(robot, ident.joints).nominal_positions
    assert ev["measured"]["before"]["rms"] == pytest.approx(error_statistics(delta_e(nominal, ident.positions))["rms"])
    assert ev["truth"]["after"]["rms"] < 1e-9  # the true deviations reproduce the noise-free positions


def test_fisher_covariance_is_the_inverse_information_when_full_rank():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(20, 3, 5))
    R = np.diag([0.1, 0.2, 0.3])
    F = np.einsum("kia,ij,kjb->ab", J, np.linalg.inv(R), J)
    np.testing.assert_allclose(fisher_covariance(J, R), np.linalg.inv(F), rtol=1e-9)


def test_noise_floor_scales_like_one_over_sqrt_m(robot):
    ident, valid, truth = campaign(robot, 31, n=200)
    Jv = CalibrationModel(robot, valid.joints).jacobian()
    J = CalibrationModel(robot, ident.joints).jacobian()
    R = 1e-4 * np.eye(3)
    big = noise_floor(J, Jv, R)["rms_vs_truth"]
    small = noise_floor(J[:50], Jv, R)["rms_vs_truth"]
    assert small / big == pytest.approx(2.0, rel=0.15)  # 4x fewer poses, same spread of poses
    f = noise_floor(J, Jv, R)
    assert f["rms_vs_measured"] == pytest.approx(np.sqrt(f["rms_vs_truth"] ** 2 + 3e-4))


def test_noise_floor_matches_monte_carlo(robot):
    # Linear data (nominal + J x + noise): lse is then exactly efficient on the
    # identifiable subspace, so its mean squared validation error over many
    # noise draws must equal the floor.  150 draws of a 23-dof chi-square mean:
    # relative standard error of the mean square ~ sqrt(2/23/150) ~ 2.4 %.
    rng = np.random.default_rng(32)
    ident, valid, truth = campaign(robot, 32, n=60)
    model, vmodel = CalibrationModel(robot, ident.joints), CalibrationModel(robot, valid.joints)
    J, Jv = model.jacobian(), vmodel.jacobian()
    floor = noise_floor(J, Jv, 1e-4 * np.eye(3))
    clean = model.nominal_positions + J @ truth
    clean_v = vmodel.nominal_positions + Jv @ truth
    squares = []
    for _ in range(150):
        data = Dataset(ident.joints, clean + rng.normal(0, 0.01, clean.shape))
        x = calibrate(robot, data, "lse").estimate
        squares.append(np.mean(np.sum((vmodel.nominal_positions + Jv @ x - clean_v) ** 2, axis=-1)))
    mc = np.sqrt(np.mean(squares))
    assert mc == pytest.approx(floor["rms_vs_truth"], rel=0.08)


def test_noise_floor_matches_monte_carlo_for_the_nonlinear_ekf(robot):
    # Full nonlinear simulation with the relinearised EKF (prior slightly
    # informative, so it may sit a little below the floor): 40 draws, relative
    # standard error ~ sqrt(2/23/40) ~ 5 %.
    rng = np.random.default_rng(33)
    ident, valid, truth = campaign(robot, 33, n=100)
    floor = noise_floor(CalibrationModel(robot, ident.joints).jacobian(truth),
                        CalibrationModel(robot, valid.joints).jacobian(truth), 1e-4 * np.eye(3))
    vmodel = CalibrationModel(robot, valid.joints)
    squares = []
    for _ in range(40):
        data = ident.replace(positions=ident.true_positions + rng.normal(0, 0.01, ident.positions.shape))
        x = calibrate(robot, data, "ekf").estimate
        squares.append(np.mean(np.sum((vmodel.positions(x) - valid.true_positions) ** 2, axis=-1)))
    assert np.sqrt(np.mean(squares)) == pytest.approx(floor["rms_vs_truth"], rel=0.2)


def test_parameter_error_projection_removes_the_unidentifiable_part(robot):
    ident, _, truth = campaign(robot, 34, n=50)
    J = CalibrationModel(robot, ident.joints).jacobian()
    i2, i3 = robot.parameter_names.index("d2"), robot.parameter_names.index("d3")
    estimate = truth.copy()
    estimate[i2] += 0.7
    estimate[i3] -= 0.7  # moves along d2 - d3 only: invisible
    out = parameter_error(estimate, truth, jacobian=J, names=robot.parameter_names)
    assert np.abs(out["error"]).max() == pytest.approx(0.7)
    assert np.abs(out["identifiable_error"]).max() < 1e-9
    assert out["rank"] == 23
