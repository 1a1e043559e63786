"""Helpers shared by the identification methods: option checking, per-pose
evaluation, histories and diagnostics.  Private to :mod:`kincal.calibration`."""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from kincal import identifiability
from kincal.calibration.base import CalibrationResult, Problem
from kincal.kalman.linear import check_covariance
from kincal.kinematics import _point_in_world, _positions_and_jacobian, _propagate, _tool_point

#: Default prior standard deviations of the per-parameter scaled filters:
#: generous against manufacturing tolerances (~0.1–1 mm, ~1 mrad) so the data
#: dominate every identifiable direction, yet finite so the unidentifiable ones
#: stay put (they keep their prior value and variance).
DEFAULT_LENGTH_STD = 1.0  # mm
DEFAULT_ANGLE_STD = 0.01  # rad
DEFAULT_MEASUREMENT_STD = 0.01  # mm, the memoir's R = 1e-4 I3


def per_parameter(problem: Problem, value, name: str, *, length=None, angle=None, allow_zero=False) -> np.ndarray:
    """Per-parameter values for the identified entries, shape (p_identified,).

    ``value`` may be None (use ``length`` for mm and ``angle`` for rad
    parameters), a scalar, an array of length p or p_identified, or a dict
    ``{name: value}`` (missing names fall back to ``length``/``angle``).
    """
    model = problem.model
    units = np.array(model.units)
    default = np.where(units == "mm", np.nan if length is None else length, np.nan if angle is None else angle)
    if value is None:
        full = default.astype(float)
    elif isinstance(value, dict):
        full = default.astype(float)
        for key, v in value.items():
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


def measurement_covariance(measurement_std, measurement_covariance) -> np.ndarray:
    """R (3, 3) from a scalar standard deviation [mm] or a full matrix [mm²]."""
    if measurement_covariance is not None:
        return check_covariance(measurement_covariance, 3, "measurement_covariance (R)")
    std = float(measurement_std)
    if not (np.isfinite(std) and std > 0):
        raise ValueError(f"measurement_std must be positive and finite, got {measurement_std}")
    return std**2 * np.eye(3)


def initial_state(problem: Problem, x0) -> np.ndarray:
    """Identified entries of the initial estimate (zeros = nominal by default)."""
    if x0 is None:
        return np.zeros(int(problem.mask.sum()))
    if isinstance(x0, dict):
        full = np.zeros(problem.model.n_params)
        for key, v in x0.items():
            full[problem.model.index(str(key))] = float(v)
        x0 = full
    x0 = np.asarray(x0, dtype=float)
    if x0.shape == (problem.model.n_params,):
        x0 = x0[problem.mask]
    if x0.shape != (int(problem.mask.sum()),) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be finite with {problem.model.n_params} (or identified-only) entries")
    return x0


class PoseEvaluator:
    """Per-pose predicted positions and Jacobian columns of the identified entries.

    Sequential filters evaluate one pose at a time at a moving point; building a
    :class:`~kincal.model.CalibrationModel` per pose would dominate their cost, so
    for the DH-only model this calls the batched kinematics directly on one pose
    (the same code path, a batch of one).  Other groups use cached per-pose models.
    """

    def __init__(self, problem: Problem):
        self.problem = problem
        self.model = problem.model
        self.mask = problem.mask
        from kincal.model import CalibrationModel

        self._dh_only = isinstance(self.model, CalibrationModel) and self.model.groups == ("dh",)
        self._joints = [self.model.joints[k : k + 1] for k in range(self.model.n_poses)]
        self._models: dict[int, object] = {}
        self._tool = _tool_point(self.model.robot) if self._dh_only else None

    def _pose_model(self, k):
        if k not in self._models:
            self._models[k] = self.model.for_joints(self._joints[k])
        return self._models[k]

    def linearise(self, k: int, x_identified):
        """Position (3,) [mm] and Jacobian (3, p_identified) at pose k."""
        x = self.problem.expand(x_identified)
        if self._dh_only:
            p, J = _positions_and_jacobian(self.model.robot, self._joints[k], x)
        else:
            p, J = self._pose_model(k).linearise(x)
        return p[0], J[0][:, self.mask]

    def positions(self, k: int, X_identified) -> np.ndarray:
        """Positions (B, 3) [mm] at pose k for a batch (B, p_identified): one kinematic call."""
        X = self.problem.expand(X_identified)
        if self._dh_only:
            p = _point_in_world(_propagate(self.model.robot, self._joints[k], X), self._tool)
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


def innovation_diagnostics(innovation: np.ndarray, nis: np.ndarray, m: int = 3) -> dict:
    """Innovation and NIS statistics; a consistent filter has NIS ~ χ²(m), mean m."""
    low, high = chi2.ppf([0.025, 0.975], m)
    return {
        "innovation_rms_mm": float(np.sqrt(np.mean(np.sum(innovation**2, axis=-1)))),
        "innovation_mean_mm": innovation.mean(axis=0),
        "nis_mean": float(nis.mean()),
        "nis_expected": float(m),
        "nis_fraction_in_95": float(np.mean((nis >= low) & (nis <= high))),
        "nis_95_bounds": [float(low), float(high)],
    }


def identifiability_diagnostics(problem: Problem, jacobian: np.ndarray) -> tuple[dict, identifiability.Identifiability]:
    """SVD summary of the stacked Jacobian (M, 3, p) restricted to the identified columns."""
    names = [n for n, m in zip(problem.model.names, problem.mask) if m]
    info = identifiability.analyse(jacobian[..., problem.mask], names)
    return info.as_dict(), info


def expand_covariance(problem: Problem, P: np.ndarray) -> np.ndarray:
    """Full (p, p) covariance with zero rows/columns for the fixed parameters."""
    p = problem.model.n_params
    out = np.zeros((p, p))
    idx = np.flatnonzero(problem.mask)
    out[np.ix_(idx, idx)] = P
    return out


def finish(problem: Problem, method: str, x_full, covariance, history, diagnostics, options, *, at_estimate=True):
    """Assemble a :class:`CalibrationResult` with the shared diagnostics.

    Adds the structural identifiability (stacked Jacobian at nominal), the one
    at the estimate (``at_estimate``), innovation/NIS statistics when the
    history has them, and a warning naming the unidentifiable directions.
    """
    diagnostics = dict(diagnostics)
    ident, info = identifiability_diagnostics(problem, problem.model.jacobian())
    diagnostics["identifiability"] = ident  # structural: at nominal
    if at_estimate:
        diagnostics["identifiability_at_estimate"] = identifiability_diagnostics(
            problem, problem.model.jacobian(x_full))[0]
    if "innovation" in history and "nis" in history:
        diagnostics.update(innovation_diagnostics(history["innovation"], history["nis"]))
    warnings = list(diagnostics.get("warnings", []))
    if info.deficiency:
        warnings.append(
            f"stacked Jacobian at nominal has rank {info.rank} < {info.n_params}: unidentifiable "
            f"direction(s) {', '.join(info.null_directions())}; "
            + diagnostics.pop("deficiency_policy", "they keep their prior (estimate and variance)")
        )
    diagnostics["warnings"] = warnings
    return CalibrationResult(
        method=method,
        names=problem.model.names,
        units=problem.model.units,
        estimate=np.asarray(x_full, dtype=float),
        covariance=covariance,
        mask=problem.mask,
        history=history,
        diagnostics=diagnostics,
        options=options,
    )
