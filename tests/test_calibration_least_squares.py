import numpy as np
import pytest

from conftest import campaign
from kincal.calibration import calibrate
from kincal.analysis.metrics import evaluate, parameter_error
from kincal.model.error_model import CalibrationModel


def test_lse_is_the_stacked_linear_least_squares_of_III7(robot):
    ident, _, _ = campaign(robot, 20, n=50)
    keep = [n for n in robot.parameter_names if n != "d3"]  # full rank
    res = calibrate(robot, ident, "lse", mask=keep)
    from kincal.model.error_model import CalibrationModel

    model = CalibrationModel(robot, ident.joints)
    J = model.jacobian()[..., res.mask].reshape(-1, 23)
    y = (ident.positions - model.nominal_positions).ravel()
    x = np.linalg.solve(J.T @ J, J.T @ y)
    np.testing.assert_allclose(res.estimate[res.mask], x, rtol=1e-8, atol=1e-12)
    resid = y - J @ x
    sigma2 = resid @ resid / (J.shape[0] - 23)
    np.testing.assert_allclose(res.covariance[np.ix_(res.mask, res.mask)], sigma2 * np.linalg.inv(J.T @ J), rtol=1e-6)


def test_lm_recovers_the_truth_from_noise_free_data(robot):
    ident, valid, truth = campaign(robot, 21, n=50)
    ident = ident.replace(positions=ident.true_positions)
    res = calibrate(robot, ident, "lm")
    assert res.diagnostics.family.convergence.converged
    assert res.diagnostics.family.residual_rms_mm < 1e-7
    # every identifiable combination is recovered; d2 - d3 is only weakly
    # identifiable (axes 2 and 3 are parallel up to the alpha2 deviation)
    error = parameter_error(res.estimate, truth, jacobian=CalibrationModel(robot, ident.joints).jacobian(),
                            names=robot.parameter_names)
    assert evaluate(robot, valid, res.estimate)["truth"]["after"]["rms"] < 1e-6
    assert error["rank"] == 23


def test_robust_loss_resists_outliers(robot):
    ident, valid, _ = campaign(robot, 22)
    rng = np.random.default_rng(22)
    y = ident.positions.copy()
    bad = rng.choice(len(y), 8, replace=False)
    y[bad] += rng.normal(0, 2.0, (8, 3))  # 8 % gross outliers of ~2 mm
    dirty = ident.replace(positions=y)
    plain = evaluate(robot, valid, calibrate(robot, dirty, "lm").estimate)["truth"]["after"]["rms"]
    robust = evaluate(robot, valid, calibrate(robot, dirty, "lm", loss="soft_l1", f_scale=3.0).estimate)["truth"]["after"]["rms"]
    assert robust * 3 < plain


def test_lm_option_errors(robot):
    ident, _, _ = campaign(robot, 23, n=10)
    with pytest.raises(ValueError, match="no robust loss"):
        calibrate(robot, ident, "lm", solver="lm", loss="huber")
    with pytest.raises(ValueError, match="loss must be one of"):
        calibrate(robot, ident, "lm", loss="l1")
    with pytest.raises(ValueError, match="sigma must be"):
        calibrate(robot, ident, "lse", sigma="guess")
