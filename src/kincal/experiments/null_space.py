"""What the measurements of the RS10N can determine (chapter 5): spectra, identifiable sets, the null direction.

The mathematics is :mod:`kincal.analysis.identifiability` (SVD, pivoted QR, null-space
coordinates) and :mod:`kincal.analysis.observability` (indices, pose selection); these
functions run it over several models, methods or designs and return the tables
and the numbers the chapter states, so its code cells are calls.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from kincal.analysis.identifiability import (
    analyse,
    identifiable_subset,
    lever_arm_scale,
    null_coordinates,
)
from kincal.analysis.observability import CRITERIA
from kincal.calibration import calibrate
from kincal.experiments.pose_count import first_at_or_below, random_equivalent
from kincal.model.error_model import CalibrationModel
from kincal.particles import ParticleCollapseWarning

__all__ = ["design_summary", "model_spectra", "null_direction_behaviour", "pose_count_facts", "subset_table"]


def model_spectra(models: dict, joints, *, lever_arm: float = 1000.0) -> tuple[pd.DataFrame, dict]:
    """Rank, conditioning and unidentifiable directions of several models at the same poses.

    Parameters
    ----------
    models : dict of str to (Robot, array_like or None)
        Label → (robot, deviations at which the Jacobian is taken, shape (p,), robot units,
        or ``None`` for nominal).
    joints : array_like, shape (M, n_joints)
        Poses [rad].
    lever_arm : float
        Lever arm [mm] of the second scaling (:func:`~kincal.analysis.identifiability.lever_arm_scale`):
        1 mrad counts as the displacement it causes this far away.

    Returns
    -------
    table : pandas.DataFrame
        One row per model (index ``model``): rank, deficiency, σ_min/σ_max, the condition number
        of the identifiable part with column equilibration and with the lever-arm scaling, the
        unidentifiable directions and the weakest identifiable direction.
    analyses : dict of str to (Robot, numpy.ndarray of shape (M, 3, p), Identifiability)
        Per label: the robot, its stacked Jacobian (III.7) and its column-equilibrated analysis.
    """
    analyses, rows = {}, []
    for label, (arm, x) in models.items():
        J = CalibrationModel(arm, joints).jacobian(x)
        info = analyse(J, arm.parameter_names)
        lever = analyse(J, arm.parameter_names, scale=lever_arm_scale(arm.parameter_units, lever_arm))
        analyses[label] = (arm, J, info)
        rows.append({"model": label, "rank": info.rank, "deficiency": info.deficiency,
                     "sigma_min/sigma_max": info.singular_values[-1] / info.singular_values[0],
                     "condition (identifiable, equilibrated)": info.condition_number,
                     f"condition (identifiable, lever arm {lever_arm / 1000:g} m)": lever.condition_number,
                     "unidentifiable directions": "; ".join(info.null_directions()) or "none",
                     "weakest identifiable direction": info.weakest_direction()})
    return pd.DataFrame(rows).set_index("model"), analyses


def subset_table(analyses: dict, labels) -> pd.DataFrame:
    """The minimal identifiable set of each model by QR with column pivoting, and how sharp its cut is.

    Parameters
    ----------
    analyses : dict
        As returned by :func:`model_spectra`.
    labels : sequence of str
        Models to show, in order.

    Returns
    -------
    pandas.DataFrame
        Index ``model``; columns: parameters kept, those dropped, and ``|R_kk|/|R_11|`` of the
        last kept and the first dropped pivot (NaN when nothing is dropped).
    """
    rows = []
    for label in labels:
        arm, J, _ = analyses[label]
        subset = identifiable_subset(J, arm.parameter_names)
        r = subset.r_diagonal
        rows.append({"model": label, "kept": len(subset.kept), "dropped": ", ".join(subset.dropped) or "none",
                     "|R_kk|/|R_11| last kept": r[subset.rank - 1],
                     "|R_kk|/|R_11| first dropped": r[subset.rank] if subset.rank < r.size else np.nan})
    return pd.DataFrame(rows).set_index("model")


def null_direction_behaviour(robot, identification, methods, *, rng) -> tuple[pd.DataFrame, list[str]]:
    """Each method's estimate along the one null direction of ``robot`` at the identification poses.

    Every method is run on the same data; its estimate is split by
    :func:`~kincal.analysis.identifiability.null_coordinates` into its coordinate ``c`` along the
    first null direction (for the plain RS10N ``(Δd2 − Δd3)/2``) and the identifiable rest.

    Parameters
    ----------
    robot : Robot
        The model; its parameter names must include ``d2`` and ``d3``.
    identification : Dataset
        Simulated measurements with ``truth["deviations"]`` (a dict by parameter name).
    methods : sequence of str
        Registered calibration methods (:func:`kincal.calibration.calibrate`).
    rng : int or numpy.random.Generator
        Seed passed to every method.

    Returns
    -------
    table : pandas.DataFrame
        Index ``method``; columns: the estimate of ``c`` [mm], its true value [mm], the standard
        deviation of ``c`` the method's covariance reports [mm] (NaN without a covariance) and
        the error of ``Δd2 + Δd3`` [mm].
    collapsed : list of str
        The methods (as inline code) that raised a :class:`~kincal.particles.ParticleCollapseWarning`.
    """
    names = robot.parameter_names
    truth = np.array([identification.truth["deviations"][name] for name in names])
    info = analyse(CalibrationModel(robot, identification.joints).jacobian(), names)
    i2, i3 = names.index("d2"), names.index("d3")
    c_true = null_coordinates(info, truth)["coordinates"][0]
    rows, collapsed = [], []
    for method in methods:
        with warnings.catch_warnings(record=True) as caught:  # a particle filter's collapse is reported, not raised
            warnings.simplefilter("always", ParticleCollapseWarning)
            result = calibrate(robot, identification, method, rng=rng)
        if any(issubclass(w.category, ParticleCollapseWarning) for w in caught):
            collapsed.append(f"`{method}`")
        nc = null_coordinates(info, result.estimate, result.covariance)
        rows.append({"method": method, "c = (d2-d3)/2 estimate [mm]": nc["coordinates"][0],
                     "c truth [mm]": c_true,
                     "reported std of c [mm]": nc["std"][0] if "std" in nc else np.nan,
                     "error of d2+d3 [mm]": result.estimate[i2] + result.estimate[i3] - truth[i2] - truth[i3]})
    return pd.DataFrame(rows).set_index("method"), collapsed


def design_summary(designs: pd.DataFrame, criteria=CRITERIA) -> tuple[pd.DataFrame, dict]:
    """The median random set against the set selected by each criterion, and what the comparison says.

    Parameters
    ----------
    designs : pandas.DataFrame
        Rows of :func:`kincal.analysis.observability.design_comparison`: ``design`` (``"random"`` or
        ``"selected by <criterion>"``), one column per criterion, ``floor_mm``.
    criteria : sequence of str
        The criteria of the comparison (each with a ``"selected by <criterion>"`` row).

    Returns
    -------
    summary : pandas.DataFrame
        Row ``"random (median)"`` then one row per selected set; the indices and ``floor [µm]``.
    facts : dict
        ``floor_random_compare_um``, ``floor_O1_compare_um``, ``floor_O2_compare_um`` (µm, when
        O1/O2 are criteria), ``not_own_best`` (the criteria whose own set is beaten on their own
        index, comma-separated, or ``"none"``) and ``all_above_median`` (``"every"`` when every
        selected set beats the random median on every index, else ``"not every"``).
    """
    random = designs[designs.design == "random"].drop(columns="design")
    selected = designs[designs.design != "random"].set_index("design")
    summary = pd.concat([random.median().rename("random (median)").to_frame().T, selected])
    summary["floor [µm]"] = 1000 * summary.pop("floor_mm")
    facts = {"floor_random_compare_um": float(summary.loc["random (median)", "floor [µm]"])}
    for c in ("O1", "O2"):
        if f"selected by {c}" in summary.index:
            facts[f"floor_{c}_compare_um"] = float(summary.loc[f"selected by {c}", "floor [µm]"])
    beaten = [c for c in criteria if selected[c].idxmax() != f"selected by {c}"]
    facts["not_own_best"] = ", ".join(beaten) if beaten else "none"
    above = all((selected[c] > random[c].median()).all() for c in criteria)
    facts["all_above_median"] = "every" if above else "not every"
    return summary, facts


def pose_count_facts(table: pd.DataFrame, noise_std: float) -> dict:
    """The numbers the chapter states about the pose-count curve.

    Parameters
    ----------
    table : pandas.DataFrame
        :func:`kincal.experiments.pose_count.median_table` of the curve: index the pose count,
        columns ``(design, estimator)`` with the ``floor`` estimator, values in µm.
    noise_std : float
        Tracker noise σ per axis [mm]; the per-point noise is σ√3.

    Returns
    -------
    dict
        ``floor8_selected_um``, ``floor8_random_um`` (at 8 poses, or at the smallest count
        without 8), ``floor_max_random_um``, ``floor_max_selected_um`` (at the largest count),
        ``equiv8``, ``equiv16`` (random poses worth 8 and 16 selected ones, ``"n/a"`` when
        that count was not run) and ``n_noise_selected``, ``n_noise_random`` (the first count
        whose floor is at most σ√3).
    """
    floors = table.xs("floor", axis=1, level="estimator")
    at8 = floors.loc[8] if 8 in floors.index else floors.iloc[0]
    largest = floors.index.max()
    per_point_um = 1000 * noise_std * np.sqrt(3)
    return {"floor8_selected_um": float(at8["selected"]), "floor8_random_um": float(at8["random"]),
            "floor_max_random_um": float(floors.loc[largest, "random"]),
            "floor_max_selected_um": float(floors.loc[largest, "selected"]),
            "equiv8": random_equivalent(floors, 8) if 8 in floors.index else "n/a",
            "equiv16": random_equivalent(floors, 16) if 16 in floors.index else "n/a",
            "n_noise_selected": first_at_or_below(floors, "selected", per_point_um),
            "n_noise_random": first_at_or_below(floors, "random", per_point_um)}
