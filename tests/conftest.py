from pathlib import Path

import numpy as np
import pytest

from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign


def pytest_configure(config):
    # hypothesis creates its example database, <where pytest runs>/.hypothesis, when a property test
    # first runs.  Under pytest-xdist that happens on one worker while another may be comparing the
    # repository's top-level listing before and after a command (tests/robustness/test_output_policy.py):
    # create it before any test runs.
    (Path.cwd() / ".hypothesis").mkdir(exist_ok=True)


@pytest.fixture(scope="session")
def robot():
    return rs10n()


def campaign(robot, seed, n=100, noise_std=0.01):
    """A ``realistic`` simulated campaign: identification and validation sets and the true deviations."""
    noise = f"gaussian:{noise_std}" if noise_std > 0 else "none"
    ident, valid = simulate_campaign(robot, truth="realistic", n_identification=n, n_validation=n,
                                     noise=noise, rng=np.random.default_rng(seed))
    truth = np.array([ident.truth["deviations"][name] for name in robot.parameter_names])
    return ident, valid, truth
