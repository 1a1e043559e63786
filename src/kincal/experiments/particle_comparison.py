"""The memoir's particle filter against the tempered SMC sampler on one RS10N campaign (chapter 3).

Five identifications of one simulated campaign, compared on an independent
validation set by Δe (III.24) against the true positions: the memoir's EKF, the
memoir's EKF + PF pipeline, the same without the random walk, an EKF followed by
the SMC sampler, and the relinearised EKF as the Gaussian reference.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from kincal.analysis.metrics import evaluate
from kincal.calibration.compare import compare_methods
from kincal.particles import ParticleCollapseWarning

__all__ = ["PARTICLE_COMPARISON_KEYS", "particle_comparison", "particle_comparison_facts"]

#: Glue key of each compared run's validation RMS, by the run's label (the table's index).
PARTICLE_COMPARISON_KEYS = {"ekf-memoir": "rms_ekf_memoir", "EKF + pf-memoir (memoir)": "rms_pf_memoir",
                            "EKF + pf-memoir, U = 0": "rms_pf_static", "EKF + smc": "rms_smc",
                            "ekf (relinearised)": "rms_ekf"}

_RMS = "validation RMS Δe vs truth [mm]"


def particle_comparison(robot, identification, validation, *, n_particles: int, n_particles_smc: int,
                        smc_ekf_method: str = "ekf", rng=0) -> tuple[dict, pd.DataFrame]:
    """Run the five identifications of the comparison and tabulate them.

    ``n_particles`` and ``n_particles_smc`` are the particles of ``pf-memoir`` and of the SMC
    sampler, started from ``smc_ekf_method``'s estimate.  Returns the results by label (the keys
    of :data:`PARTICLE_COMPARISON_KEYS`) and the table: validation RMS against truth [mm],
    collapse, median ESS, fewest distinct particles, SMC steps, run time [s].
    """
    configs = {
        "ekf-memoir": ("ekf-memoir", {}),
        "EKF + pf-memoir (memoir)": ("ekf+pf", {"particle_method": "pf-memoir", "n_particles": n_particles}),
        "EKF + pf-memoir, U = 0": ("ekf+pf", {"particle_method": "pf-memoir", "n_particles": n_particles,
                                             "process_covariance": 0}),
        "EKF + smc": ("ekf+pf", {"ekf_method": smc_ekf_method, "particle_method": "smc",
                                "n_particles": n_particles_smc}),
        "ekf (relinearised)": ("ekf", {}),
    }
    with warnings.catch_warnings():  # the memoir's PF warns that its cloud collapses: the table says so
        warnings.filterwarnings("ignore", message="particle cloud collapsed", category=ParticleCollapseWarning)
        results, compared, _ = compare_methods(robot, identification, validation, configs, rng=rng,
                                               diagnostics=("collapsed", "median_ess", "min_distinct", "n_steps"))
    table = pd.DataFrame({_RMS: compared["val_rms_vs_truth_mm"],
                          "collapse warning": compared["collapsed"].eq(True),
                          "median ESS": compared["median_ess"], "min distinct": compared["min_distinct"],
                          "SMC steps": compared["n_steps"], "run time [s]": compared["time_ms"] / 1e3})
    return results, table.rename_axis("method")


def particle_comparison_facts(robot, validation, results: dict, table: pd.DataFrame) -> dict:
    """The numbers the chapter states about the comparison, formatted as it prints them:
    ``rms_before`` (nominal model, mm), one :data:`PARTICLE_COMPARISON_KEYS` key per run (mm),
    ``smc_steps`` and ``pf_median_ess``."""
    before = evaluate(robot, validation, np.zeros(robot.n_parameters))["truth"]["before"]["rms"]
    facts = {"rms_before": f"{before:.3f}"}
    facts.update({key: f"{table.loc[label, _RMS]:.4f}" for label, key in PARTICLE_COMPARISON_KEYS.items()})
    facts["smc_steps"] = int(results["EKF + smc"].diagnostics.family.n_steps)
    facts["pf_median_ess"] = f"{table.loc['EKF + pf-memoir (memoir)', 'median ESS']:.1f}"
    return facts
