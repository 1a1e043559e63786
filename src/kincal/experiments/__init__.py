"""The memoir's RS10N experiments (Chapter III.7), re-run: Table 3 and Figures 23–24.

:func:`~kincal.experiments.run.run_experiment` simulates the memoir's campaign (Schémas 2 and 3;
the default seed gives the canonical ``data/campaigns/rs10n-memoir``), identifies it with the
memoir's EKF (``"ekf-memoir"``), the particle filter after it (``"ekf+pf"``) and the comparison
methods, all through :func:`kincal.calibration.calibrate`, each on its own random stream
(:func:`~kincal.experiments.methods.method_rng`: adding a method changes no other), and returns an
:class:`~kincal.experiments.result.ExperimentResult`; :func:`~kincal.experiments.outputs.write_outputs`
writes its tables, ``metrics.json`` and figures, never over another run's results.  Chapter 5's
analyses are in ``pose_count`` and ``null_space``, chapter 3's in ``particle_comparison``.
"""

from __future__ import annotations

from kincal.experiments.floors import campaign_noise_floor, linearisation_error
from kincal.experiments.methods import SMC_MAX_MOVES, method_options
from kincal.experiments.outputs import OUTPUT_FILES, check_output_dir, write_outputs
from kincal.experiments.parameters import DEFAULTS, MEMOIR_EKF, MEMOIR_EKF_PF, PARTICLE_METHODS, check_parameters
from kincal.experiments.pose_count import pose_count_curve
from kincal.experiments.result import ExperimentResult
from kincal.experiments.run import run_experiment

__all__ = ["DEFAULTS", "ExperimentResult", "MEMOIR_EKF", "MEMOIR_EKF_PF", "OUTPUT_FILES", "PARTICLE_METHODS",
           "SMC_MAX_MOVES", "campaign_noise_floor", "check_output_dir", "check_parameters", "linearisation_error",
           "method_options", "pose_count_curve", "run_experiment", "write_outputs"]
