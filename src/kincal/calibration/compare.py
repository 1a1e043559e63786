"""Run several methods on one campaign and tabulate them against the noise floor."""

from __future__ import annotations

import numpy as np

from kincal.calibration.base import calibrate
from kincal.calibration.diagnostics import known_keys
from kincal.analysis.metrics import evaluate, noise_floor, parameter_error
from kincal.model.error_model import CalibrationModel
from kincal.formats.robots import load_robot


def true_vector(robot, dataset) -> np.ndarray | None:
    """True DH deviations (4n,) of a simulated dataset, or None."""
    robot = load_robot(robot)
    truth = (dataset.truth or {}).get("deviations")
    if truth is None:
        return None
    return np.array([truth[name] for name in robot.parameter_names])


def compare_methods(robot, identification, validation, runs: dict, *, measurement_std: float = 0.01, rng=0,
                    diagnostics=()):
    """Calibrate with every entry of ``runs`` and summarise.

    Parameters
    ----------
    robot : Robot or str
    identification, validation : Dataset
        Simulated campaigns (with ``true_positions`` and ``truth``).
    runs : dict of str to (method, options dict)
        Label → how to run it.
    measurement_std : float
        σ used for the noise floor [mm].
    rng : int or numpy.random.Generator
        Passed to every :func:`~kincal.calibration.calibrate` call.
    diagnostics : sequence of str
        Keys of each result's ``diagnostics`` (the keys of ``result.json``,
        :func:`kincal.calibration.diagnostics.known_keys`) to add as columns of
        the table (NaN where a method does not report one), e.g.
        ``("min_distinct", "n_steps")``.

    Returns
    -------
    results : dict of str to CalibrationResult
    table : pandas.DataFrame
        One row per run: time, validation RMS/max against truth and measured,
        ratio to the floor, parameter RMS error on the identifiable subspace,
        mean NIS, then the requested ``diagnostics``.
    floor : dict
        :func:`~kincal.analysis.metrics.noise_floor` at the true deviations.

    Raises
    ------
    ValueError
        If a key of ``diagnostics`` is none of any method's (checked before anything runs).
    """
    import pandas as pd  # deferred: pandas is slow to import and only this table needs it

    unknown = [key for key in diagnostics if key not in known_keys()]
    if unknown:
        raise ValueError(f"diagnostics: {', '.join(map(repr, unknown))} is not a diagnostics key of any method; "
                         f"known keys: {', '.join(sorted(known_keys()))}")
    robot = load_robot(robot)
    truth = true_vector(robot, identification)
    at = truth if truth is not None else np.zeros(robot.n_parameters)
    J = CalibrationModel(robot, identification.joints).jacobian(at)
    Jv = CalibrationModel(robot, validation.joints).jacobian(at)
    floor = noise_floor(J, Jv, measurement_std**2 * np.eye(3))
    results, rows = {}, []
    for label, (method, options) in runs.items():
        res = calibrate(robot, identification, method, rng=rng, **dict(options))
        results[label] = res
        ev = evaluate(robot, validation, res.estimate)
        row = {"run": label, "method": method, "time_ms": 1e3 * res.run_time_s,
               "val_rms_vs_measured_mm": ev["measured"]["after"]["rms"],
               "val_max_vs_measured_mm": ev["measured"]["after"]["max"]}
        if "truth" in ev:
            row["val_rms_vs_truth_mm"] = ev["truth"]["after"]["rms"]
            row["ratio_to_floor"] = ev["truth"]["after"]["rms"] / floor["rms_vs_truth"]
        if truth is not None:
            pe = parameter_error(res.estimate, truth, jacobian=J, names=robot.parameter_names)
            row["identifiable_param_error_scaled"] = pe["identifiable_rms_scaled"]
        innovation = res.diagnostics.innovation
        row["nis_mean"] = np.nan if innovation is None else innovation.nis_mean
        reported = res.diagnostics.as_dict()
        row.update({key: reported.get(key, np.nan) for key in diagnostics})
        rows.append(row)
    return results, pd.DataFrame(rows).set_index("run"), floor
