"""The result of one run of the memoir's experiments, and its views (tables, conclusions, metrics)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kincal.analysis import identifiability
from kincal.analysis.metrics import error_statistics
from kincal.experiments import outputs, tables, wording
from kincal.model.dataset import Dataset
from kincal.model.error_model import CalibrationModel
from kincal.model.robot import Robot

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
    _table3: object = field(default=None, repr=False)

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
        if self._table3 is None:
            self._table3 = tables.table3(self)
        return self._table3.copy()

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
        return tables.rendered_table3(self.table3(), decimals, groups)

    def estimates(self):
        """Every method's estimate and standard deviation per parameter, with the truth (DataFrame)."""
        return tables.estimates(self)

    def summary(self):
        """Δe statistics [mm] per method: ``{set}_{mean,rms,max}_mm`` against the measured positions,
        ``{set}_truth_…`` against the noise-free ones; last row the ``noise floor``."""
        return tables.summary(self)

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
        """Machine-readable record of the run (JSON-ready; :func:`kincal.experiments.outputs.metrics`)."""
        return outputs.metrics(self)
