"""How the estimators treat the unidentifiable direction d2 - d3 of the RS10N."""

import numpy as np
import pytest

from conftest import campaign
from kincal.calibration import calibrate
from kincal.analysis.identifiability import analyse, null_coordinates
from kincal.model.error_model import CalibrationModel


@pytest.fixture(scope="module")
def setup(robot):
    ident, _, truth = campaign(robot, 90, n=30)
    info = analyse(CalibrationModel(robot, ident.joints).jacobian(), robot.parameter_names)
    assert info.null_directions() == ["d2 - d3"]
    return ident, truth, info


@pytest.mark.parametrize("method, bound", [("lse", 1e-9), ("lm", 1e-9), ("iekf", 1e-4)])
def test_minimum_norm_and_map_methods_leave_the_null_coordinate_at_zero(robot, setup, method, bound):
    """lse/lm: minimum-norm, exactly 0; iekf: MAP with a zero-mean prior, 0 up to the weak
    identifiability the deviations give d2 - d3 once the Jacobian is relinearised."""
    ident, truth, info = setup
    result = calibrate(robot, ident, method)
    c = null_coordinates(info, result.estimate)["coordinates"][0]
    assert abs(c) < bound  # mm; the truth has (d2 - d3)/2 of order 0.1 mm
    assert abs(null_coordinates(info, truth)["coordinates"][0]) > 1e-2


@pytest.mark.parametrize("method", ["lse", "lm"])
def test_pseudo_inverse_covariances_report_zero_variance_on_the_null_direction(robot, setup, method):
    ident, _, info = setup
    result = calibrate(robot, ident, method)
    assert null_coordinates(info, result.estimate, result.covariance)["std"][0] < 1e-9


@pytest.mark.parametrize("method", ["ekf", "iekf", "ukf"])
def test_filters_keep_their_prior_std_on_the_null_direction(robot, setup, method):
    ident, _, info = setup
    prior = 1.0  # mm, a prior σ on the lengths (d2, d3)
    result = calibrate(robot, ident, method, prior_std={"mm": prior})
    std = null_coordinates(info, result.estimate, result.covariance)["std"][0]
    assert std == pytest.approx(prior / np.sqrt(2), rel=0.02)  # (d2 - d3)/2 of two independent priors


def test_memoir_ekf_random_walk_inflates_the_null_variance(robot, setup):
    ident, _, info = setup
    result = calibrate(robot, ident, "ekf-memoir")
    std = null_coordinates(info, result.estimate, result.covariance)["std"][0]
    # P0 = Q = 1e-4: after M predictions each of d2, d3 has variance (M + 1) 1e-4 along the null direction
    assert std == pytest.approx(np.sqrt(2 * (ident.n_poses + 1) * 1e-4) / 2, rel=0.02)
