"""The scipy calls that replaced hand-written code give the hand-written numbers.

Roll-pitch-yaw matrices, batched (``scipy.spatial.transform.Rotation``), and the angles back, the
Kabsch registration (``Rotation.align_vectors``) and the bootstrap interval of the study
claims (``scipy.stats.bootstrap``) against the implementations they replaced, kept here
as the references.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from kincal.model.orientation import matrix_to_rpy, rpy_to_matrix
from kincal.analysis.registration import register_points
from kincal.study.claims import compare


def _old_rpy_to_matrix(rpy):
    roll, pitch, yaw = (float(v) for v in rpy)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _old_matrix_to_rpy(r):
    r = np.asarray(r, dtype=float)[:3, :3]
    return np.array([math.atan2(r[2, 1], r[2, 2]), math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0])),
                     math.atan2(r[1, 0], r[0, 0])])


def _old_register_points(a, b, w=None):
    w = np.ones(len(a)) if w is None else np.asarray(w, dtype=float)
    w = w / w.sum()
    mean_a, mean_b = w @ a, w @ b
    u, _, vt = np.linalg.svd(((a - mean_a) * w[:, None]).T @ (b - mean_b))
    sign = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rotation = vt.T @ np.diag([1.0, 1.0, sign]) @ u.T
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = mean_b - rotation @ mean_a
    return transform


def _old_bootstrap_interval(a, b, n_boot, seed):
    log_ratio = np.log(a / b)
    rng = np.random.default_rng(seed)
    boot = np.median(log_ratio[rng.integers(0, log_ratio.size, size=(n_boot, log_ratio.size))], axis=1)
    return np.exp(np.quantile(boot, [0.025, 0.975]))


ANGLES = np.random.default_rng(0).uniform(-np.pi, np.pi, (500, 3)) * [1.0, 0.499, 1.0]


def test_rpy_both_ways_and_batched_match_the_closed_forms():
    for rpy in ANGLES:
        np.testing.assert_allclose(rpy_to_matrix(rpy), _old_rpy_to_matrix(rpy), rtol=0, atol=1e-15)
        rotation = _old_rpy_to_matrix(rpy)
        np.testing.assert_allclose(matrix_to_rpy(rotation), _old_matrix_to_rpy(rotation), rtol=0, atol=1e-12)
        np.testing.assert_allclose(matrix_to_rpy(rotation), rpy, rtol=0, atol=1e-12)
    batch = ANGLES.reshape(5, 100, 3)
    expected = np.array([_old_rpy_to_matrix(r) for r in ANGLES]).reshape(5, 100, 3, 3)
    np.testing.assert_allclose(rpy_to_matrix(batch), expected, rtol=0, atol=1e-15)
    assert rpy_to_matrix(ANGLES[0]).shape == (3, 3)


def test_matrix_to_rpy_takes_a_transform_and_is_quiet_at_gimbal_lock():
    transform = np.eye(4)
    transform[:3, :3] = _old_rpy_to_matrix([0.3, math.pi / 2, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # scipy's "Gimbal lock detected" is not passed on
        rpy = matrix_to_rpy(transform)
    np.testing.assert_allclose(rpy_to_matrix(rpy), transform[:3, :3], atol=1e-12)


@pytest.mark.parametrize("weighted", [False, True])
def test_kabsch_by_align_vectors_matches_the_svd_and_never_reflects(weighted):
    rng = np.random.default_rng(1)
    for k in range(100):
        a = 500.0 * rng.normal(size=(int(rng.integers(3, 40)), 3))
        w = rng.uniform(0.0, 1.0, len(a)) if weighted else None
        b = a @ _old_rpy_to_matrix(rng.uniform(-3, 3, 3)).T + 1000.0 * rng.normal(size=3)
        b += (k % 5) * rng.normal(size=a.shape)  # up to 4 mm of noise
        if k % 7 == 0:
            b = -b  # a mirror image: the best proper rotation, not the reflection
        new, old = register_points(a, b, w), _old_register_points(a, b, w)
        np.testing.assert_allclose(new[:3, :3], old[:3, :3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(new[:3, 3], old[:3, 3], rtol=0, atol=1e-9)  # mm, translations ~1e3 mm
        assert np.linalg.det(new[:3, :3]) == pytest.approx(1.0)


def test_bootstrap_interval_matches_the_hand_written_percentile_bootstrap():
    """Same seeded generator, same resample indices: the interval agrees to rounding."""
    rng = np.random.default_rng(5)
    for seed in range(100):
        n = int(rng.integers(2, 60))
        a, b = rng.lognormal(size=n), rng.lognormal(size=n) * rng.uniform(0.5, 2.0)
        np.testing.assert_allclose(compare(a, b, seed=seed)["ci"], _old_bootstrap_interval(a, b, 2000, seed),
                                   rtol=1e-12)
    assert compare([2.0], [1.0])["ci"] == (2.0, 2.0)  # one pair: every resample is that pair
