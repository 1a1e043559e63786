"""Closed-form point-set registration (kincal.analysis.registration)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kincal
from kincal.model.orientation import rpy_to_matrix
from kincal.analysis.registration import RegistrationError, apply_transform, register_points


def _transform(rpy, t):
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(rpy)
    T[:3, 3] = t
    return T


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rpy=st.tuples(*[st.floats(-3.1, 3.1)] * 3))
def test_recovers_an_exact_transform(seed, rpy):
    rng = np.random.default_rng(seed)
    truth = _transform(rpy, rng.uniform(-3000, 3000, 3))
    source = rng.uniform(-1000, 1000, size=(12, 3))
    estimate = register_points(source, apply_transform(truth, source))
    np.testing.assert_allclose(estimate, truth, atol=1e-8)
    assert np.linalg.det(estimate[:3, :3]) == pytest.approx(1.0)


def test_noisy_registration_of_a_simulated_campaign_is_unbiased_at_the_noise_level():
    rng = np.random.default_rng(4)
    robot = kincal.rs10n()
    q = rng.uniform(-1.5, 1.5, size=(100, 6))
    nominal = kincal.smr_positions(robot, q)
    truth = _transform([0.01, -0.02, 2.5], [2500.0, -400.0, -300.0])
    measured = apply_transform(truth, nominal) + rng.normal(scale=0.01, size=nominal.shape)
    estimate = register_points(nominal, measured)
    residual = apply_transform(estimate, nominal) - measured
    assert np.sqrt(np.mean(np.sum(residual**2, axis=1))) < 3 * 0.01 * np.sqrt(3)
    np.testing.assert_allclose(estimate[:3, 3], truth[:3, 3], atol=0.05)


def test_reflection_is_never_returned():
    rng = np.random.default_rng(1)
    source = rng.normal(size=(10, 3))
    mirrored = source * [1, 1, -1]  # the best orthogonal map is a reflection: must stay a rotation
    estimate = register_points(source, mirrored)
    assert np.linalg.det(estimate[:3, :3]) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "source, target, message",
    [
        (np.zeros((2, 3)), np.zeros((2, 3)), "at least 3 points"),
        (np.zeros((4, 2)), np.zeros((4, 2)), r"shape \(M, 3\)"),
        (np.outer(np.arange(5.0), [1, 2, 3]), np.outer(np.arange(5.0), [1, 2, 3]), "collinear"),
        (np.full((4, 3), np.nan), np.zeros((4, 3)), "finite"),
    ],
)
def test_degenerate_inputs_raise(source, target, message):
    with pytest.raises(RegistrationError, match=message):
        register_points(source, target)
