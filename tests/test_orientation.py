"""Roll/pitch/yaw both ways and Rodrigues' formula (:mod:`kincal.model.orientation`).

References independent of the implementations: products of the elementary
rotations of :mod:`kincal.model.transforms` for ``R = Rz(yaw) Ry(pitch) Rx(roll)``, the
hand-written Rodrigues formula, and scipy's ``as_euler`` away from gimbal lock.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincal.model.orientation import matrix_to_rpy, rotation_exp, rpy_to_matrix, skew
from kincal.model.transforms import rot

RNG = np.random.default_rng(7)
ANGLES = RNG.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi], (400, 3))


def _near_gimbal_lock(n=400):
    """Angles with pitch at and within 1e-16..1e-2 rad of ±π/2."""
    rpy = RNG.uniform(-np.pi, np.pi, (n, 3))
    gap = 10.0 ** RNG.uniform(-16, -2, n)
    gap[:20] = 0.0
    rpy[:, 1] = np.where(np.arange(n) % 2 == 0, 1.0, -1.0) * (np.pi / 2 - gap)
    return rpy


def _product(rpy):
    return (rot("z", rpy[..., 2]) @ rot("y", rpy[..., 1]) @ rot("x", rpy[..., 0]))[..., :3, :3]


def test_rpy_to_matrix_is_rz_ry_rx_batched():
    batch = ANGLES.reshape(4, 100, 3)
    np.testing.assert_allclose(rpy_to_matrix(batch), _product(batch), rtol=0, atol=1e-15)
    every = rpy_to_matrix(ANGLES)
    for k in (0, 17, 399):
        single = rpy_to_matrix(ANGLES[k])
        assert single.shape == (3, 3)
        np.testing.assert_allclose(single, every[k], rtol=0, atol=1e-15)
    assert rpy_to_matrix(np.zeros((0, 3))).shape == (0, 3, 3)


def test_matrix_to_rpy_batch_equals_single_case_and_takes_transforms():
    rotations = rpy_to_matrix(ANGLES).reshape(20, 20, 3, 3)
    batch = matrix_to_rpy(rotations)
    assert batch.shape == (20, 20, 3)
    transforms = np.broadcast_to(np.eye(4), (20, 20, 4, 4)).copy()
    transforms[..., :3, :3] = rotations
    np.testing.assert_allclose(matrix_to_rpy(transforms), batch, rtol=0, atol=1e-15)
    for i, j in [(0, 0), (3, 17), (19, 19)]:
        np.testing.assert_allclose(matrix_to_rpy(rotations[i, j]), batch[i, j], rtol=0, atol=1e-15)


@pytest.mark.parametrize("angles", [ANGLES, _near_gimbal_lock()], ids=["random", "near pitch ±π/2"])
def test_matrix_to_rpy_round_trip_to_rounding(angles):
    rotations = rpy_to_matrix(angles)
    rpy = matrix_to_rpy(rotations)
    np.testing.assert_allclose(rpy_to_matrix(rpy), rotations, rtol=0, atol=1e-15)
    np.testing.assert_allclose(_product(rpy), rotations, rtol=0, atol=1e-15)
    assert np.all(np.abs(rpy[:, 1]) <= np.pi / 2)
    assert np.all(np.abs(rpy) <= np.pi)


def test_matrix_to_rpy_gives_scipy_angles_away_from_gimbal_lock():
    inside = ANGLES[np.abs(ANGLES[:, 1]) < np.pi / 2 - 1e-3]
    rotations = Rotation.from_euler("xyz", inside).as_matrix()
    np.testing.assert_allclose(matrix_to_rpy(rotations), Rotation.from_matrix(rotations).as_euler("xyz"),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(matrix_to_rpy(rotations), inside, rtol=0, atol=1e-12)


def test_rotation_exp_is_rodrigues_batched_including_tiny_angles():
    axes = RNG.normal(size=(60, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([[0.0, 1e-15, 1e-9, 1e-5], RNG.uniform(-np.pi, np.pi, 54), [np.pi, -np.pi]])
    K = skew(axes)
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    expected = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    w = axes * angles[:, None]
    np.testing.assert_allclose(rotation_exp(w), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(rotation_exp(w.reshape(6, 10, 3)), expected.reshape(6, 10, 3, 3), rtol=0, atol=1e-15)
    assert rotation_exp(w[0]).shape == (3, 3)


@pytest.mark.parametrize("call, shape", [(rpy_to_matrix, (4,)), (rotation_exp, (2, 2)), (matrix_to_rpy, (3,)),
                                         (matrix_to_rpy, (2, 3, 4))])
def test_wrong_shapes_are_refused(call, shape):
    with pytest.raises(ValueError, match="shape"):
        call(np.zeros(shape))
