"""Elementary transforms (I.1) and DH link transforms (I.3)/(III.1)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kincal.model.kinematics import forward_kinematics
from kincal.model.robot import Robot
from kincal.model.transforms import link_transform, rot, trans

angles = st.floats(-10.0, 10.0, allow_nan=False)
lengths = st.floats(-2000.0, 2000.0, allow_nan=False)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
@given(theta=angles)
@settings(max_examples=30, deadline=None)
def test_rotation_is_proper_and_fixes_its_axis(axis, theta):
    t = rot(axis, theta)
    r = t[:3, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    e = np.eye(3)["xyz".index(axis)]
    np.testing.assert_allclose(r @ e, e, atol=1e-12)
    np.testing.assert_array_equal(t[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(t[:3, 3], 0)


def test_rotations_match_the_memoir_matrices():
    theta = 0.3
    c, s = np.cos(theta), np.sin(theta)
    np.testing.assert_allclose(rot("x", theta)[:3, :3], [[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_allclose(rot("Y", theta)[:3, :3], [[c, 0, s], [0, 1, 0], [-s, 0, c]])
    np.testing.assert_allclose(rot("z", theta)[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]])


@given(a=lengths, b=lengths, c=lengths, theta=angles)
@settings(max_examples=30, deadline=None)
def test_translation_composes_and_commutes_along_its_axis(a, b, c, theta):
    np.testing.assert_allclose(trans(a, b, c) @ trans(-a, -b, -c), np.eye(4), atol=1e-9)
    # Translating along z commutes with rotating about z (why (I.3) may order them either way).
    np.testing.assert_allclose(trans(0, 0, c) @ rot("z", theta), rot("z", theta) @ trans(0, 0, c), atol=1e-9)


def test_batched_shapes_equal_single_results():
    rng = np.random.default_rng(1)
    theta = rng.uniform(-3, 3, (4, 5))
    batch = rot("z", theta)
    assert batch.shape == (4, 5, 4, 4)
    np.testing.assert_allclose(batch[2, 3], rot("z", theta[2, 3]))
    assert trans(rng.normal(size=7), 0.0, 1.0).shape == (7, 4, 4)


def test_bad_axis_and_convention_are_named():
    with pytest.raises(ValueError, match="axis"):
        rot("w", 0.1)
    with pytest.raises(ValueError, match="convention"):
        link_transform("craig", 0, 0, 0, 0)


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_one_link_transform_equals_one_link_forward_kinematics(convention):
    rng = np.random.default_rng(7)
    alpha, a, d, offset = rng.uniform(-2, 2), rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(-1, 1)
    link = Robot("one link", convention, [(alpha, a, d, offset)], "R", [(-4.0, 4.0)])
    q = rng.uniform(-3, 3, (6, 1))
    expected = link_transform(convention, alpha, a, d, offset + q[:, 0])
    np.testing.assert_allclose(forward_kinematics(link, q, frame="last"), expected, atol=1e-9)


def test_standard_link_matrix_is_the_corrected_I4():
    # (I.4) with a_i (not alpha_i) in the last column.
    alpha, a, d, theta = 0.4, 120.0, 35.0, -0.7
    ca, sa, ct, st_ = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    expected = np.array(
        [[ct, -st_ * ca, st_ * sa, a * ct], [st_, ct * ca, -ct * sa, a * st_], [0, sa, ca, d], [0, 0, 0, 1]]
    )
    np.testing.assert_allclose(link_transform("standard", alpha, a, d, theta), expected, atol=1e-12)


def _chain_one_at_a_time(robot, q, x):
    """Multiply the link matrices of kincal.model.transforms for one pose and one parameter set."""
    n = robot.n_joints
    alpha, a, d, theta = (robot.nominal_parameters + x).reshape(4, n)
    frames = [robot.base]
    for i in range(n):
        frames.append(frames[-1] @ link_transform(robot.convention, alpha[i], a[i], d[i], theta[i] + q[i]))
    return np.stack(frames)


@pytest.mark.parametrize("convention", ["modified", "standard"])
def test_chained_link_transforms_equal_every_batched_joint_frame(convention):
    from kincal.model.kinematics import joint_frames
    from kincal.formats.robots import rs10n

    rng = np.random.default_rng(3)
    dh = rng.uniform(-1, 1, (6, 4)) * [1, 300, 300, 1] if convention == "standard" else rs10n().dh
    base = np.eye(4)
    base[:3, 3] = [10.0, -20.0, 30.0]
    robot = Robot("arm", convention, dh, "RRRRRR", rs10n().joint_limits, base=base)
    q = rng.uniform(-2, 2, (5, 6))
    x = rng.normal(0, 0.01, (2, 24))
    frames = joint_frames(robot, q, x)
    assert frames.shape == (2, 5, 7, 4, 4)
    for s in range(2):
        for m in range(5):
            np.testing.assert_allclose(frames[s, m], _chain_one_at_a_time(robot, q[m], x[s]), atol=1e-9)


def test_invert_transform_is_the_rigid_inverse_batched():
    from scipy.spatial.transform import Rotation

    from kincal.model.transforms import invert_transform

    rng = np.random.default_rng(11)
    T = np.broadcast_to(np.eye(4), (5, 7, 4, 4)).copy()
    T[..., :3, :3] = Rotation.random(35, random_state=rng).as_matrix().reshape(5, 7, 3, 3)
    T[..., :3, 3] = rng.uniform(-3000.0, 3000.0, (5, 7, 3))  # mm
    inverse = invert_transform(T)
    assert inverse.shape == T.shape
    np.testing.assert_allclose(inverse, np.linalg.inv(T), rtol=0, atol=1e-9)  # translations ~1e3 mm
    np.testing.assert_allclose(inverse @ T, np.broadcast_to(np.eye(4), T.shape), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(inverse[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (5, 7, 4)))
    np.testing.assert_array_equal(inverse[..., :3, :3], np.swapaxes(T[..., :3, :3], -1, -2))
    np.testing.assert_allclose(invert_transform(T[2, 3]), inverse[2, 3], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        invert_transform(np.eye(3))
