"""Hayati's parallel-axis parameterisation (Robot.hayati)."""

import numpy as np
import pytest

import kincal
from kincal.model.robot import RobotError
from kincal.formats.robot_file import read_robot_file, write_robot_file

RS10N = kincal.rs10n()
HAYATI = RS10N.replace(hayati=(3,))


def _rank(jacobian):
    stacked = jacobian.reshape(-1, jacobian.shape[-1])
    stacked = stacked / np.linalg.norm(stacked, axis=0)
    s = np.linalg.svd(stacked, compute_uv=False)
    return int(np.sum(s > 1e-9 * s[0]))


def test_beta_replaces_d3_in_the_parameter_vector():
    assert HAYATI.parameter_names[14] == "beta2" and RS10N.parameter_names[14] == "d3"
    assert HAYATI.parameter_units[14] == "rad"
    assert HAYATI.nominal_parameters[14] == 0.0


def test_zero_beta_is_the_plain_arm():
    q = np.random.default_rng(0).uniform(-3, 3, (30, 6))
    np.testing.assert_allclose(kincal.forward_kinematics(HAYATI, q), kincal.forward_kinematics(RS10N, q), atol=1e-12)


def test_beta_is_a_rotation_about_y_before_translation_along_x():
    beta = 0.01
    x = np.zeros(24)
    x[14] = beta
    frames = kincal.joint_frames(HAYATI, np.zeros(6), x)[0]
    plain = kincal.joint_frames(RS10N, np.zeros(6))[0]
    c, s = np.cos(beta), np.sin(beta)
    rot_y = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])
    # Frame 3 = frame 2 RotX(alpha2) RotY(beta2) TransX(a2) RotZ(theta3) TransZ(d3) with alpha2 = 0.
    expected = plain[2] @ rot_y @ np.linalg.solve(plain[2], plain[3])
    np.testing.assert_allclose(frames[3], expected, atol=1e-9)


def test_hayati_removes_the_parallel_axis_singularity():
    rng = np.random.default_rng(1)
    q = rng.uniform(RS10N.joint_limits[:, 0], RS10N.joint_limits[:, 1], size=(100, 6))
    assert _rank(kincal.identification_jacobian(RS10N, q)) == 23  # d2 and d3 act along parallel axes
    assert _rank(kincal.identification_jacobian(HAYATI, q)) == 24


def test_hayati_jacobian_equals_central_differences_at_a_deviated_point():
    rng = np.random.default_rng(2)
    q = rng.uniform(-2, 2, (12, 6))
    x = rng.normal(scale=[0.02] * 6 + [1.0] * 6 + [1.0, 1.0, 0.02, 1.0, 1.0, 1.0] + [0.02] * 6)
    analytic = kincal.identification_jacobian(HAYATI, q, x)
    numeric = np.empty_like(analytic)
    for j in range(24):
        e = np.zeros(24)
        e[j] = 1e-6
        numeric[..., j] = (kincal.smr_positions(HAYATI, q, x + e) - kincal.smr_positions(HAYATI, q, x - e)) / 2e-6
    scale = np.max(np.abs(analytic), axis=(0, 1))
    np.testing.assert_array_less(np.max(np.abs(analytic - numeric), axis=(0, 1)), 1e-6 * scale)


def test_calibrated_hayati_robot_and_file_round_trip(tmp_path):
    x = np.zeros(24)
    x[14], x[13] = 0.003, 0.5  # beta2 and d2
    calibrated = HAYATI.with_deviations(x)
    assert calibrated.beta[2] == 0.003 and calibrated.dh[2, 2] == RS10N.dh[2, 2]
    q = np.random.default_rng(3).uniform(-2, 2, (10, 6))
    np.testing.assert_allclose(kincal.smr_positions(calibrated, q), kincal.smr_positions(HAYATI, q, x), atol=1e-12)
    back = read_robot_file(write_robot_file(calibrated, tmp_path / "h.toml", angle_unit="rad"))
    assert back.hayati == (3,)
    np.testing.assert_array_equal(back.beta, calibrated.beta)


def test_invalid_hayati_settings():
    with pytest.raises(RobotError, match="distinct revolute joint in 2..6"):
        RS10N.replace(hayati=(1,))
    with pytest.raises(RobotError, match="beta may be non-zero only at hayati joints"):
        RS10N.replace(beta=[0, 0, 0.1, 0, 0, 0])
    from kincal.model.conventions import to_standard

    with pytest.raises(ValueError, match="no standard-DH form"):
        to_standard(HAYATI)
