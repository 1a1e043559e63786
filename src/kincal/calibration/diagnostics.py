"""Typed diagnostics of a calibration result: one common part, one part per method family.

Every :class:`~kincal.calibration.base.CalibrationResult` has a :class:`Diagnostics`, built by the one
finishing path (:func:`kincal.calibration.finish.finish_result`): the common parts (identifiability, noise
model and residual check, a filter's innovations, warnings, ``ekf+pf``'s EKF stage) and the family part
``Diagnostics.family`` (:data:`MethodDiagnostics`).  :meth:`Diagnostics.as_dict` is the dict under
``"diagnostics"`` in ``result.json``: the family part's keys at the top level beside the common ones, arrays
as lists; every part's ``as_dict()`` gives its fields under the names of ``result.json``.
:func:`known_keys` lists every key a method can report.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar, Union, get_args

import numpy as np

from kincal.analysis.identifiability import Identifiability
from kincal.io.json import to_jsonable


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
            out[self._KEYS.get(f.name, f.name)] = (value.as_dict() if hasattr(value, "as_dict")
                                                   else to_jsonable(value, nonfinite="keep"))
        return out

    @classmethod
    def _keys(cls) -> set:
        return {cls._KEYS.get(f.name, f.name) for f in fields(cls)}


# --------------------------------------------------------------------------- common parts


@dataclass(frozen=True, eq=False)
class NoiseDescription(_Record):
    """The measurement noise a method assumed (``"measurement_noise"``).

    Attributes
    ----------
    source : str
        ``"measurement_std"``, ``"measurement_covariance"``, ``"dataset"`` or ``"default"`` (0.01 mm).
    per_point : bool
        One covariance per measured point.
    std_mm : ndarray, shape (3,)
        Per-axis σ [mm] (mean over the points when per point).
    """

    source: str
    per_point: bool
    std_mm: np.ndarray


@dataclass(frozen=True, eq=False)
class NoiseCheck(_Record):
    """Identification residuals at the estimate against the assumed noise (``"noise"``).

    Attributes
    ----------
    assumed_std_mm : float
        RMS of the assumed per-axis σ [mm].
    estimated_std_mm : float
        ``sqrt(RSS / (3M − p))`` of the residuals at the estimate [mm].
    ratio : float
        ``estimated_std_mm / assumed_std_mm`` (the ``noise-mismatch`` alarm compares it).
    normalised_residual_per_pose, normalised_residual_expected : float
        ``Σ ‖r_k / σ_k‖² / M`` and its expected value ``3 (3M − p) / 3M``.
    note : str
    """

    assumed_std_mm: float
    estimated_std_mm: float
    ratio: float
    normalised_residual_per_pose: float
    normalised_residual_expected: float
    note: str = "estimated = sqrt(RSS / (3M - p)) of the identification residuals at the estimate"


@dataclass(frozen=True, eq=False)
class InnovationStatistics(_Record):
    """Innovations of a sequential filter (keys at the top level); a consistent one has NIS ~ χ²(3).

    Attributes
    ----------
    innovation_rms_mm : float
        RMS norm of the innovations ``z_k − h(x̂⁻_k)`` [mm].
    innovation_mean_mm : ndarray, shape (3,)
        Mean innovation per axis [mm] (a bias shows here).
    nis_mean, nis_expected, nis_fraction_in_95, nis_95_bounds
        Mean NIS, m, and the fraction inside the central 95 % interval (lower, upper) of χ²(m).
    """

    innovation_rms_mm: float
    innovation_mean_mm: np.ndarray
    nis_mean: float
    nis_expected: float
    nis_fraction_in_95: float
    nis_95_bounds: tuple


# --------------------------------------------------------------------------- Kalman filters


@dataclass(frozen=True, eq=False)
class FilterConvergence(_Record):
    """A filter run a fixed number of ``passes`` over the data; ``linearisation`` None for the UKF (left out)."""

    _OMIT_NONE: ClassVar[tuple] = ("linearisation",)

    passes: int
    linearisation: str | None = None


@dataclass(frozen=True, eq=False)
class IteratedConvergence(_Record):
    """Convergence of the iterated EKF.

    Attributes
    ----------
    passes, converged : int, bool
    pass_steps_prior_sigma : tuple of float
        Largest change of the estimate between consecutive passes, in prior σ.
    last_step_posterior_sigma : float or None
        The last such change in posterior σ (None after one pass).
    update_iterations_mean, update_iterations_max : float, int
        Gauss–Newton iterations per update in pass 1.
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
    """Sigma-point weights of the UKF (``"weights"``: ``W0_mean``, ``W0_covariance``, ``Wj``, ``lambda``)."""

    _KEYS: ClassVar[dict] = {"w0_mean": "W0_mean", "w0_covariance": "W0_covariance", "wj": "Wj", "lam": "lambda"}

    w0_mean: float
    w0_covariance: float
    wj: float
    lam: float


@dataclass(frozen=True, eq=False)
class KalmanDiagnostics(_Record):
    """Family part of the Kalman filters: ``convergence`` and, for ``ukf``, ``weights``."""

    _OMIT_NONE: ClassVar[tuple] = ("weights",)

    convergence: FilterConvergence | IteratedConvergence
    weights: UnscentedWeights | None = None


# --------------------------------------------------------------------------- least squares


@dataclass(frozen=True, eq=False)
class LinearSolveConvergence(_Record):
    """The one-shot linear solve of ``lse``."""

    iterations: int = 1
    linearisation: str = "nominal"
    converged: bool = True


@dataclass(frozen=True, eq=False)
class SolverConvergence(_Record):
    """What :func:`scipy.optimize.least_squares` reported (``lm``).

    ``converged`` (``success``), ``status`` (0: evaluation limit; 1–4: a tolerance met), ``message``,
    ``nfev`` and ``njev`` evaluations, ``iterations`` (Jacobians recorded in ``history["estimate"]``), ``cost``
    (half the sum of squared whitened residuals) and ``optimality`` (infinity norm of the gradient).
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
    """Family part of ``lse`` and ``lm``.

    Attributes
    ----------
    convergence : LinearSolveConvergence or SolverConvergence
    residual_rms_mm : float
        RMS norm of the residuals at the estimate [mm] (``lse``: of the linearised model).
    variance_factor : float
        σ² factor of the covariance (``RSS / (3M − rank)`` with ``sigma="estimate"``, else 1).
    search_dimension : int or None
        ``lm``: dimension of the searched subspace.
    """

    _OMIT_NONE: ClassVar[tuple] = ("search_dimension",)

    convergence: LinearSolveConvergence | SolverConvergence
    residual_rms_mm: float
    variance_factor: float
    search_dimension: int | None = None


# --------------------------------------------------------------------------- particle methods


@dataclass(frozen=True, eq=False)
class CredibleInterval(_Record):
    """Equal-tailed credible intervals at ``level``: ``lower``, ``median``, ``upper`` (p,) [mm, rad], unidentified 0."""

    level: float
    lower: np.ndarray
    median: np.ndarray
    upper: np.ndarray


@dataclass(frozen=True, eq=False)
class LikelihoodDescription(_Record):
    """The particle likelihood's noise model.

    Attributes
    ----------
    kind : {"gaussian", "student-t", "outliers"}
    cov_mm2 : ndarray, shape (3, 3)
        Covariance (Student t: scale matrix) [mm²]; the identity for per-point noise (residuals whitened).
    dof, outlier_fraction, outlier_scale : float or None
        Student-t degrees of freedom; outlier mixing fraction and σ multiplier.
    """

    _OMIT_NONE: ClassVar[tuple] = ("dof", "outlier_fraction", "outlier_scale")

    kind: str
    cov_mm2: np.ndarray
    dof: float | None = None
    outlier_fraction: float | None = None
    outlier_scale: float | None = None


@dataclass(frozen=True, eq=False)
class ParticleFilterDiagnostics(_Record):
    """Family part of ``pf-memoir``.

    Attributes
    ----------
    collapsed, n_collapsed_steps, first_collapse_step : bool, int, int or None
        Whether, at how many steps and first where the cloud collapsed: at most
        ``collapse_threshold`` distinct particles survived.
    min_distinct, final_distinct : int
        Distinct particles: fewest over the steps, and at the end.
    median_ess, log_evidence : float
        Median effective sample size over the steps; estimate of ``log p(y_1:M)``.
    likelihood, credible_interval, final_ess, n_particles
        The noise model, and the summary of the final weighted cloud of N particles.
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
    """The Gauss–Newton search for SMC's Laplace start: iterations, convergence, log posterior at the mode."""

    iterations: int
    converged: bool
    log_posterior: float


@dataclass(frozen=True, eq=False)
class SMCDiagnostics(_Record):
    """Family part of ``smc``.

    Attributes
    ----------
    n_steps, reached_one, final_temperature : int, bool, float
        Tempering steps, and whether λ reached 1 (else the cloud does not sample the posterior).
    log_evidence : float
    mean_acceptance, mean_acceptance_independent : float or None
        Mean Metropolis acceptance (all moves; independent moves); None without moves.
    n_likelihood_evaluations : int
        Full-likelihood evaluations (particles × passes).
    likelihood, start, laplace
        The noise model, ``"laplace"`` or ``"reference"``, and the Laplace search (or None).
    credible_interval, final_ess, n_particles
        The summary of the final cloud of N particles.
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


# --------------------------------------------------------------------------- full pose


@dataclass(frozen=True, eq=False)
class FullPoseConvergence(_Record):
    """Levenberg–Marquardt rounds of the full-pose solver: ``nfev`` over all ``rounds``, the last ``message``."""

    converged: bool
    nfev: int
    rounds: int
    message: str | None


@dataclass(frozen=True, eq=False)
class FullPoseDiagnostics(_Record):
    """Family part of the full-pose solver (:mod:`kincal.calibration.full_pose`).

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


#: The method-family parts: Kalman filters (``ekf-memoir``, ``ekf``, ``iekf``, ``ukf``), ``lse`` and ``lm``,
#: ``pf-memoir``, ``smc``, full pose.
MethodDiagnostics = Union[KalmanDiagnostics, LeastSquaresDiagnostics, ParticleFilterDiagnostics, SMCDiagnostics,
                          FullPoseDiagnostics]


# --------------------------------------------------------------------------- the whole


@dataclass(frozen=True, eq=False)
class EKFStage(_Record):
    """The EKF run first by ``ekf+pf`` (``"ekf"``): ``method``, ``estimate`` and ``std`` (p,) [mm, rad], ``diagnostics``."""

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
        None for a hand-made result.
    identifiability : ~kincal.analysis.identifiability.Identifiability or None
        Structural: column-scaled stacked Jacobian of the identified set at nominal.
    identifiability_at_estimate : ~kincal.analysis.identifiability.Identifiability or None
        The same at the estimate (the ``ill-conditioned`` alarm compares the two).
    at_estimate_note : str or None
        For a method that linearises at nominal (``ekf-memoir``, ``lse``): the
        identifiability at the estimate is then only the conditioning it sits in.
    innovation : InnovationStatistics or None
    measurement_noise : NoiseDescription or None
    noise : NoiseCheck or None
    unidentified_directions : tuple of str
        Null directions of the structural Jacobian, e.g. ``("d2 - d3",)`` (left out of the dict when empty).
    warnings : tuple of str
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
            out["identifiability_at_estimate"] = self.identifiability_at_estimate.as_dict()
            if self.at_estimate_note is not None:
                out["identifiability_at_estimate"]["note"] = self.at_estimate_note
        if self.innovation is not None:
            out.update(self.innovation.as_dict())
        for name in ("measurement_noise", "noise"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name).as_dict()
        if self.unidentified_directions:
            out["unidentified_directions"] = list(self.unidentified_directions)
        out["warnings"] = list(self.warnings)
        if self.ekf is not None:
            out["ekf"] = self.ekf.as_dict()
        return out


def known_keys() -> frozenset:
    """Every top-level key a :meth:`Diagnostics.as_dict` can have (any method)."""
    keys = {"identifiability", "identifiability_at_estimate", "measurement_noise", "noise",
            "unidentified_directions", "warnings", "ekf"} | InnovationStatistics._keys()
    for family in get_args(MethodDiagnostics):
        keys |= family._keys()
    return frozenset(keys)
