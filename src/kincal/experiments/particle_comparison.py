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

    Parameters
    ----------
    robot : Robot
    identification, validation : Dataset
        A simulated campaign (with ``truth`` and ``true_positions``).
    n_particles : int
        Particles of the memoir's filter ``pf-memoir``.
    n_particles_smc : int
        Particles of the tempered SMC sampler.
    smc_ekf_method : {"ekf", "ekf-memoir"}
        The EKF whose estimate starts the sampler.
    rng : int or numpy.random.Generator
        Passed to every calibration.

    Returns
    -------
    results : dict of str to CalibrationResult
        By label (the keys of :data:`PARTICLE_COMPARISON_KEYS`).
    table : pandas.DataFrame
        Index ``method``; the validation RMS against truth [mm], whether the particle cloud
        collapsed, the median ESS, the fewest distinct particles, the SMC steps and the run time [s].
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
    """The numbers the chapter states about the comparison, formatted as it prints them.

    Parameters
    ----------
    robot : Robot
    validation : Dataset
        The comparison's validation set.
    results, table
        As returned by :func:`particle_comparison`.

    Returns
    -------
    dict
        ``rms_before`` (the nominal model's validation RMS against truth, mm, 3 decimals), one
        key of :data:`PARTICLE_COMPARISON_KEYS` per run (mm, 4 decimals), ``smc_steps`` (int)
        and ``pf_median_ess`` (the memoir pipeline's median ESS, 1 decimal).
    """
    before = evaluate(robot, validation, np.zeros(robot.n_parameters))["truth"]["before"]["rms"]
    facts = {"rms_before": f"{before:.3f}"}
    facts.update({key: f"{table.loc[label, _RMS]:.4f}" for label, key in PARTICLE_COMPARISON_KEYS.items()})
    facts["smc_steps"] = int(results["EKF + smc"].diagnostics.family.n_steps)
    facts["pf_median_ess"] = f"{table.loc['EKF + pf-memoir (memoir)', 'median ESS']:.1f}"
    return facts
