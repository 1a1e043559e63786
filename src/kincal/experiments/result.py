"""The result of one run of the memoir's experiments, and its views (tables, conclusions, metrics)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from kincal.analysis import identifiability
from kincal.analysis.metrics import error_statistics
from kincal.experiments import wording
from kincal.experiments.parameters import MEMOIR_EKF, MEMOIR_EKF_PF, QUANTITIES, TABLE3_STEMS
from kincal.io.json import to_jsonable
from kincal.model.dataset import Dataset
from kincal.model.error_model import CalibrationModel
from kincal.model.robot import Robot
from kincal.published import table3 as published_table3

__all__ = ["ExperimentResult"]


@dataclass(eq=False)
class ExperimentResult:
    """Everything one run of the memoir's experiments produced.

    Attributes
    ----------
    config : dict
        Normalised parameters (:func:`~kincal.experiments.parameters.check_parameters`).
    robot : Robot
        Nominal RS10N with the configured SMR offset.
    identification, validation : Dataset
        The simulated campaign (measured and true positions, truth).
    truth : ndarray, shape (24,)
        True deviations [rad, mm], order (III.8).
    results : dict of str to CalibrationResult
        ``"ekf-memoir"``, ``"ekf+pf"``, then ``config["methods"]`` in order.
    delta_e, delta_e_truth : dict
        ``[set][label]`` Δe (III.24) per pose (M,) [mm] against the measured (the noise-free)
        positions; ``set`` "identification" or "validation", ``label`` "before" or a method.
    floor : dict
        Noise floor (:func:`~kincal.analysis.metrics.noise_floor`) ``{set}_rms_vs_{truth,measured}`` [mm].
    identifiability : dict
        ``"nominal"``, ``"truth"``: :class:`~kincal.analysis.identifiability.Identifiability` there.
    linearisation : dict
        ``|K(X_N + X) − K(X_N) − J X|`` at the true X [mm]: ``median``, ``max``, ``per_pose`` (M,).
    """

    config: dict
    robot: Robot
    identification: Dataset
    validation: Dataset
    truth: np.ndarray
    results: dict
    delta_e: dict
    delta_e_truth: dict
    floor: dict
    identifiability: dict
    linearisation: dict

    @property
    def names(self) -> tuple:
        return self.robot.parameter_names

    @property
    def units(self) -> tuple:
        return self.robot.parameter_units

    def table3(self):
        """Table 3 in the memoir's layout, full precision (pandas DataFrame).

        Index ``joint`` 1–6; row i holds Δα_{i-1}, Δa_{i-1}, Δd_i, Δθ_i (rad,
        mm).  Columns ``ekf_*`` (the memoir's EKF), ``ekfpf_*`` (EKF+PF),
        ``truth_*`` (the simulated arm) and ``published_ekf_*``,
        ``published_ekfpf_*`` (the memoir's printed values), each with the
        stems ``dalpha_rad, da_mm, dd_mm, dtheta_rad``.
        """
        index = pd.Index(range(1, self.robot.n_joints + 1), name="joint")
        columns = {}
        for prefix, vector in (("ekf", self.results[MEMOIR_EKF].estimate),
                               ("ekfpf", self.results[MEMOIR_EKF_PF].estimate), ("truth", self.truth)):
            by_name = dict(zip(self.names, vector))
            for stem, letter, unit in QUANTITIES:
                offset = 1 if letter in ("alpha", "a") else 0
                columns[f"{prefix}_{stem}_{unit}"] = [by_name[f"{letter}{i - offset}"] for i in index]
        published = published_table3()
        for prefix, source in (("published_ekf", "ekf"), ("published_ekfpf", "ekf_pf")):
            for stem in TABLE3_STEMS:
                columns[f"{prefix}_{stem}"] = published[f"{source}_{stem}"].to_numpy()
        return pd.DataFrame(columns, index=index)

    def rendered_table3(self, decimals: int = 4, groups=("ekf", "ekfpf", "truth", "published_ekf", "published_ekfpf")):
        """Table 3 as displayed: rounded to the memoir's 4 decimals, grouped columns.

        Parameters
        ----------
        decimals : int
            Decimals shown (the memoir prints 4).
        groups : sequence of str
            Column groups to show, from ``ekf``, ``ekfpf`` (regenerated), ``truth``,
            ``published_ekf``, ``published_ekfpf``; the book shows the regenerated pair in
            the memoir's layout and the truth and published columns in a second table.
        """
        names = {"ekf": "EKF (regenerated)", "ekfpf": "EKF+PF (regenerated)", "truth": "truth (simulated arm)",
                 "published_ekf": "EKF (published)", "published_ekfpf": "EKF+PF (published)"}
        quantity = {"dalpha_rad": "Δα [rad]", "da_mm": "Δa [mm]", "dd_mm": "Δd [mm]", "dtheta_rad": "Δθ [rad]"}
        shown = [(g, s) for g in names if g in groups for s in TABLE3_STEMS]  # in table3()'s column order
        out = self.table3()[[f"{g}_{s}" for g, s in shown]].round(decimals)
        out.columns = pd.MultiIndex.from_tuples([(names[g], quantity[s]) for g, s in shown])
        return out

    def estimates(self):
        """Every method's estimate and standard deviation per parameter, with the truth (DataFrame)."""
        data = {"unit": list(self.units), "truth": self.truth}
        for label, res in self.results.items():
            data[label] = res.estimate
            data[f"{label}_std"] = res.std if res.std is not None else np.full(len(self.names), np.nan)
        return pd.DataFrame(data, index=pd.Index(self.names, name="parameter"))

    def summary(self):
        """Δe statistics [mm] per method: ``{set}_{mean,rms,max}_mm`` against the measured positions,
        ``{set}_truth_…`` against the noise-free ones; last row the ``noise floor``."""
        rows = {}
        for label in ["before", *self.results]:
            rows[label] = {f"{group}_{ref}{key}_mm": value for group in ("identification", "validation")
                           for ref, errors in (("", self.delta_e), ("truth_", self.delta_e_truth))
                           for key, value in _mean_rms_max(errors[group][label])}
        floor = {k: np.nan for k in rows["before"]}
        for group in ("identification", "validation"):
            floor[f"{group}_rms_mm"] = self.floor[f"{group}_rms_vs_measured"]
            floor[f"{group}_truth_rms_mm"] = self.floor[f"{group}_rms_vs_truth"]
        rows["noise floor"] = floor
        return pd.DataFrame.from_dict(rows, orient="index").rename_axis("method")

    def identifiable_error(self, label: str, *, rtol: float = 1e-2) -> dict:
        """Estimate minus truth on the well-identified directions, in units of its stated σ.

        The Jacobian at the true arm is cut at ``rtol`` (1e-2 drops the weakly identifiable
        ``Δd2 − Δd3`` that ``Δα2`` makes, s/s_max ≈ 1e-3); in the kept scaled basis ``V``,
        ``z_i = (Vᵀ D⁻¹ (x̂ − x))_i / sqrt((Vᵀ D⁻¹ C D⁻¹ V)_ii)``.

        Returns
        -------
        dict
            ``z`` (r,), ``max_abs_z``, ``chi2`` (Mahalanobis², r degrees of
            freedom), ``rank`` r, or ``None`` values for a method without covariance.
        """
        res = self.results[label]
        J = CalibrationModel(self.robot, self.identification.joints).jacobian(self.truth)
        info = identifiability.analyse(J, self.names, rtol=rtol)
        V, D = info.identifiable_basis, info.scale
        if res.covariance is None:
            return {"z": None, "max_abs_z": None, "chi2": None, "rank": info.rank}
        y = V @ ((res.estimate - self.truth) / D)
        C = V @ (res.covariance / np.outer(D, D)) @ V.T
        std = np.sqrt(np.clip(np.diag(C), 0.0, None))
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(std > 0, y / std, np.inf)
        try:
            chi2 = float(y @ np.linalg.solve(C, y))
        except np.linalg.LinAlgError:
            chi2 = float("inf")
        return {"z": z, "max_abs_z": float(np.max(np.abs(z))), "chi2": chi2, "rank": int(info.rank)}

    def best_method(self) -> str:
        """Label of the method with the smallest validation RMS Δe against the true positions."""
        return min(self.results, key=lambda k: error_statistics(self.delta_e_truth["validation"][k])["rms"])

    def validation_rms(self, label: str, *, truth: bool = True) -> float:
        errors = self.delta_e_truth if truth else self.delta_e
        return error_statistics(errors["validation"][label])["rms"]

    def conclusions(self) -> dict:
        """Numbers and sentence fragments for the chapter's prose (:func:`kincal.experiments.wording.conclusions`)."""
        return wording.conclusions(self)

    def metrics(self) -> dict:
        """Machine-readable record of the run (``metrics.json``), JSON-ready (:func:`~kincal.io.json.to_jsonable`:
        NaN becomes ``null``, ±inf ``"inf"``/``"-inf"``)."""
        summary = self.summary()
        methods = {}
        for label, res in self.results.items():
            entry = {"method": res.method, "options": res.options, "estimate": dict(zip(self.names, res.estimate)),
                     "std": None if res.std is None else dict(zip(self.names, res.std)),
                     "delta_e_mm": dict(summary.loc[label])}
            ie = self.identifiable_error(label)
            entry["identifiable_error"] = {"max_abs_z": ie["max_abs_z"], "chi2": ie["chi2"], "rank": ie["rank"]}
            warnings = res.diagnostics.warnings
            if warnings:
                entry["warnings"] = warnings
            methods[label] = entry
        return to_jsonable({
            "schema": "kincal-experiment/1",
            "config": self.config,
            "robot": self.robot.name,
            "truth": dict(zip(self.names, self.truth)),
            "noise_floor_mm": self.floor,
            "delta_e_before_mm": dict(summary.loc["before"]),
            "methods": methods,
            "identifiability": {k: v.as_dict() for k, v in self.identifiability.items()},
            "linearisation_error_mm": {key: self.linearisation[key] for key in ("median", "max")},
            "conclusions": self.conclusions(),
        })


def _mean_rms_max(delta_e):
    stats = error_statistics(delta_e)
    return [(key, stats[key]) for key in ("mean", "rms", "max")]
