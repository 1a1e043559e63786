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
    models : dict of str to (Robot, array_like (p,) or None)
        Label → (robot, deviations [rad, mm] the Jacobian is taken at, None for nominal).
    joints : array_like, shape (M, n_joints)
        Poses [rad].
    lever_arm : float
        Lever arm [mm] of the second scaling (:func:`~kincal.analysis.identifiability.lever_arm_scale`).

    Returns
    -------
    table : pandas.DataFrame
        Per model: rank, deficiency, σ_min/σ_max, both condition numbers, the directions.
    analyses : dict of str to (Robot, ndarray (M, 3, p), Identifiability)
        Per label: the robot, its Jacobian (III.7) and its column-equilibrated analysis.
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
    """The minimal identifiable set of each model ``labels`` of :func:`model_spectra`'s ``analyses``:
    kept count, dropped names, ``|R_kk|/|R_11|`` of the last kept and first dropped pivot."""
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
    """Each method's estimate along the first null direction (for the RS10N ``c = (Δd2 − Δd3)/2``).

    Parameters
    ----------
    robot : Robot
        With parameters ``d2`` and ``d3``.
    identification : Dataset
        Simulated measurements with ``truth["deviations"]``.
    methods : sequence of str
        Methods of :func:`kincal.calibration.calibrate`, each run with ``rng``.

    Returns
    -------
    table : pandas.DataFrame
        Per method: ``c`` estimated, true and its reported std, the error of ``Δd2 + Δd3`` [mm].
    collapsed : list of str
        The methods (inline code) whose particle cloud collapsed.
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
    """The median random set against the set selected by each criterion.

    ``designs``: rows of :func:`kincal.analysis.observability.design_comparison`.  Returns the
    summary (row ``"random (median)"``, then the selected sets; indices and ``floor [µm]``) and the
    facts the chapter states: the floors [µm], ``not_own_best`` (criteria beaten on their own
    index) and ``all_above_median`` (``"every"``/``"not every"``).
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
    """The numbers the chapter states about the pose-count curve (``table``: its
    :func:`~kincal.experiments.pose_count.median_table` [µm]; ``noise_std`` σ per axis [mm]): the
    floors at 8 poses and at the largest count, the random poses worth 8 and 16 selected ones,
    the first counts whose floor is at most the per-point noise σ√3."""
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
