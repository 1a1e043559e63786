"""The bootstrap filter's fast configuration: compiled kinematics at one pose and counter-based draws."""

import warnings

import numpy as np
import pytest

from kincal import _kinematics_numba
from kincal import kinematics as K
from kincal.particles import Gaussian, ParticleCollapseWarning, PositionLikelihood, bootstrap_filter
from kincal.robot import rs10n
from kincal.simulation import simulate_campaign

numba_only = pytest.mark.skipif(not _kinematics_numba.AVAILABLE, reason="numba not installed")


@numba_only
def test_one_pose_many_sets_goes_to_the_compiled_kernel_and_equals_numpy(monkeypatch):
    robot = rs10n()
    rng = np.random.default_rng(3)
    q = rng.uniform(-2.5, 2.5, size=(1, robot.n_joints))
    many = rng.normal(scale=0.02, size=(2, 300, robot.n_parameters))
    few = many[0, : K.ONE_POSE_SETS - 1]
    reference_many, reference_few = K.smr_positions(robot, q, many), K.smr_positions(robot, q, few)
    calls = []
    kernel = _kinematics_numba.positions
    monkeypatch.setattr(_kinematics_numba, "positions", lambda *a: calls.append(a[2].shape) or kernel(*a))
    with K.use_kernel("numba"):
        routed = K.smr_positions(robot, q, many)
        small = K.smr_positions(robot, q, few)
    assert calls == [(600, robot.n_parameters)]  # the many-sets call only
    assert routed.shape == reference_many.shape == (2, 300, 1, 3)
    np.testing.assert_allclose(routed, reference_many, rtol=0, atol=1e-9)  # mm, to rounding
    np.testing.assert_array_equal(small, reference_few)  # few sets: the numpy path itself


def _rs10n_filter(n_particles, n_poses, seed, draws):
    robot = rs10n()
    ident, _ = simulate_campaign(robot, truth="realistic", n_identification=n_poses, n_validation=1, rng=seed)
    like = PositionLikelihood(cov=1e-4)
    start = Gaussian(np.zeros(robot.n_parameters),
                     np.diag(np.where(np.array(robot.parameter_units) == "mm", 0.04, 1e-6)))

    def evaluate(k, x):
        return like(ident.positions[k] - K.smr_positions(robot, ident.joints[k : k + 1], x)[:, 0, :])

    rng = np.random.default_rng(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ParticleCollapseWarning)
        return bootstrap_filter(evaluate, n_poses, start.sample(n_particles, rng), rng, process_cov=1e-8, draws=draws)


@numba_only
def test_fast_configuration_is_deterministic_whatever_the_thread_count():
    numba = pytest.importorskip("numba")
    runs = []
    previous = numba.get_num_threads()
    try:
        for threads in (1, numba.config.NUMBA_NUM_THREADS, 1):
            numba.set_num_threads(threads)
            with K.use_kernel("numba"):
                runs.append(_rs10n_filter(5000, 6, 4, "counter"))
    finally:
        numba.set_num_threads(previous)
    for run in runs[1:]:
        for name in ("particles", "weights", "mean", "variance", "ess", "n_distinct"):
            np.testing.assert_array_equal(getattr(run, name), getattr(runs[0], name), err_msg=name)
