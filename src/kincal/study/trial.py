"""Run one Monte Carlo trial: simulate, calibrate, measure against the floor.

:func:`run_trial` never raises: a failure (of the method, the specification or the simulation) is
recorded with the ``stage`` that failed, so one bad trial cannot stop a study.  The methods of a
cell calibrate the same campaign, which each process simulates once (:data:`CAMPAIGN_CACHE_SIZE`).
"""

from __future__ import annotations

import copy
import functools
import time
import traceback
import warnings

import numpy as np

from kincal.analysis import identifiability
from kincal.analysis.metrics import evaluate, noise_floor, parameter_error
from kincal.calibration import calibrate
from kincal.calibration.base import uses_field
from kincal.calibration.compare import true_vector
from kincal.formats.robots import load_robot
from kincal.io.json import to_jsonable
from kincal.model.error_model import CalibrationModel
from kincal.simulation import parse_noise, simulate_campaign
from kincal.study.spec import (START_STD, TrialSpec, campaign_key, data_seed, method_seed, start_scale,
                               start_seed)

#: Simulated campaigns (with their floors) kept per process: the run order of a study puts
#: the trials of one campaign together (:func:`kincal.study.engine.run_study`).
CAMPAIGN_CACHE_SIZE = 8

#: Record fields holding measured numbers (NaN when the trial failed).
METRICS = (
    "val_rms_vs_truth_mm",
    "val_rms_vs_measured_mm",
    "val_rms_before_vs_truth_mm",
    "floor_vs_truth_mm",
    "floor_vs_measured_mm",
    "ratio_vs_truth",
    "ratio_vs_measured",
    "param_error_identifiable",
    "param_error_rms_mm",
    "param_error_rms_rad",
    "run_time_s",
)

#: Column order of a study table (spec fields first, then what was measured).
RECORD_FIELDS = (
    "noise", "truth", "label", "method", "options", "seed", "n_identification", "n_validation",
    "coverage", "start", "robot", "schema", "key", "data_seed", "status", "stage", "error",
) + METRICS + ("rank", "null_directions", "fixed_parameters", "rank_at_truth", "condition_at_truth", "n_warnings", "warnings",
               "trial_time_s")

#: Fields that depend on the machine, not on the specification.
TIMING_FIELDS = ("run_time_s", "trial_time_s")


def _noise_std(noise, dataset) -> np.ndarray:
    """Per-pose, per-axis standard deviation of the measurement noise, (M, 3) [mm]."""
    tracker = (dataset.metadata or {}).get("tracker_position_mm")
    return noise.std(dataset.true_positions, None if tracker is None else np.asarray(tracker))


def campaign_floor(robot, identification, validation, truth_vector, noise) -> dict:
    """Noise floor (:func:`kincal.analysis.metrics.noise_floor`) for a campaign with any noise model.

    The Cramér–Rao floor of the *Gaussian* noise with the model's covariance per pose (rows of the
    identification Jacobian whitened by their σ; the validation noise enters ``rms_vs_measured``
    through its mean variance).  For heavy-tailed noise a robust estimator can go below it (it
    bounds the best *linear* estimator for that covariance, not every one).

    Returns
    -------
    dict
        ``rms_vs_truth``, ``rms_vs_measured`` [mm]; at the nominal model (what the campaign's
        design allows) ``rank``, ``null_directions`` and ``fixed_parameters`` (those
        :func:`kincal.analysis.identifiability.identifiable_subset`, the selector of ``kincal
        calibrate`` and chapter 5, leaves out); at the true arm, whose small deviations can turn a
        null direction into a barely identifiable one, ``rank_at_truth`` and ``condition_at_truth``
        (column-scaled); the Jacobians ``J`` at the truth (the floor's) and ``J_nominal``.
    """
    J = CalibrationModel(robot, identification.joints).jacobian(truth_vector)
    Jv = CalibrationModel(robot, validation.joints).jacobian(truth_vector)
    sigma = _noise_std(noise, identification)  # (M, 3)
    sigma_v = _noise_std(noise, validation)
    if not (np.all(np.isfinite(sigma)) and np.all(sigma > 0)):
        raise ValueError(f"noise model {noise.spec!r} has no finite positive standard deviation: no floor")
    floor = noise_floor(J / sigma[:, :, None], Jv, np.eye(3), R_validation=np.diag(np.mean(sigma_v**2, axis=0)))
    names = list(robot.parameter_names)
    at_truth = identifiability.analyse(J, names=names)
    J0 = CalibrationModel(robot, identification.joints).jacobian(np.zeros_like(truth_vector))
    at_nominal = identifiability.analyse(J0, names=names)
    return {
        "rms_vs_truth": floor["rms_vs_truth"],
        "rms_vs_measured": floor["rms_vs_measured"],
        "rank": int(at_nominal.rank),
        "null_directions": [identifiability.format_combination(row, names) for row in at_nominal.null_space],
        "fixed_parameters": [n for n, kept in zip(names, identifiability.identifiable_subset(J0, names).mask)
                             if not kept],
        "rank_at_truth": int(at_truth.rank),
        "condition_at_truth": float(at_truth.condition_number),
        "J": J,
        "J_nominal": J0,
    }


def _simulate(key: tuple):
    """The identification and validation datasets and the true vector (p,) of the campaign ``key`` (:func:`campaign_key`)."""
    robot_name, truth, noise, n_identification, n_validation, coverage, seed = key
    robot = _robot(robot_name)
    identification, validation = simulate_campaign(
        robot, truth=truth, n_identification=n_identification, n_validation=n_validation,
        noise=parse_noise(noise), coverage=coverage, rng=seed)
    return identification, validation, true_vector(robot, identification)


def _floor(key: tuple) -> dict:
    """:func:`campaign_floor` of the campaign of ``key``."""
    identification, validation, truth = _cached_simulate(key)
    return campaign_floor(_robot(key[0]), identification, validation, truth, parse_noise(key[2]))


#: The built-in robots by name, read once per process (a Robot is immutable: its arrays are read-only).
_robot = functools.lru_cache(maxsize=None)(load_robot)
_cached_simulate = functools.lru_cache(maxsize=CAMPAIGN_CACHE_SIZE)(_simulate)
_cached_floor = functools.lru_cache(maxsize=CAMPAIGN_CACHE_SIZE)(_floor)


def clear_campaign_cache() -> None:
    """Forget the campaigns this process kept (:data:`CAMPAIGN_CACHE_SIZE`)."""
    _cached_simulate.cache_clear()
    _cached_floor.cache_clear()


def run_trial(spec: TrialSpec, *, reuse_campaign: bool = True) -> dict:
    """Simulate the campaign of ``spec``, calibrate it and measure the result.

    Parameters
    ----------
    spec : TrialSpec
    reuse_campaign : bool
        Take the campaign and its floor from this process's cache of recent campaigns
        (a private copy) when a trial of the same campaign ran here; ``False``: always
        simulate it afresh.  The record is the same either way, timings aside.

    Returns
    -------
    dict
        JSON-ready record, the fields of :data:`RECORD_FIELDS`: the spec's, ``key``, ``data_seed``,
        ``status`` (``"ok"``, ``"error"`` or ``"non-finite"``), ``stage`` and ``error`` text of a
        failure, the :data:`METRICS` (validation RMS of Δe (III.24) against the true and the
        measured positions, the noise floor, their ratios, the parameter error on the subspace
        identifiable at the nominal model as position effect [mm], the raw RMS errors by unit,
        the method's run time), the identifiability fields of :func:`campaign_floor`, the
        method's warnings, ``trial_time_s``.
    """
    t0 = time.perf_counter()
    record = {**spec.as_dict(), "key": spec.key(), "data_seed": data_seed(spec), **dict.fromkeys(METRICS, float("nan")),
              "status": "ok", "stage": "", "error": "", "rank": None, "null_directions": [], "fixed_parameters": [],
              "rank_at_truth": None, "condition_at_truth": float("nan"),
              "n_warnings": 0, "warnings": []}
    stage = "simulate"
    try:
        robot = _robot(spec.robot)
        key = campaign_key(spec)
        # the cached campaign as a private copy: a method may not change what the next trial sees
        identification, validation, truth = copy.deepcopy(_cached_simulate(key)) if reuse_campaign else _simulate(key)
        stage = "floor"
        floor = copy.deepcopy(_cached_floor(key)) if reuse_campaign else \
            campaign_floor(robot, identification, validation, truth, parse_noise(spec.noise))
        record.update(floor_vs_truth_mm=floor["rms_vs_truth"], floor_vs_measured_mm=floor["rms_vs_measured"],
                      **{k: floor[k] for k in ("rank", "null_directions", "fixed_parameters", "rank_at_truth",
                                               "condition_at_truth")})
        stage = "options"
        options = spec.option_dict
        scale = start_scale(spec.start)
        if scale > 0:
            if not uses_field(spec.method, "start"):
                raise ValueError(f"method {spec.method!r} takes no initial value (start={spec.start!r})")
            units = np.array(robot.parameter_units)
            std = np.where(units == "mm", START_STD["mm"], START_STD["rad"])
            options["start"] = scale * std * np.random.default_rng(start_seed(spec)).standard_normal(std.size)
        stage = "calibrate"
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = calibrate(robot, identification, spec.method, rng=method_seed(spec), **options)
        messages = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
        record.update(run_time_s=float(result.run_time_s), n_warnings=len(caught), warnings=messages[:5])
        stage = "evaluate"
        if not np.all(np.isfinite(result.estimate)):
            record.update(status="non-finite", stage=stage, error="the estimate has non-finite entries")
        else:
            ev = evaluate(robot, validation, result.estimate)
            # Identifiable part at the nominal model (the campaign's design; the
            # d2 - d3 direction is removed), in position units: each parameter's
            # error times the RMS of its Jacobian column over the 3M rows —
            # comparable across pose counts and between mm and rad parameters.
            pe = parameter_error(result.estimate, truth, jacobian=floor["J_nominal"], names=robot.parameter_names)
            units = np.array(robot.parameter_units)
            error = pe["error"]
            record.update(
                val_rms_vs_truth_mm=ev["truth"]["after"]["rms"],
                val_rms_vs_measured_mm=ev["measured"]["after"]["rms"],
                val_rms_before_vs_truth_mm=ev["truth"]["before"]["rms"],
                ratio_vs_truth=ev["truth"]["after"]["rms"] / floor["rms_vs_truth"],
                ratio_vs_measured=ev["measured"]["after"]["rms"] / floor["rms_vs_measured"],
                param_error_identifiable=pe["identifiable_rms_scaled"] / np.sqrt(3 * spec.n_identification),
                param_error_rms_mm=float(np.sqrt(np.mean(error[units == "mm"] ** 2))),
                param_error_rms_rad=float(np.sqrt(np.mean(error[units == "rad"] ** 2))),
            )
    except Exception as exc:  # a failing trial is a result, not a crash
        last = traceback.extract_tb(exc.__traceback__)[-1]
        record.update(status="error", stage=stage,
                      error=f"{type(exc).__name__}: {exc} ({last.filename.rsplit('/', 1)[-1]}:{last.lineno})")
    record["trial_time_s"] = time.perf_counter() - t0
    return to_jsonable(record, nonfinite="keep")
