"""Typed diagnostics of a calibration result: one common part, one part per method family.

Every identification method returns a
:class:`~kincal.calibration.base.CalibrationResult` whose ``diagnostics`` is a
:class:`Diagnostics`, built by the one finishing path
(``kincal.calibration._common.finish``).  The common part is the same for
every method:

- structural identifiability of the identified set (stacked Jacobian at
  nominal) and identifiability at the estimate, as
  :class:`~kincal.analysis.identifiability.Identifiability`;
- the measurement-noise model the method used (:class:`NoiseDescription`) and
  the residual check against it (:class:`NoiseCheck`);
- innovation and NIS statistics where a filter has them (:class:`InnovationStatistics`);
- the unidentifiable directions and the warnings;
- for ``ekf+pf``, the EKF stage (:class:`EKFStage`).

The method-family part (``Diagnostics.family``) is one of
:class:`KalmanDiagnostics` (``ekf-memoir``, ``ekf``, ``iekf``, ``ukf``),
:class:`LeastSquaresDiagnostics` (``lse``, ``lm``),
:class:`ParticleFilterDiagnostics` (``pf-memoir``; ``ekf+pf`` by default),
:class:`SMCDiagnostics` (``smc``; ``ekf+pf`` with ``particle_method="smc"``) or
:class:`FullPoseDiagnostics` (the own-arm workflow's full-pose solver).

JSON.  :meth:`Diagnostics.as_dict` gives the nested dict
written under ``"diagnostics"`` in ``result.json``: the family part's keys sit
at the top level next to the common ones (``"identifiability"``,
``"nis_mean"``, ``"collapsed"``, ``"n_steps"``...), as before the
diagnostics were typed.  Arrays become lists.  Every part has the same
``as_dict()``: its fields, under the names of ``result.json``
(:class:`UnscentedWeights` keeps ``W0_mean``, ``Wj``, ``lambda``).  Code reads
attributes (``result.diagnostics.family.median_ess``) or the dict
(``result.diagnostics.as_dict()["n_steps"]``); :func:`known_keys` lists every key
a method can report.

Changes from the untyped dicts.  ``result.json`` keeps every key and value of
the registered methods.  In the dict ``"innovation_mean_mm"`` is a
list (it was an array).  The full-pose result gains ``"warnings"`` (empty).
``CalibrationResult`` refuses a plain dict as ``diagnostics``, and the
``noise-mismatch`` check no longer writes ``"noise"`` into the result as a
side effect of :func:`~kincal.calibration.alarms.result_alarms` (the finishing
path records :func:`~kincal.calibration.alarms.noise_check`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar, Union

import numpy as np

from kincal.analysis.identifiability import Identifiability

__all__ = [
    "CredibleInterval",
    "Diagnostics",
    "EKFStage",
    "FilterConvergence",
    "FullPoseConvergence",
    "FullPoseDiagnostics",
    "InnovationStatistics",
    "IteratedConvergence",
    "KalmanDiagnostics",
    "LaplaceStart",
    "LeastSquaresDiagnostics",
    "LikelihoodDescription",
    "LinearSolveConvergence",
    "MethodDiagnostics",
    "NoiseCheck",
    "NoiseDescription",
    "ParticleFilterDiagnostics",
    "SMCDiagnostics",
    "SolverConvergence",
    "UnscentedWeights",
    "known_keys",
]


def _plain(value):
    """JSON-ready copy: typed parts as dicts, arrays and tuples as lists, numpy scalars as Python."""
    if hasattr(value, "as_dict"):
        return value.as_dict()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


class _Record:
    """``as_dict`` from the dataclass fields: ``_KEYS`` renames, ``_OMIT_NONE`` fields are left out when None."""

    _KEYS: ClassVar[dict] = {}
    _OMIT_NONE: ClassVar[tuple] = ()

    def as_dict(self) -> dict:
        """JSON-ready dict, the keys of ``result.json``."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name in self._OMIT_NONE:
                continue
            out[self._KEYS.get(f.name, f.name)] = _plain(value)
        return out

    @classmethod
    def _keys(cls) -> set:
        return {cls._KEYS.get(f.name, f.name) for f in fields(cls)}


# ---------------------------------------------------------------------------
# Common parts
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class NoiseDescription(_Record):
    """The measurement noise a method assumed (written as ``"measurement_noise"``).

    Attributes
    ----------
    source : str
        ``"measurement_std"``, ``"measurement_covariance"``, ``"dataset"``
        (per-point uncertainties of the file) or ``"default"`` (0.01 mm).
    per_point : bool
        One covariance per measured point.
    std_mm : ndarray, shape (3,)
        Per-axis standard deviation [mm] (mean over the points when per point).
    """

    source: str
    per_point: bool
    std_mm: np.ndarray


@dataclass(frozen=True, eq=False)
class NoiseCheck(_Record):
    """Identification residuals at the estimate against the assumed noise (written as ``"noise"``).

    Attributes
    ----------
    assumed_std_mm : float
        RMS of the assumed per-axis σ [mm].
    estimated_std_mm : float
        ``sqrt(RSS / (3M − p))`` of the identification residuals at the estimate [mm].
    ratio : float
        ``estimated_std_mm / assumed_std_mm`` (the ``noise-mismatch`` alarm compares it).
    normalised_residual_per_pose : float
        ``Σ ‖r_k / σ_k‖² / M`` (dimensionless).
    normalised_residual_expected : float
        Its expected value ``3 (3M − p) / 3M`` under the noise model.
    note : str
        How ``estimated_std_mm`` is computed.
    """

    assumed_std_mm: float
    estimated_std_mm: float
    ratio: float
    normalised_residual_per_pose: float
    normalised_residual_expected: float
    note: str = "estimated = sqrt(RSS / (3M - p)) of the identification residuals at the estimate"


@dataclass(frozen=True, eq=False)
class InnovationStatistics(_Record):
    """Innovation and NIS statistics of a sequential filter (keys at the top level of the dict).

    A consistent filter has NIS ~ χ²(m), mean m = 3 for a position measurement.

    Attributes
    ----------
    innovation_rms_mm : float
        RMS norm of the innovations ``z_k − h(x̂⁻_k)`` [mm].
    innovation_mean_mm : ndarray, shape (3,)
        Mean innovation per axis [mm] (a bias shows here).
    nis_mean : float
        Mean normalised innovation squared.
    nis_expected : float
        Its expected value m.
    nis_fraction_in_95 : float
        Fraction of the NIS values inside the central 95 % interval of χ²(m).
    nis_95_bounds : tuple of float
        That interval (lower, upper).
    """

    innovation_rms_mm: float
    innovation_mean_mm: np.ndarray
    nis_mean: float
    nis_expected: float
    nis_fraction_in_95: float
    nis_95_bounds: tuple


# ---------------------------------------------------------------------------
# Kalman filters
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FilterConvergence(_Record):
    """A filter run over the data a fixed number of times (no convergence test).

    Attributes
    ----------
    passes : int
        Passes over the measurements.
    linearisation : str or None
        Where the measurement model is linearised (``"nominal"``, ``"current
        estimate"``); None for the unscented filter (left out of the dict).
    """

    _OMIT_NONE: ClassVar[tuple] = ("linearisation",)

    passes: int
    linearisation: str | None = None


@dataclass(frozen=True, eq=False)
class IteratedConvergence(_Record):
    """Convergence of the iterated EKF (Gauss–Newton updates, then relinearised passes).

    Attributes
    ----------
    passes : int
        Passes made (pass 1 included).
    pass_steps_prior_sigma : tuple of float
        Largest change of the estimate between consecutive passes, in prior σ.
    last_step_posterior_sigma : float or None
        The last such change in posterior σ (None after one pass).
    converged : bool
        The last step fell below ``tol`` (or one pass was asked for).
    update_iterations_mean, update_iterations_max : float, int
        Gauss–Newton iterations per update in pass 1.
    linearisation : str
    """

    passes: int
    pass_steps_prior_sigma: tuple
    last_step_posterior_sigma: float | None
    converged: bool
    update_iterations_mean: float
    update_iterations_max: int
    linearisation: str = "iterated per update, then previous pass's estimate"


@dataclass(frozen=True, eq=False)
class UnscentedWeights(_Record):
    """Sigma-point weights of the unscented filter (written as ``"weights"``).

    Attributes
    ----------
    w0_mean, w0_covariance : float
        Weights of the central point for the mean and the covariance (``W0_mean``, ``W0_covariance``).
    wj : float
        Weight of every other point (``Wj``).
    lam : float
        λ = α² (L + κ) − L (``lambda``).
    """

    _KEYS: ClassVar[dict] = {"w0_mean": "W0_mean", "w0_covariance": "W0_covariance", "wj": "Wj", "lam": "lambda"}

    w0_mean: float
    w0_covariance: float
    wj: float
    lam: float


@dataclass(frozen=True, eq=False)
class KalmanDiagnostics(_Record):
    """Family part of the Kalman filters (``ekf-memoir``, ``ekf``, ``iekf``, ``ukf``).

    Attributes
    ----------
    convergence : FilterConvergence or IteratedConvergence
    weights : UnscentedWeights or None
        ``ukf`` only.
    """

    _OMIT_NONE: ClassVar[tuple] = ("weights",)

    convergence: FilterConvergence | IteratedConvergence
    weights: UnscentedWeights | None = None


# ---------------------------------------------------------------------------
# Least squares
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LinearSolveConvergence(_Record):
    """The one-shot linear solve of ``lse``.

    Attributes
    ----------
    iterations : int
    linearisation : str
    converged : bool
    """

    iterations: int = 1
    linearisation: str = "nominal"
    converged: bool = True


@dataclass(frozen=True, eq=False)
class SolverConvergence(_Record):
    """What :func:`scipy.optimize.least_squares` reported (``lm``).

    Attributes
    ----------
    converged : bool
        ``success``.
    status : int
        Termination status (0: evaluation limit; 1–4: a tolerance met).
    message : str
    nfev : int
        Residual evaluations.
    njev : int or None
        Jacobian evaluations.
    iterations : int
        Jacobian evaluations recorded in ``history["estimate"]``.
    cost : float
        Half the sum of squared whitened residuals at the solution (dimensionless).
    optimality : float
        First-order optimality (infinity norm of the gradient).
    """

    converged: bool
    status: int
    message: str
    nfev: int
    njev: int | None
    iterations: int
    cost: float
    optimality: float


@dataclass(frozen=True, eq=False)
class LeastSquaresDiagnostics(_Record):
    """Family part of the least-squares methods (``lse``, ``lm``).

    Attributes
    ----------
    convergence : LinearSolveConvergence or SolverConvergence
    residual_rms_mm : float
        RMS norm of the identification residuals at the estimate [mm]
        (``lse``: of the linearised model).
    variance_factor : float
        σ² factor of the covariance (``RSS / (3M − rank)`` with ``sigma="estimate"``, else 1).
    search_dimension : int or None
        ``lm``: dimension of the searched subspace (left out for ``lse``).
    """

    _OMIT_NONE: ClassVar[tuple] = ("search_dimension",)

    convergence: LinearSolveConvergence | SolverConvergence
    residual_rms_mm: float
    variance_factor: float
    search_dimension: int | None = None


# ---------------------------------------------------------------------------
# Particle methods
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CredibleInterval(_Record):
    """Per-parameter equal-tailed credible intervals of a weighted cloud.

    Attributes
    ----------
    level : float
        Probability content, e.g. 0.95.
    lower, median, upper : ndarray, shape (p,)
        Quantiles in parameter order [mm, rad]; unidentified entries 0.
    """

    level: float
    lower: np.ndarray
    median: np.ndarray
    upper: np.ndarray


@dataclass(frozen=True, eq=False)
class LikelihoodDescription(_Record):
    """The noise model of the particle likelihood.

    Attributes
    ----------
    kind : {"gaussian", "student-t", "outliers"}
    cov_mm2 : ndarray, shape (3, 3)
        Covariance (Student-t: scale matrix) [mm²]; the identity for per-point
        noise (residuals whitened point by point).
    dof : float or None
        Student-t degrees of freedom.
    outlier_fraction, outlier_scale : float or None
        Outlier model: mixing fraction and σ multiplier.
    """

    _OMIT_NONE: ClassVar[tuple] = ("dof", "outlier_fraction", "outlier_scale")

    kind: str
    cov_mm2: np.ndarray
    dof: float | None = None
    outlier_fraction: float | None = None
    outlier_scale: float | None = None


@dataclass(frozen=True, eq=False)
class ParticleFilterDiagnostics(_Record):
    """Family part of the memoir's particle filter (``pf-memoir``).

    Attributes
    ----------
    collapsed : bool
        The cloud collapsed at some step.
    n_collapsed_steps : int
    first_collapse_step : int or None
    collapse_threshold : int
        Distinct-particle count at or below which a step counts as collapsed.
    min_distinct, final_distinct : int
        Distinct particles: fewest over the steps, and at the end.
    median_ess : float
        Median effective sample size over the steps (particles).
    log_evidence : float
        Estimate of ``log p(y_1:M)``.
    likelihood : LikelihoodDescription
    credible_interval : CredibleInterval
    final_ess : float
        ESS of the final weighted cloud (particles).
    n_particles : int
    """

    collapsed: bool
    n_collapsed_steps: int
    first_collapse_step: int | None
    collapse_threshold: int
    min_distinct: int
    final_distinct: int
    median_ess: float
    log_evidence: float
    likelihood: LikelihoodDescription
    credible_interval: CredibleInterval | None = None
    final_ess: float | None = None
    n_particles: int | None = None


@dataclass(frozen=True, eq=False)
class LaplaceStart(_Record):
    """The Gauss–Newton search for the posterior mode behind SMC's Laplace start.

    Attributes
    ----------
    iterations : int
    converged : bool
    log_posterior : float
        Unnormalised log posterior at the mode.
    """

    iterations: int
    converged: bool
    log_posterior: float


@dataclass(frozen=True, eq=False)
class SMCDiagnostics(_Record):
    """Family part of the tempered SMC sampler (``smc``).

    Attributes
    ----------
    n_steps : int
        Tempering steps.
    reached_one : bool
        The temperature reached λ = 1 (else the cloud does not sample the posterior).
    final_temperature : float
    log_evidence : float
    mean_acceptance, mean_acceptance_independent : float or None
        Mean Metropolis acceptance rates (all moves; independent moves); None without moves.
    n_likelihood_evaluations : int
        Full-likelihood evaluations (particles × passes).
    likelihood : LikelihoodDescription
    start : {"laplace", "reference"}
    laplace : LaplaceStart or None
        The mode search when ``start="laplace"``.
    credible_interval : CredibleInterval
    final_ess : float
    n_particles : int
    """

    n_steps: int
    reached_one: bool
    final_temperature: float
    log_evidence: float
    mean_acceptance: float | None
    mean_acceptance_independent: float | None
    n_likelihood_evaluations: int
    likelihood: LikelihoodDescription
    start: str
    laplace: LaplaceStart | None
    credible_interval: CredibleInterval | None = None
    final_ess: float | None = None
    n_particles: int | None = None


# ---------------------------------------------------------------------------
# Full pose (own-arm workflow)
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FullPoseConvergence(_Record):
    """Levenberg–Marquardt rounds of the full-pose solver (variance components refitted each round).

    Attributes
    ----------
    converged : bool
    nfev : int
        Residual evaluations over all rounds.
    rounds : int
    message : str or None
        The last solver message.
    """

    converged: bool
    nfev: int
    rounds: int
    message: str | None


@dataclass(frozen=True, eq=False)
class FullPoseDiagnostics(_Record):
    """Family part of the full-pose solver (:func:`kincal.calibration.full_pose.identify_full_pose`).

    Attributes
    ----------
    convergence : FullPoseConvergence
    residual_rms_mm : float
        RMS position residual at the estimate [mm].
    orientation_residual_rms_deg : float or None
        RMS orientation residual [deg] (None for positions only).
    full_pose : bool
        Orientations were used.
    deficiency_policy : str
        What happens to the parameters not selected.
    """

    convergence: FullPoseConvergence
    residual_rms_mm: float
    orientation_residual_rms_deg: float | None
    full_pose: bool
    deficiency_policy: str


#: The method-family parts.
MethodDiagnostics = Union[KalmanDiagnostics, LeastSquaresDiagnostics, ParticleFilterDiagnostics, SMCDiagnostics,
                          FullPoseDiagnostics]

_FAMILIES = (KalmanDiagnostics, LeastSquaresDiagnostics, ParticleFilterDiagnostics, SMCDiagnostics,
             FullPoseDiagnostics)


# ---------------------------------------------------------------------------
# The whole
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class EKFStage(_Record):
    """The EKF run first by ``ekf+pf`` (written as ``"ekf"``).

    Attributes
    ----------
    method : str
        Registered Kalman method.
    estimate : ndarray, shape (p,)
        Its estimate [mm, rad].
    std : ndarray, shape (p,) or None
        Its standard deviations [mm, rad].
    diagnostics : Diagnostics
        Its diagnostics.
    """

    method: str
    estimate: np.ndarray
    std: np.ndarray | None
    diagnostics: Diagnostics


@dataclass(frozen=True, eq=False)
class Diagnostics:
    """Diagnostics of one calibration result: the common part and the method-family part.

    Attributes
    ----------
    family : MethodDiagnostics or None
        The method-family part (module docstring); None for a hand-made result.
    identifiability : ~kincal.analysis.identifiability.Identifiability or None
        Structural: column-scaled stacked Jacobian of the identified set at nominal.
    identifiability_at_estimate : ~kincal.analysis.identifiability.Identifiability or None
        The same at the estimate (the ``ill-conditioned`` alarm compares the two).
    at_estimate_note : str or None
        Set for a method that linearises at nominal (``ekf-memoir``, ``lse``):
        the identifiability at the estimate is then only the conditioning the
        estimate sits in (written as ``"note"`` inside ``"identifiability_at_estimate"``).
    innovation : InnovationStatistics or None
        Sequential Kalman filters only.
    measurement_noise : NoiseDescription or None
    noise : NoiseCheck or None
        Residual σ at the estimate against the assumed σ.
    unidentified_directions : tuple of str
        Null directions of the structural Jacobian, e.g. ``("d2 - d3",)``;
        empty for a full-rank identified set (then left out of the dict).
    warnings : tuple of str
        Method warnings (cloud collapse, tempering stopped) and the
        unidentifiable directions with what the method does with them.
    ekf : EKFStage or None
        ``ekf+pf`` only.
    """

    family: MethodDiagnostics | None = None
    identifiability: Identifiability | None = None
    identifiability_at_estimate: Identifiability | None = None
    at_estimate_note: str | None = None
    innovation: InnovationStatistics | None = None
    measurement_noise: NoiseDescription | None = None
    noise: NoiseCheck | None = None
    unidentified_directions: tuple = ()
    warnings: tuple = ()
    ekf: EKFStage | None = None

    @property
    def convergence(self):
        """The family part's convergence record, or None (particle methods have none)."""
        return getattr(self.family, "convergence", None)

    def as_dict(self) -> dict:
        """The nested JSON-ready dict of ``result.json`` (family keys at the top level)."""
        out = {} if self.family is None else self.family.as_dict()
        if self.identifiability is not None:
            out["identifiability"] = self.identifiability.as_dict()
        if self.identifiability_at_estimate is not None:
            at = self.identifiability_at_estimate.as_dict()
            if self.at_estimate_note is not None:
                at["note"] = self.at_estimate_note
            out["identifiability_at_estimate"] = at
        if self.innovation is not None:
            out.update(self.innovation.as_dict())
        if self.measurement_noise is not None:
            out["measurement_noise"] = self.measurement_noise.as_dict()
        if self.noise is not None:
            out["noise"] = self.noise.as_dict()
        if self.unidentified_directions:
            out["unidentified_directions"] = list(self.unidentified_directions)
        out["warnings"] = list(self.warnings)
        if self.ekf is not None:
            out["ekf"] = self.ekf.as_dict()
        return out


_COMMON_KEYS = frozenset({"identifiability", "identifiability_at_estimate", "measurement_noise", "noise",
                          "unidentified_directions", "warnings", "ekf"} | InnovationStatistics._keys())


def known_keys() -> frozenset:
    """Every top-level key a :meth:`Diagnostics.as_dict` can have (any method)."""
    keys = set(_COMMON_KEYS)
    for family in _FAMILIES:
        keys |= family._keys()
    return frozenset(keys)
