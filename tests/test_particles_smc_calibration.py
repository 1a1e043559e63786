"""The SMC method on simulated RS10N campaigns: lm's accuracy, and the same posterior from either start.

Accuracy only — never time (the machines are shared): the Laplace-started sampler's
validation RMS is within 1.1x of Levenberg–Marquardt's on the same campaigns, for
several seeds, alone and after the memoir's EKF.
"""

import numpy as np
import pytest

from kincal.calibration import calibrate
from kincal.analysis.metrics import evaluate
from kincal.formats.robots import rs10n
from kincal.simulation import simulate_campaign

ROBOT = rs10n()


def _campaign(seed, n=100, noise="gaussian:0.01"):
    return simulate_campaign(ROBOT, truth="realistic", n_identification=n, n_validation=100, noise=noise,
                             rng=np.random.default_rng(seed))


def _rms(valid, result):
    return evaluate(ROBOT, valid, result.estimate)["truth"]["after"]["rms"]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_smc_validation_rms_within_10_percent_of_lm(seed):
    ident, valid = _campaign(seed)
    lm = _rms(valid, calibrate(ROBOT, ident, "lm"))
    smc = calibrate(ROBOT, ident, "smc", rng=seed)
    pipeline = calibrate(ROBOT, ident, "ekf+pf", particle_method="smc", rng=seed)
    for result in (smc, pipeline):
        d = result.diagnostics.family
        assert d.reached_one and d.laplace.converged, d
        assert d.final_ess == pytest.approx(d.n_particles)  # equally weighted after the final move
        assert _rms(valid, result) <= 1.1 * lm, (_rms(valid, result), lm)


def test_laplace_and_prior_starts_sample_the_same_posterior():
    """Six joint offsets, 20 poses, σ = 0.1 mm: the slow prior-started bridge and the Laplace start agree."""
    ident, _ = _campaign(5, n=20, noise="gaussian:0.1")
    mask = [n.startswith("theta") for n in ROBOT.parameter_names]
    common = dict(mask=mask, measurement_std=0.1, n_particles=1000)
    runs = {start: [calibrate(ROBOT, ident, "smc", rng=seed, initialisation=start, **common) for seed in range(3)]
            for start in ("laplace", "reference")}
    m = np.asarray(mask)
    means = {k: np.array([r.estimate[m] for r in v]) for k, v in runs.items()}
    stds = {k: np.array([r.std[m] for r in v]) for k, v in runs.items()}
    sd = stds["reference"].mean(axis=0)
    # Posterior means agree to a fraction of a posterior σ (Monte Carlo error of 1000 particles: ~0.03 σ).
    assert np.all(np.abs(means["laplace"].mean(0) - means["reference"].mean(0)) < 0.15 * sd)
    np.testing.assert_allclose(stds["laplace"].mean(0), sd, rtol=0.1)
    assert all(r.diagnostics.family.n_steps > 3 for r in runs["reference"])  # the prior start needs a real bridge
    assert all(r.diagnostics.family.n_steps <= 2 for r in runs["laplace"])


def test_unidentifiable_direction_keeps_the_prior_spread_from_a_narrow_ekf_start():
    """d2 and d3 (parallel axes) are known only through their sum: each keeps 2 mm / √2 of the 2 mm prior.

    The memoir's EKF covariance is far narrower in that direction; the Laplace start does not inherit it.
    """
    ident, _ = _campaign(1)
    result = calibrate(ROBOT, ident, "ekf+pf", ekf_method="ekf-memoir", particle_method="smc", rng=0)
    names = list(ROBOT.parameter_names)
    for name in ("d2", "d3"):
        assert result.std[names.index(name)] == pytest.approx(2.0 / np.sqrt(2.0), rel=0.1), name
    ekf_std = result.diagnostics.ekf.std
    assert ekf_std[names.index("d2")] < 0.2  # the EKF's own spread there: P0 = 1e-4 plus 100 steps of Q = 1e-4
