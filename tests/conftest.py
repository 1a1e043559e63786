import numpy as np
import pytest

from kincal.kalman.demo import simulate_campaign
from kincal.robot import rs10n


@pytest.fixture(scope="session")
def robot():
    return rs10n()


def campaign(robot, seed, n=100, noise_std=0.01):
    """Identification and validation campaigns sharing one set of true deviations."""
    rng = np.random.default_rng(seed)
    ident = simulate_campaign(robot, n, rng, noise_std=noise_std)
    truth = np.array([ident.truth["deviations"][name] for name in robot.parameter_names])
    valid = simulate_campaign(robot, n, rng, deviations=truth, noise_std=noise_std)
    return ident, valid, truth
