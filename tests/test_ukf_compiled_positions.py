"""The UKF's sigma points go through the compiled kernel when it is selected (the fast configuration).

``tests/test_filter_reference.py`` checks that the numbers agree with the recorded references
under either kernel; this checks that the compiled path is the one taken, and only where it applies.
"""

import numpy as np
import pytest

from kincal import _kinematics_numba
from kincal.calibration import calibrate
from kincal.kinematics import use_kernel
from kincal.robot import rs10n
from kincal.simulation import simulate_campaign

pytestmark = pytest.mark.skipif(not _kinematics_numba.AVAILABLE, reason="numba is not installed")


@pytest.fixture(scope="module")
def campaign():
    ident, _ = simulate_campaign(rs10n(), truth="realistic", n_identification=20, n_validation=1, rng=4)
    return ident


def _counting(monkeypatch):
    calls = []
    original = _kinematics_numba.positions

    def counted(robot, q, params, point):
        calls.append(np.shape(params))
        return original(robot, q, params, point)

    monkeypatch.setattr(_kinematics_numba, "positions", counted)
    return calls


def test_sigma_points_use_the_compiled_kernel_when_selected(monkeypatch, campaign):
    calls = _counting(monkeypatch)
    with use_kernel("numba"):
        fast = calibrate(rs10n(), campaign, "ukf", rng=0)
    sigma = [shape for shape in calls if shape == (2 * 24 + 1, 24)]
    assert len(sigma) == len(campaign)  # one call per measurement, all 49 sigma points at once
    slow = calibrate(rs10n(), campaign, "ukf", rng=0)
    np.testing.assert_allclose(fast.estimate, slow.estimate, rtol=0, atol=1e-8)


def test_default_kernel_and_hayati_chains_stay_on_numpy(monkeypatch, campaign):
    calls = _counting(monkeypatch)
    calibrate(rs10n(), campaign, "ukf", rng=0)
    hayati = rs10n().replace(hayati=(3,))
    data, _ = simulate_campaign(hayati, truth="realistic", n_identification=10, n_validation=1, rng=5)
    with use_kernel("numba"):
        calibrate(hayati, data, "ukf", rng=0)
    assert not [shape for shape in calls if len(shape) == 2 and shape[0] >= 2 * 24 + 1]
