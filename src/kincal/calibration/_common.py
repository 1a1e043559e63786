"""Helpers shared by the identification methods: option checking, per-pose
evaluation, histories and diagnostics.  Private to :mod:`kincal.calibration`."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaincinv

from kincal.analysis import identifiability
from kincal.calibration import diagnostics as D
from kincal.calibration.alarms import noise_check, result_alarms
from kincal.calibration.base import CalibrationResult, Problem
from kincal.kalman.linear import check_covariance
from kincal.model.kinematics import compiled_kernel, use_kernel
from kincal.model.kinematics import point_in_world, positions_and_jacobian, propagate_frames

DEFAULT_MEASUREMENT_STD = 0.01  # mm, the memoir's R = 1e-4 I3


def per_parameter(problem: Problem, value, name: str, *, length=None, angle=None, allow_zero=False) -> np.ndarray:
    """Per-parameter values for the identified entries, shape (p_identified,).

    ``value`` may be None (use ``length`` for mm and ``angle`` for rad
    parameters), a scalar, an array of length p or p_identified, or a dict
    ``{"mm": .., "rad": .., name: ..}`` (unit keys replace ``length``/``angle``,
    name keys set one parameter; missing ones fall back to ``length``/``angle``).
    """
    model = problem.model
    units = np.array(model.units)
    if isinstance(value, dict):
        length = float(value["mm"]) if "mm" in value else length
        angle = float(value["rad"]) if "rad" in value else angle
    default = np.where(units == "mm", np.nan if length is None else length, np.nan if angle is None else angle)
    if value is None:
        full = default.astype(float)
    elif isinstance(value, dict):
        full = default.astype(float)
        for key, v in value.items():
            if key in ("mm", "rad"):
                continue
            full[model.index(str(key))] = float(v)
    else:
        array = np.asarray(value, dtype=float)
        if array.ndim == 0:
            full = np.full(model.n_params, float(array))
        elif array.shape == (model.n_params,):
            full = array.copy()
        elif array.shape == (int(problem.mask.sum()),):
            full = np.full(model.n_params, np.nan)
            full[problem.mask] = array
        else:
            raise ValueError(
                f"{name} must be a scalar, a dict by parameter name or an array of length "
                f"{model.n_params} (or {int(problem.mask.sum())} identified), got shape {array.shape}"
            )
    out = full[problem.mask]
    bad = ~np.isfinite(out) | (out < 0) | ((out == 0) & (not allow_zero))
    if bad.any():
        names = [n for n, m in zip(model.names, problem.mask) if m]
        which = names[int(np.argmax(bad))]
        raise ValueError(f"{name} for {which} must be {'non-negative' if allow_zero else 'positive'} and finite, got {out[bad][0]}")
    return out


@dataclass(frozen=True, eq=False)
class MeasurementNoise:
    """The measurement noise of every method: one covariance for all poses, or one per pose.

    Attributes
    ----------
    covariance : ndarray, shape (3, 3) or (M, 3, 3)
        R [mm²], shared or per measured point.
    per_point : bool
        True when ``covariance`` has one matrix per pose.
    source : str
        Where it came from: ``"measurement_std"``, ``"measurement_covariance"``,
        ``"dataset"`` (per-point uncertainties of the file) or ``"default"``.
    """

    covariance: np.ndarray
    per_point: bool
    source: str

    def at(self, k: int) -> np.ndarray:
        """R of measurement k, shape (3, 3) [mm²]."""
        return self.covariance[k] if self.per_point else self.covariance

    @property
    def cholesky(self) -> np.ndarray:
        """Lower Cholesky factor(s), shape (3, 3) or (M, 3, 3)."""
        return np.linalg.cholesky(self.covariance)

    @property
    def std(self) -> np.ndarray:
        """Per-axis standard deviations, shape (3,) or (M, 3) [mm]."""
        return np.sqrt(np.diagonal(self.covariance, axis1=-2, axis2=-1))

    def describe(self) -> dict:
        """JSON-ready summary (per-point noise summarised by its mean σ)."""
        std = self.std
        return {"source": self.source, "per_point": self.per_point,
                "std_mm": (std.mean(axis=0) if self.per_point else std).tolist()}


def measurement_noise(problem: Problem, measurement_std=None, measurement_covariance=None, *,
                      method: str = "") -> MeasurementNoise:
    """The one measurement-noise option of every method, checked.

    Parameters
    ----------
    problem : Problem
    measurement_std : float, array (3,), (M,) or (M, 3), optional
        Standard deviation of the measured positions [mm]: one for every
        axis, one per axis (tracker frame), or one per point (and axis).
    measurement_covariance : array (3, 3) or (M, 3, 3), optional
        Full R [mm²] (overrides ``measurement_std``).

    With neither, the dataset's per-point uncertainties are used when it has
    them (``problem.position_std``), else ``DEFAULT_MEASUREMENT_STD`` (the
    memoir's R = 1e-4 I3).

    Raises
    ------
    ValueError
        Naming the option: non-numbers, wrong shape, non-positive or non-finite values.
    """
    label = f"{method}: " if method else ""
    M = problem.model.n_poses
    if measurement_covariance is not None:
        try:
            cov = np.asarray(measurement_covariance, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{label}measurement_covariance must be a 3x3 matrix [mm²], got {measurement_covariance!r}") from None
        if cov.shape == (3, 3):
            return MeasurementNoise(check_covariance(cov, 3, "measurement_covariance (R)"), False, "measurement_covariance")
        if cov.shape == (M, 3, 3):
            cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
            try:
                np.linalg.cholesky(cov)
            except np.linalg.LinAlgError:
                raise ValueError(f"{label}measurement_covariance must be positive definite at every point") from None
            return MeasurementNoise(cov, True, "measurement_covariance")
        raise ValueError(f"{label}measurement_covariance must have shape (3, 3) or ({M}, 3, 3), got {cov.shape}")
    source = "measurement_std"
    if measurement_std is None:
        if problem.position_std is not None:
            measurement_std, source = problem.position_std, "dataset"
        else:
            measurement_std, source = DEFAULT_MEASUREMENT_STD, "default"
    try:
        std = np.asarray(measurement_std, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{label}measurement_std must be a number [mm] (or 3 per axis, or one per point), "
                         f"got {measurement_std!r}") from None
    if std.ndim == 0 or std.shape == (3,):
        shared = True
    elif std.shape in ((M,), (M, 3)):
        shared = False
        std = std[:, None] * np.ones(3) if std.ndim == 1 else std
    else:
        raise ValueError(f"{label}measurement_std must be a scalar, 3 values (x, y, z), {M} values (one per point) "
                         f"or ({M}, 3), got shape {std.shape}")
    if not np.all(np.isfinite(std) & (std > 0)):
        bad = std[~(np.isfinite(std) & (std > 0))].ravel()[0]
        raise ValueError(f"{label}measurement_std must be positive and finite [mm], got {bad}")
    variance = np.broadcast_to(std**2, (3,) if shared else (M, 3))
    cov = np.zeros(variance.shape + (3,))
    idx = np.arange(3)
    cov[..., idx, idx] = variance
    return MeasurementNoise(cov, not shared, source)


def initial_state(problem: Problem, x0, name: str = "start", default=None) -> np.ndarray:
    """Identified entries of a parameter vector (``start``, ``prior_mean``), shape (n,) [mm, rad].

    ``x0`` may be None (``default``, else zeros = nominal), an array of length
    p or n, or a dict ``{name: value}`` (the others 0).
    """
    if x0 is None:
        if default is not None:
            return np.asarray(default, dtype=float)
        return np.zeros(int(problem.mask.sum()))
    if isinstance(x0, dict):
        full = np.zeros(problem.model.n_params)
        for key, v in x0.items():
            full[problem.model.index(str(key))] = float(v)
        x0 = full
    x0 = np.asarray(x0, dtype=float)
    if x0.ndim == 0:
        x0 = np.full(int(problem.mask.sum()), float(x0))
    if x0.shape == (problem.model.n_params,):
        x0 = x0[problem.mask]
    if x0.shape != (int(problem.mask.sum()),) or not np.all(np.isfinite(x0)):
        raise ValueError(f"{name} must be finite with {problem.model.n_params} (or {int(problem.mask.sum())} identified) entries")
    return x0


def covariance_option(problem: Problem, std, covariance, name: str, *, default=None, semidefinite=False,
                      default_matrix=None) -> np.ndarray:
    """A covariance of the identified entries from a σ option or a covariance option, shape (n, n).

    Parameters
    ----------
    problem : Problem
    std : float, dict or array, optional
        σ per parameter (``prior_std``, ``process_std``; see :func:`per_parameter`).
    covariance : float, array (p,) / (n,) or matrix (p, p) / (n, n), optional
        Variance times I, variances, or a full matrix (``{name}_covariance``).
    name : str
        ``"prior"`` or ``"process"``: the option names in messages.
    default : dict {"mm", "rad"} or float, optional
        σ when neither is given.
    semidefinite : bool
        Accept zero variances (process noise).
    default_matrix : ndarray (n, n), optional
        Used as is when neither option is given (a reference distribution).
    """
    n = int(problem.mask.sum())
    label = f"{name}_covariance"
    if covariance is not None:
        c = np.asarray(covariance, dtype=float)
        if c.ndim == 0:
            c = float(c) * np.eye(n)
        elif c.ndim == 1:
            c = np.diag(_restrict(problem, c, label))
        elif c.shape == (problem.model.n_params,) * 2 and n != problem.model.n_params:
            c = c[np.ix_(problem.mask, problem.mask)]
        P = check_covariance(c, n, label, semidefinite=semidefinite)
        return 0.5 * (P + P.T)
    if std is None and default_matrix is not None:
        return default_matrix
    if default is not None:
        length, angle = (default["mm"], default["rad"]) if isinstance(default, dict) else (default, default)
    else:
        length, angle = (0.0, 0.0) if semidefinite else (None, None)
    sigma = per_parameter(problem, std, f"{name}_std", length=length, angle=angle, allow_zero=semidefinite)
    return np.diag(sigma**2)


def _restrict(problem: Problem, v: np.ndarray, name: str) -> np.ndarray:
    p, mask = problem.model.n_params, problem.mask
    if v.shape == (p,):
        return v[mask]
    if v.shape != (int(mask.sum()),):
        raise ValueError(f"{name} must have {p} entries (all parameters) or {int(mask.sum())} (identified), got {v.shape}")
    return v


class PoseEvaluator:
    """Per-pose predicted positions and Jacobian columns of the identified entries.

    Sequential filters evaluate one pose at a time at a moving point; building a
    :class:`~kincal.model.error_model.CalibrationModel` per pose would dominate their cost, so
    for the DH-only model this calls the batched kinematics directly on one pose
    (the same code path, a batch of one).  Other groups use cached per-pose models.
    """

    def __init__(self, problem: Problem):
        self.problem = problem
        self.model = problem.model
        self.mask = problem.mask
        from kincal.model.error_model import CalibrationModel

        self._dh_only = isinstance(self.model, CalibrationModel) and self.model.groups == ("dh",)
        self._models: dict[int, object] = {}
        self._tool = self.model.robot.tool_point if self._dh_only else None
        self._q_rows = list(self.model.joints)
        self._all = bool(np.all(self.mask))
        # The compiled kernel, when in use and covering the chain, decided here once (one calibration):
        # one compiled call per linearisation (kincal.model._kinematics_numba.PoseLinearisation) and per batch.
        self._kernel = compiled_kernel(self.model.robot) if self._dh_only else None
        self._compiled_linearisation = (None if self._kernel is None
                                        else self._kernel.PoseLinearisation(self.model.robot, np.flatnonzero(self.mask)))
        self._x_shape = (int(np.count_nonzero(self.mask)),)

    def kernel(self):
        """Context of the filter's updates: one kernel for the whole calibration, decided here once.

        The compiled kernel (the default) where it covers this problem's
        kinematics (the DH-only model of a chain without a Hayati joint); else
        the numpy reference throughout, Kalman updates included, so that the
        filter runs one kernel, not a mix.
        """
        return contextlib.nullcontext() if self._kernel is not None else use_kernel("numpy")

    def _pose_joints(self, k: int) -> np.ndarray:
        """Joints of pose k as a batch of one, shape (1, n)."""
        return self.model.joints[k : k + 1]

    def _pose_model(self, k):
        if k not in self._models:
            self._models[k] = self.model.for_joints(self._pose_joints(k))
        return self._models[k]

    def linearise(self, k: int, x_identified):
        """Position (3,) [mm] and Jacobian (3, p_identified) at pose k."""
        if self._compiled_linearisation is not None:
            x = np.asarray(x_identified, dtype=float)
            if x.shape == self._x_shape:  # else the numpy path below raises
                return self._compiled_linearisation(self._q_rows[k], x)
        if self._all:
            x = np.asarray(x_identified, dtype=float)
        else:
            x = self.problem.expand(x_identified)
        if self._dh_only:
            p, J = positions_and_jacobian(self.model.robot, self._pose_joints(k), x)
        else:
            p, J = self._pose_model(k).linearise(x)
        return p[0], J[0][:, self.mask]

    def positions(self, k: int, X_identified) -> np.ndarray:
        """Positions (B, 3) [mm] at pose k for a batch (B, p_identified): one kinematic call."""
        X = np.asarray(X_identified, dtype=float) if self._all else self.problem.expand(X_identified)
        if self._kernel is not None and X.ndim == 2:  # the UKF's sigma points in one compiled call
            return self._kernel.positions(self.model.robot, self._q_rows[k][None, :], X, self._tool)[:, 0, :]
        if self._dh_only:
            p = point_in_world(propagate_frames(self.model.robot, self._pose_joints(k), X), self._tool)
        else:
            p = self._pose_model(k).positions(X)
        return p[..., 0, :]


def new_history(problem: Problem, n: int) -> dict:
    p = problem.model.n_params
    return {
        "estimate": np.zeros((n, p)),
        "variance": np.zeros((n, p)),
        "innovation": np.zeros((n, 3)),
        "nis": np.zeros(n),
    }


def innovation_diagnostics(innovation: np.ndarray, nis: np.ndarray, m: int = 3) -> D.InnovationStatistics:
    """Innovation (K, 3) [mm] and NIS (K,) statistics; a consistent filter has NIS ~ χ²(m), mean m."""
    # The 2.5 % and 97.5 % quantiles of χ²(m): scipy.stats.chi2.ppf's own formula, without its
    # argument handling (a tenth of a millisecond per call, more than the statistics themselves).
    low, high = 2.0 * gammaincinv(0.5 * m, np.array([0.025, 0.975]))
    return D.InnovationStatistics(
        innovation_rms_mm=float(np.sqrt(np.mean(np.sum(innovation**2, axis=-1)))),
        innovation_mean_mm=innovation.mean(axis=0),
        nis_mean=float(nis.mean()),
        nis_expected=float(m),
        nis_fraction_in_95=float(np.mean((nis >= low) & (nis <= high))),
        nis_95_bounds=(float(low), float(high)),
    )


def identifiability_diagnostics(problem: Problem, jacobian: np.ndarray) -> identifiability.Identifiability:
    """SVD summary of the stacked Jacobian (M, 3, p) restricted to the identified columns."""
    names = [n for n, m in zip(problem.model.names, problem.mask) if m]
    return identifiability.analyse(jacobian[..., problem.mask], names)


def expand_covariance(problem: Problem, P: np.ndarray) -> np.ndarray:
    """Full (p, p) covariance with zero rows/columns for the fixed parameters."""
    p = problem.model.n_params
    if P.shape == (p, p):  # every parameter identified
        return np.array(P, dtype=float)
    out = np.zeros((p, p))
    idx = np.flatnonzero(problem.mask)
    out[np.ix_(idx, idx)] = P
    return out


def finish(problem: Problem, method: str, x_full, covariance, history, diagnostics: D.MethodDiagnostics, options, *,
           at_estimate=True, noise: MeasurementNoise | None = None, warnings=(), deficiency_policy: str | None = None):
    """Assemble a :class:`CalibrationResult` with the shared diagnostics and alarms: the one finishing path.

    ``diagnostics`` is the method's family part
    (:mod:`kincal.calibration.diagnostics`); this adds the common part: the
    structural identifiability (stacked Jacobian at nominal), the one at the
    estimate (``at_estimate`` False: the method linearises at nominal, and it is
    recorded with a note as the conditioning the estimate sits in),
    innovation/NIS statistics when the history has them, the noise model and
    the residual check against it, the method's ``warnings`` and one naming
    the unidentifiable directions with ``deficiency_policy`` (what the method
    does with them), and the self-checks of :mod:`kincal.calibration.alarms`
    (``result.alarms``).
    """
    info = identifiability_diagnostics(problem, problem.model.jacobian())  # structural: at nominal
    null_directions = tuple(info.null_directions()) if info.deficiency else ()
    warnings_ = list(warnings)
    if info.deficiency:
        warnings_.append(
            f"stacked Jacobian at nominal has rank {info.rank} < {info.n_params}: unidentifiable "
            f"direction(s) {', '.join(null_directions)}; "
            + (deficiency_policy or "they keep their prior (estimate and variance)")
        )
    noise_std = None if noise is None else noise.std
    estimate = np.asarray(x_full, dtype=float)
    # Positions and Jacobian at the estimate in one kinematic pass (the same values as
    # model.positions and model.jacobian): the residual check, the alarms and the identifiability
    # at the estimate all use them.
    fitted, jacobian_at_estimate = problem.model.linearise(estimate)
    described = None if noise is None else noise.describe()
    typed = D.Diagnostics(
        family=diagnostics,
        identifiability=info,
        identifiability_at_estimate=identifiability_diagnostics(problem, jacobian_at_estimate),
        at_estimate_note=None if at_estimate else "the method linearises at nominal; shown for the alarms",
        innovation=innovation_diagnostics(history["innovation"], history["nis"])
        if "innovation" in history and "nis" in history else None,
        measurement_noise=None if described is None else D.NoiseDescription(
            source=described["source"], per_point=described["per_point"], std_mm=np.asarray(described["std_mm"])),
        noise=noise_check(problem, estimate, noise_std, fitted=fitted),
        unidentified_directions=null_directions,
        warnings=tuple(warnings_),
    )
    result = CalibrationResult(
        method=method,
        names=problem.model.names,
        units=problem.model.units,
        estimate=estimate,
        covariance=covariance,
        mask=problem.mask,
        history=history,
        diagnostics=typed,
        options=options,
    )
    result.alarms = result_alarms(problem, result, noise_std=noise_std, fitted=fitted)
    return result
