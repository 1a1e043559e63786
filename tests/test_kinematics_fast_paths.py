"""The specialised kinematic paths of issue 18 equal the batched numpy reference.

* :class:`kincal.kinematics.ScalarChain` (one pose, one set, Python floats: the
  sequential filters) — same operations in the same order, so equal to rounding
  (in practice bit for bit where ``math.cos`` and ``numpy.cos`` agree);
* :func:`kincal.kinematics.link_matrix_positions` (a few dozen sets at one pose:
  the UKF's sigma points) — 4x4 link products, equal to rounding;
* :func:`kincal.kinematics.positions_at_one_pose` (many sets at one pose: the
  bootstrap filter) — bit for bit the element-wise path, which
  :func:`~kincal.kinematics.smr_positions` now takes from 64 sets at one pose.
"""

import numpy as np
import pytest

from kincal.kinematics import (
    ScalarChain,
    point_in_world,
    propagate_frames,
    identification_jacobian,
    link_matrix_positions,
    positions_at_one_pose,
    smr_positions,
)
from kincal.robot import Robot, load_robot, rs10n

BASE = np.array([[0.0, -1.0, 0.0, 10.0], [1.0, 0.0, 0.0, 20.0], [0.0, 0.0, 1.0, 30.0], [0.0, 0.0, 0.0, 1.0]])


def _prismatic(convention):
    dh = np.array([[0.0, 0.0, 0.0, 0.0], [np.pi / 2, 50.0, 100.0, 0.3], [0.0, 200.0, 10.0, 0.0], [-np.pi / 2, 20, 5, 0]])
    return Robot(name=f"RPRR {convention}", convention=convention, dh=dh, joint_types="RPRR",
                 joint_limits=np.tile([-3.0, 3.0], (4, 1)), smr=np.array([1.0, 2.0, 3.0]),
                 flange=np.array([[1.0, 0, 0, 5], [0, 0, -1, 0], [0, 1, 0, 7], [0, 0, 0, 1]]))


ROBOTS = {
    "rs10n": rs10n(),
    "ur5": load_robot("ur5"),
    "rs10n-base": rs10n().replace(base=BASE),
    "prismatic-modified": _prismatic("modified"),
    "prismatic-standard": _prismatic("standard"),
}


@pytest.mark.parametrize("name", ROBOTS)
def test_scalar_chain_equals_the_batched_position_and_jacobian(name):
    robot = ROBOTS[name]
    rng = np.random.default_rng(0)
    chain = ScalarChain(robot)
    assert chain.supported
    for _ in range(20):
        q = rng.uniform(-3, 3, robot.n_joints)
        x = rng.normal(scale=0.01, size=robot.n_parameters)
        p, J = chain.position_and_jacobian(q, x)
        np.testing.assert_allclose(p, smr_positions(robot, q, x)[0], rtol=0, atol=1e-12 * np.abs(p).max())
        J_ref = identification_jacobian(robot, q, x)[0]
        np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-12 * np.abs(J_ref).max())


def test_scalar_chain_covers_a_hayati_joint_in_the_modified_convention():
    robot = rs10n().replace(hayati=(3,))
    rng = np.random.default_rng(1)
    q, x = rng.uniform(-3, 3, 6), rng.normal(scale=0.01, size=24)
    p, J = ScalarChain(robot).position_and_jacobian(q, x)
    np.testing.assert_allclose(p, smr_positions(robot, q, x)[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(J, identification_jacobian(robot, q, x)[0], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ROBOTS)
def test_link_matrix_positions_equal_the_batched_positions(name):
    robot = ROBOTS[name]
    rng = np.random.default_rng(2)
    q = rng.uniform(-3, 3, robot.n_joints)
    x = rng.normal(scale=0.01, size=(49, robot.n_parameters))
    got = link_matrix_positions(robot, q, robot.nominal_parameters + x)
    np.testing.assert_allclose(got, smr_positions(robot, q, x)[:, 0], rtol=0, atol=1e-11)


def test_hayati_chains_are_left_to_the_elementwise_path():
    robot = rs10n().replace(hayati=(3,))
    assert link_matrix_positions(robot, np.zeros(6), robot.nominal_parameters[None]) is None
    assert positions_at_one_pose(robot, np.zeros(6), np.zeros((100, 24))) is None


@pytest.mark.parametrize("name", ROBOTS)
def test_positions_at_one_pose_are_bit_for_bit_the_elementwise_path(name):
    robot = ROBOTS[name]
    rng = np.random.default_rng(3)
    q = rng.uniform(-3, 3, (1, robot.n_joints))
    for shape in ((200,), (7, 30)):
        x = rng.normal(scale=0.01, size=shape + (robot.n_parameters,))
        reference = point_in_world(propagate_frames(robot, q, x), robot.tool_point)
        assert np.array_equal(smr_positions(robot, q, x), reference)
        flat = x.reshape(-1, robot.n_parameters)
        assert np.array_equal(positions_at_one_pose(robot, q[0], flat), reference.reshape(-1, 3))


def test_positions_at_one_pose_chunks_and_reuses_its_buffers_safely():
    robot = rs10n()
    rng = np.random.default_rng(4)
    q = rng.uniform(-3, 3, (1, 6))
    x = rng.normal(scale=0.01, size=(1000, 24))
    first = smr_positions(robot, q, x, chunk=300)  # four chunks of the same buffers
    other = smr_positions(robot, q, x[::-1].copy())  # the buffers are rewritten by another call
    assert np.array_equal(first, point_in_world(propagate_frames(robot, q, x), robot.tool_point))
    assert np.array_equal(other[::-1], first)


@pytest.mark.parametrize("name", ROBOTS)
def test_one_set_at_many_poses_is_bit_for_bit_the_general_path(name, monkeypatch):
    import kincal.kinematics as kinematics

    robot = ROBOTS[name]
    rng = np.random.default_rng(5)
    q = rng.uniform(-3, 3, (300, robot.n_joints))
    x = rng.normal(scale=0.01, size=robot.n_parameters)
    fast = [kinematics.propagate_frames(robot, q, x), kinematics.forward_kinematics(robot, q, x), smr_positions(robot, q, x)]
    monkeypatch.setattr(kinematics, "ONE_SET_POSES", 10**9)  # the general path
    slow = [kinematics.propagate_frames(robot, q, x), kinematics.forward_kinematics(robot, q, x), smr_positions(robot, q, x)]
    assert all(np.array_equal(a, b) for a, b in zip(fast[0], slow[0]))
    assert np.array_equal(fast[1], slow[1]) and np.array_equal(fast[2], slow[2])
