"""The memoir's RS10N experiments (Chapter III.7), re-run: Table 3 and Figures 23–24.

One call, :func:`~kincal.experiments.run.run_experiment`, does what the memoir's Schéma 2 and 3
describe — simulate a 100-pose laser-tracker campaign, identify the 24 DH
deviations with the memoir's EKF (``"ekf-memoir"``, P0 = Q = 1e-4 I,
R = 1e-4 I3), then run the particle filter initialised from the EKF result
(``"ekf+pf"``) — and, on the same data, the comparison methods (relinearised
EKF, UKF, tempered SMC, Levenberg–Marquardt).  It returns an
:class:`~kincal.experiments.result.ExperimentResult` holding the datasets, every
:class:`~kincal.calibration.CalibrationResult`, Δe (III.24) before and after
calibration on the identification and validation poses, the noise floor,
the identifiability analysis and the regenerated Table 3.
:func:`~kincal.experiments.outputs.write_outputs` writes ``table3.csv``, ``summary.csv``,
``estimates.csv``, ``metrics.json`` and the figures into an output folder.

Every method is called through :func:`kincal.calibration.calibrate` only, so
improvements of the methods reach these experiments without change here.

The package, one concern per module:

``parameters``
    :data:`~kincal.experiments.parameters.DEFAULTS`, the labels of the memoir's two experiments, :func:`~kincal.experiments.parameters.check_parameters`.
``methods``
    :func:`~kincal.experiments.methods.method_options` (the options of each method) and its random stream.
``run``
    :func:`~kincal.experiments.run.run_experiment`: campaign, calibrations, Δe.
``floors``
    What the data allow: the noise floor, :func:`~kincal.experiments.floors.linearisation_error`.
``result``, ``tables``
    :class:`~kincal.experiments.result.ExperimentResult` and its tables (Table 3, estimates, Δe summary).
``wording``
    The chapter's conclusions in words, and the named thresholds that choose them.
``outputs``
    :func:`~kincal.experiments.outputs.write_outputs`, :func:`~kincal.experiments.outputs.check_output_dir`, ``metrics.json``.
``pose_count``
    :func:`~kincal.experiments.pose_count.pose_count_curve`: calibrations at growing pose counts
    (chapter 5), on top of the pure indices of :mod:`kincal.analysis.observability`.
``null_space``
    Chapter 5's analyses over several models, methods and designs: spectra, minimal identifiable
    sets, each method on the null direction, the design comparison's summary.
``particle_comparison``
    Chapter 3's RS10N comparison of the particle methods (``pf-memoir`` against ``smc``).

Random streams.  The campaign is :func:`~kincal.simulation.simulate_campaign`
with ``rng=seed`` (so the default seed, 20240601, gives exactly the canonical
campaign ``data/campaigns/rs10n-memoir``); each method gets its own stream
``SeedSequence(seed, spawn_key=(1000, crc32(label)))``, so adding a method to
``methods`` changes no other method's result.

Output folders.  A run never overwrites another run's results:
:func:`~kincal.experiments.outputs.write_outputs` refuses a folder that already holds a result
(``metrics.json``, ``table3.csv``...) unless that result was produced with
exactly the same parameters (then its files are regenerated identically and
nothing is lost).  The pipeline (``kincal reproduce``, ``kincal
run-notebook``) gives every run a fresh, empty folder.  Files are written
into a hidden temporary folder first and moved into place at the end, so an
error leaves no half-written result.
"""

from __future__ import annotations

from kincal.experiments.floors import campaign_noise_floor, linearisation_error
from kincal.experiments.methods import SMC_MAX_MOVES, method_options
from kincal.experiments.outputs import OUTPUT_FILES, check_output_dir, write_outputs
from kincal.experiments.parameters import DEFAULTS, MEMOIR_EKF, MEMOIR_EKF_PF, PARTICLE_METHODS, check_parameters
from kincal.experiments.pose_count import pose_count_curve
from kincal.experiments.result import ExperimentResult
from kincal.experiments.run import run_experiment
from kincal.experiments.tables import published_table3

__all__ = [
    "DEFAULTS",
    "ExperimentResult",
    "MEMOIR_EKF",
    "MEMOIR_EKF_PF",
    "OUTPUT_FILES",
    "PARTICLE_METHODS",
    "SMC_MAX_MOVES",
    "campaign_noise_floor",
    "check_output_dir",
    "check_parameters",
    "linearisation_error",
    "method_options",
    "pose_count_curve",
    "published_table3",
    "run_experiment",
    "write_outputs",
]
