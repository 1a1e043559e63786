"""The bootstrap filter under the default (compiled) kernel with counter-based draws: deterministic."""

import warnings

import numpy as np
import pytest

from kincal.model import _kinematics_numba
from kincal.model import kinematics as K
from kincal.particles import Gaussian, ParticleCollapseWarning, PositionLikelihood, bootstrap_filter
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign

numba_only = pytest.mark.skipif(not _kinematics_numba.AVAILABLE, reason="numba not installed")


def _rs10n_filter(n_particles, n_poses, seed):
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
        return bootstrap_filter(evaluate, n_poses, start.sample(n_particles, rng), rng, process_cov=1e-8)


@numba_only
def test_fast_configuration_is_deterministic_whatever_the_thread_count():
    numba = pytest.importorskip("numba")
    runs = []
    previous = numba.get_num_threads()
    try:
        for threads in (1, numba.config.NUMBA_NUM_THREADS, 1):
            numba.set_num_threads(threads)
            with K.use_kernel("numba"):
                runs.append(_rs10n_filter(5000, 6, 4))
    finally:
        numba.set_num_threads(previous)
    for run in runs[1:]:
        for name in ("particles", "weights", "mean", "variance", "ess", "n_distinct"):
            np.testing.assert_array_equal(getattr(run, name), getattr(runs[0], name), err_msg=name)
