"""The calibration measurement model (kincal.model.error_model)."""

import numpy as np
import pytest

import kincal
from kincal.model.error_model import BASE_NAMES, SMR_NAMES, CalibrationModel

RS10N = kincal.rs10n()


@pytest.mark.parametrize("identify", [("dh",), ("smr",), ("base",), ("dh", "smr"), ("dh", "smr", "base")])
def test_model_jacobian_equals_central_differences(identify):
    rng = np.random.default_rng(21)
    q = rng.uniform(-2.5, 2.5, size=(15, 6))
    model = CalibrationModel(RS10N, q, identify=identify)
    x = rng.normal(size=model.n_params) * np.where(np.array(model.units) == "rad", 0.03, 2.0)
    analytic = model.jacobian(x)
    assert analytic.shape == (15, 3, model.n_params)
    numeric = np.empty_like(analytic)
    for j in range(model.n_params):
        e = np.zeros(model.n_params)
        e[j] = 1e-6
        numeric[..., j] = (model.positions(x + e) - model.positions(x - e)) / 2e-6
    scale = np.max(np.abs(analytic), axis=(0, 1))
    np.testing.assert_array_less(np.max(np.abs(analytic - numeric), axis=(0, 1)), 1e-6 * scale + 1e-9)


def test_model_layout_and_names():
    model = CalibrationModel(kincal.rs10n(), np.zeros((2, 6)), identify=("base", "dh", "smr"))
    assert model.groups == ("dh", "smr", "base")  # canonical order whatever the request order
    assert model.names == RS10N.parameter_names + SMR_NAMES + BASE_NAMES
    assert model.n_params == 33 and model.n_poses == 2
    with pytest.raises(ValueError, match="identify must be"):
        CalibrationModel(RS10N, np.zeros((2, 6)), identify=("dh", "tool"))
    with pytest.raises(KeyError, match="no parameter 'smr_w'"):
        model.index("smr_w")


def test_dh_model_is_smr_positions_and_errors_are_iii15():
    rng = np.random.default_rng(3)
    q = rng.uniform(-2, 2, size=(10, 6))
    x = rng.normal(scale=0.01, size=(4, 24))
    model = CalibrationModel(RS10N, q)
    np.testing.assert_array_equal(model.positions(x), kincal.smr_positions(RS10N, q, x))
    np.testing.assert_allclose(model.errors(x), kincal.position_errors(RS10N, q, x), atol=1e-12)
    np.testing.assert_allclose(model.errors(np.zeros(24)), 0.0)


def test_robot_at_reproduces_model_positions():
    rng = np.random.default_rng(9)
    q = rng.uniform(-2, 2, size=(8, 6))
    model = CalibrationModel(RS10N, q, identify=("dh", "smr", "base"))
    x = rng.normal(size=33) * np.where(np.array(model.units) == "rad", 0.02, 3.0)
    calibrated = model.robot_at(x)
    np.testing.assert_allclose(kincal.smr_positions(calibrated, q), model.positions(x), atol=1e-9)
    batch = model.positions(np.stack([x, 2 * x]))
    assert batch.shape == (2, 8, 3)
    np.testing.assert_allclose(batch[0], model.positions(x), atol=1e-12)
    np.testing.assert_allclose(model.for_joints(q[:3]).positions(x), model.positions(x)[:3], atol=1e-12)
