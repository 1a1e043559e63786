"""The tables of an experiment: Table 3 (memoir layout), the estimates and the Δe summary.

Functions of an :class:`~kincal.experiments.result.ExperimentResult`; its methods
``table3``, ``rendered_table3``, ``estimates`` and ``summary`` call them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from kincal.analysis.metrics import error_statistics
from kincal.experiments.parameters import MEMOIR_EKF, MEMOIR_EKF_PF
from kincal.published import table3 as published_table3

__all__ = ["QUANTITIES", "TABLE3_STEMS", "estimates", "rendered_table3", "summary", "table3"]

#: Table 3 quantities: column stem, DH letter, unit.
QUANTITIES = (("dalpha", "alpha", "rad"), ("da", "a", "mm"), ("dd", "d", "mm"), ("dtheta", "theta", "rad"))

#: Column stems of Table 3 (``dalpha_rad``, ``da_mm``, ``dd_mm``, ``dtheta_rad``).
TABLE3_STEMS = tuple(f"{stem}_{unit}" for stem, _, unit in QUANTITIES)


def table3(result):
    """Table 3 of ``result`` in the memoir's layout, full precision (see ``ExperimentResult.table3``)."""
    n = result.robot.n_joints
    index = pd.Index(range(1, n + 1), name="joint")
    columns = {}

    def block(prefix, vector):
        by_name = dict(zip(result.names, vector))
        for stem, letter, unit in QUANTITIES:
            offset = 1 if letter in ("alpha", "a") else 0
            columns[f"{prefix}_{stem}_{unit}"] = [by_name[f"{letter}{i - offset}"] for i in index]

    block("ekf", result.results[MEMOIR_EKF].estimate)
    block("ekfpf", result.results[MEMOIR_EKF_PF].estimate)
    block("truth", result.truth)
    published = published_table3()
    for prefix, source in (("published_ekf", "ekf"), ("published_ekfpf", "ekf_pf")):
        for stem in TABLE3_STEMS:
            columns[f"{prefix}_{stem}"] = published[f"{source}_{stem}"].to_numpy()
    return pd.DataFrame(columns, index=index)


def rendered_table3(table, decimals: int = 4, groups=("ekf", "ekfpf", "truth", "published_ekf", "published_ekfpf")):
    """``table`` (from :func:`table3`) as displayed: rounded, grouped columns (see ``ExperimentResult.rendered_table3``)."""
    t = table
    keep = [c for c in t.columns if any(c.startswith(g + "_") and c[len(g) + 1:] in TABLE3_STEMS for g in groups)]
    t = t[keep]
    groups = {"ekf": "EKF (regenerated)", "ekfpf": "EKF+PF (regenerated)", "truth": "truth (simulated arm)",
              "published_ekf": "EKF (published)", "published_ekfpf": "EKF+PF (published)"}
    quantity = {"dalpha_rad": "Δα [rad]", "da_mm": "Δa [mm]", "dd_mm": "Δd [mm]", "dtheta_rad": "Δθ [rad]"}
    tuples = []
    for column in t.columns:
        for prefix in sorted(groups, key=len, reverse=True):
            if column.startswith(prefix + "_") and column[len(prefix) + 1:] in quantity:
                tuples.append((groups[prefix], quantity[column[len(prefix) + 1:]]))
                break
    out = t.round(decimals)
    out.columns = pd.MultiIndex.from_tuples(tuples)
    return out


def estimates(result):
    """Every method's estimate and standard deviation per parameter, with the truth (DataFrame)."""
    data = {"unit": list(result.units), "truth": result.truth}
    for label, res in result.results.items():
        data[label] = res.estimate
        data[f"{label}_std"] = res.std if res.std is not None else np.full(len(result.names), np.nan)
    return pd.DataFrame(data, index=pd.Index(result.names, name="parameter"))


def summary(result):
    """Δe statistics per method on both sets, and the noise floor (see ``ExperimentResult.summary``)."""
    rows = {}
    for label in ["before", *result.results]:
        row = {}
        for group in ("identification", "validation"):
            for ref, errors in (("", result.delta_e), ("truth_", result.delta_e_truth)):
                stats = error_statistics(errors[group][label])
                for key in ("mean", "rms", "max"):
                    row[f"{group}_{ref}{key}_mm"] = stats[key]
        rows[label] = row
    floor = {k: np.nan for k in next(iter(rows.values()))}
    for group in ("identification", "validation"):
        floor[f"{group}_rms_mm"] = result.floor[f"{group}_rms_vs_measured"]
        floor[f"{group}_truth_rms_mm"] = result.floor[f"{group}_rms_vs_truth"]
    rows["noise floor"] = floor
    frame = pd.DataFrame.from_dict(rows, orient="index")
    frame.index.name = "method"
    return frame
