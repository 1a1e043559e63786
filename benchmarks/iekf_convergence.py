"""The IEKF convergence test (kincal.calibration.kalman.REMAINING_POSTERIOR_SIGMA), measured.

For 16 simulated campaigns (RS10N memoir and realistic, UR5 and UR10 realistic, 4 seeds, 100 poses):
the pass steps of the default 3-pass iekf, its last step in posterior sigma, the change still to come
extrapolated from the last two steps, and the actual change to a 10-pass run, in posterior sigma.

Run: PYTHONPATH=src python benchmarks/iekf_convergence.py
"""

import warnings

import numpy as np

from kincal.calibration import calibrate
from kincal.simulation import simulate_campaign

warnings.simplefilter("ignore")  # ill-conditioning warnings: not what is measured
print("robot truth seed | steps (prior sigma) | last step (post sigma) | extrapolated remaining (post sigma) | actual |x3 - x10| (post sigma)")
for robot, truth in (("rs10n", "memoir"), ("ur5", "realistic"), ("ur10", "realistic"), ("rs10n", "realistic")):
    for seed in (1, 2, 3, 4):
        ident, _ = simulate_campaign(robot, truth=truth, n_identification=100, n_validation=50, rng=seed)
        r3 = calibrate(robot, ident, "iekf", rng=0)
        r10 = calibrate(robot, ident, "iekf", rng=0, passes=10)
        c = r3.diagnostics.family.convergence
        s = c.pass_steps_prior_sigma
        rate = s[-1] / s[-2] if len(s) >= 2 else np.nan
        extrap = c.last_step_posterior_sigma * rate / (1 - rate)
        m = r3.mask
        actual = np.max(np.abs(r3.estimate - r10.estimate)[m] / r10.std[m])
        print(robot, truth, seed, ["%.1e" % v for v in s], "%.2e" % c.last_step_posterior_sigma, "%.2e" % extrap,
              "%.2e" % actual, "converged:", c.converged)
