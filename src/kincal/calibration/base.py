"""One interface for every identification method.

Every method is a function registered under a name::

    @register_method("ekf")
    def ekf(problem: Problem, **options) -> CalibrationResult: ...

and is called through :func:`calibrate`, which validates its inputs before any
computation, builds the :class:`Problem` (model, measurements, mask, rng),
times the run and stamps the result.
"""

from __future__ import annotations

import difflib
import inspect
import numbers
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from kincal.calibration.diagnostics import Diagnostics
from kincal.dataset import Dataset
from kincal.jsonable import to_jsonable
from kincal.model import CalibrationModel
from kincal.robot import load_robot

_METHODS: dict[str, Callable] = {}


def register_method(name: str):
    """Decorator registering ``function(problem, **options) -> CalibrationResult`` as ``name``."""

    def decorator(function):
        if name in _METHODS and _METHODS[name] is not function:
            raise ValueError(f"calibration method {name!r} is registered twice")
        _METHODS[name] = function
        function.method_name = name
        return function

    return decorator


def available_methods() -> list[str]:
    """Names accepted by :func:`calibrate` and ``kincal calibrate --method``."""
    # The built-in methods are registered: kincal.calibration (whose __init__ imports them) is
    # always initialised before this submodule can be used.

    return sorted(_METHODS)


def method_function(name: str) -> Callable:
    """The function registered as ``name``; a clear error for an unknown name."""
    methods = available_methods()
    if name not in _METHODS:
        raise ValueError(f"unknown calibration method {name!r}; available: {', '.join(methods)}")
    return _METHODS[name]


@dataclass(frozen=True, eq=False)
class Problem:
    """What a method receives: the model, the measurements and the settings.

    Attributes
    ----------
    model : CalibrationModel
        Robot, joint configurations and the parameter vector layout (p entries).
    measured : ndarray, shape (M, 3)
        Measured SMR positions [mm], world frame.
    mask : ndarray of bool, shape (p,)
        Which parameters are identified; the others stay at zero deviation.
    rng : numpy.random.Generator
        The only source of randomness a method may use.
    position_std : ndarray, shape (M, 3), optional
        Per-point standard deviations of the measured positions [mm] when
        the dataset has them (methods use them unless given
        ``measurement_std`` or ``measurement_covariance``).
    """

    model: CalibrationModel
    measured: np.ndarray
    mask: np.ndarray
    rng: np.random.Generator
    position_std: np.ndarray | None = None

    @property
    def residual_at_nominal(self) -> np.ndarray:
        """Measured minus nominal positions, ``M_k`` of (III.20), shape (M, 3) [mm]."""
        return self.measured - self.model.nominal_positions

    def expand(self, x_identified) -> np.ndarray:
        """Full vector (..., p) from the identified entries (..., p_identified); others zero."""
        x_identified = np.asarray(x_identified, dtype=float)
        full = np.zeros(x_identified.shape[:-1] + (self.model.n_params,))
        full[..., self.mask] = x_identified
        return full


@dataclass(eq=False)
class CalibrationResult:
    """What every method returns.

    Attributes
    ----------
    method : str
        Registered method name.
    names : tuple of str
        Parameter names, length p (see :class:`~kincal.model.CalibrationModel`).
    units : tuple of str
        Unit of each parameter (``"mm"`` or ``"rad"``).
    estimate : ndarray, shape (p,)
        Estimated deviations from nominal [mm, rad]; unidentified entries are 0.
    covariance : ndarray, shape (p, p) or None
        Estimate covariance where the method has one (zero rows/columns for
        unidentified entries).
    mask : ndarray of bool, shape (p,)
        Identified parameters.
    history : dict of str to ndarray
        Per measurement or per iteration, e.g. ``"estimate"`` (K, p) and
        ``"variance"`` (K, p).
    diagnostics : ~kincal.calibration.diagnostics.Diagnostics
        Typed: identifiability at nominal and at the estimate, noise model,
        innovation/NIS statistics, unidentifiable directions, warnings, and
        the method-family part (convergence, particle statistics...); its
        ``as_dict()`` is what ``summary()`` and ``result.json`` hold.
    options : dict
        The options the method ran with (after defaults).
    run_time_s : float
        Wall-clock time of the run [s].
    alarms : list of Alarm
        Failed self-checks (:mod:`kincal.calibration.alarms`): empty for a
        result that passes every check.
    """

    method: str
    names: tuple
    units: tuple
    estimate: np.ndarray
    covariance: np.ndarray | None = None
    mask: np.ndarray | None = None
    history: dict = field(default_factory=dict)
    diagnostics: Diagnostics = field(default_factory=Diagnostics)
    options: dict = field(default_factory=dict)
    run_time_s: float = float("nan")
    groups: tuple = ("dh",)
    alarms: list = field(default_factory=list)

    def __post_init__(self):
        if not isinstance(self.diagnostics, Diagnostics):
            raise TypeError("CalibrationResult.diagnostics must be a kincal.calibration.diagnostics.Diagnostics, "
                            f"got {type(self.diagnostics).__name__}")

    @property
    def std(self) -> np.ndarray | None:
        """Standard deviations, shape (p,), or None without a covariance."""
        if self.covariance is None:
            return None
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def as_dict(self) -> dict[str, float]:
        """``{name: estimate}``."""
        return {n: float(v) for n, v in zip(self.names, self.estimate)}

    def summary(self) -> dict:
        """A JSON-serialisable summary (no history arrays)."""
        std = self.std
        return {
            "method": self.method,
            "groups": list(self.groups),
            "parameters": [
                {
                    "name": n,
                    "unit": u,
                    "estimate": float(v),
                    "std": None if std is None else float(std[i]),
                    "identified": bool(self.mask[i]) if self.mask is not None else True,
                }
                for i, (n, u, v) in enumerate(zip(self.names, self.units, self.estimate))
            ],
            "diagnostics": to_jsonable(self.diagnostics.as_dict()),
            "alarms": [alarm.as_dict() for alarm in self.alarms],
            "options": to_jsonable(self.options),
            "run_time_s": float(self.run_time_s),
        }


#: Option names kept working for old callers, by method: ``{old: new}``.  They
#: are not listed in help texts or errors; using one gives a DeprecationWarning.
DEPRECATED_OPTIONS = {
    "ekf-memoir": {"r": "measurement_std"},
    "pf-memoir": {"noise_cov": "measurement_std"},
    "smc": {"noise_cov": "measurement_std"},
}


#: Numeric options that also accept a word (ukf's ``kappa="memoir"``).
_TEXT_ALLOWED = {"kappa"}


def method_options(method: str) -> list[str]:
    """The option names of a method, in signature order, without deprecated aliases."""
    function = method_function(method)
    hidden = set(DEPRECATED_OPTIONS.get(method, ()))
    return [name for name, p in list(inspect.signature(function).parameters.items())[1:]
            if p.kind is not p.VAR_KEYWORD and name not in hidden]


def check_options(method: str, options: dict) -> None:
    """Unknown options (with a "did you mean" suggestion) and strings for numeric options.

    Raises
    ------
    ValueError
        Naming the option, before any computation.
    """
    function = method_function(method)
    parameters = dict(list(inspect.signature(function).parameters.items())[1:])
    accepts_any = any(p.kind is p.VAR_KEYWORD for p in parameters.values())
    allowed = method_options(method)
    known = set(parameters) | set(DEPRECATED_OPTIONS.get(method, ()))
    for key, value in options.items():
        if key not in known:
            if accepts_any:
                continue
            match = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
            hint = f" (did you mean {match[0]!r}?)" if match else ""
            raise ValueError(f"method {method!r} has no option {key!r}{hint}; its options: {', '.join(allowed) or 'none'}")
        default = parameters[key].default if key in parameters else None
        numeric = isinstance(default, numbers.Real) and not isinstance(default, bool) and key not in _TEXT_ALLOWED
        if (numeric or key in ("measurement_std", "measurement_covariance")) and isinstance(value, str):
            raise ValueError(f"method {method!r}: option {key} must be a number, got {value!r}")


def resolve_mask(model: CalibrationModel, mask) -> np.ndarray:
    """Turn a mask specification into a boolean array of shape (p,).

    Parameters
    ----------
    model : CalibrationModel
    mask : None, array_like of bool (p,), or iterable of parameter names
        ``None`` identifies every parameter; names select the identified ones.
    """
    if mask is None:
        return np.ones(model.n_params, dtype=bool)
    if isinstance(mask, str):
        mask = [s.strip() for s in mask.split(",") if s.strip()]
    array = np.asarray(mask)
    if array.dtype == bool:
        if array.shape != (model.n_params,):
            raise ValueError(f"mask must have shape ({model.n_params},), got {array.shape}")
        out = array.copy()
    else:
        out = np.zeros(model.n_params, dtype=bool)
        for name in mask:
            out[model.index(str(name))] = True
    if not out.any():
        raise ValueError("mask selects no parameter to identify")
    return out


def calibrate(
    robot,
    dataset: Dataset,
    method: str = "ekf",
    *,
    identify=("dh",),
    mask=None,
    rng: np.random.Generator | int | None = None,
    **options,
) -> CalibrationResult:
    """Identify the deviations of ``robot`` from a measurement dataset.

    Parameters
    ----------
    robot : Robot or str
        Nominal arm (built-in name or robot file accepted).
    dataset : Dataset
        Identification measurements (joints (M, n), positions (M, 3) [mm]).
    method : str
        One of :func:`available_methods`.
    identify : sequence of {"dh", "smr", "base"}
        Parameter groups to include in the vector.
    mask : None, bool array (p,), or parameter names
        Which parameters to identify (default all).
    rng : numpy.random.Generator or int, optional
        Randomness for stochastic methods; an int seeds a new generator.
        Defaults to ``np.random.default_rng(0)`` so runs are reproducible.
    **options
        Method options (see each method's docstring).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ValueError
        Unknown method or option, or robot and data that do not match —
        all raised before any computation.
    """
    function = method_function(method)
    robot = load_robot(robot)
    if not isinstance(dataset, Dataset):
        raise TypeError(f"dataset must be a kincal Dataset, got {type(dataset).__name__}")
    where = f"dataset {dataset.source!r}" if dataset.source else "dataset"
    if dataset.joints.shape[1] != robot.n_joints:
        raise ValueError(
            f"{where} has {dataset.joints.shape[1]} joint columns but robot {robot.name!r} "
            f"has {robot.n_joints} joints"
        )
    if not np.all(np.isfinite(dataset.positions)):
        raise ValueError(f"{where} has non-finite measured positions")
    check_options(method, options)
    model = CalibrationModel(robot, dataset.joints, identify=identify)
    if rng is None or isinstance(rng, (int, np.integer)):
        rng = np.random.default_rng(0 if rng is None else int(rng))
    position_std = getattr(dataset, "position_std", None)
    if position_std is not None:
        position_std = np.asarray(position_std, dtype=float)
        if position_std.shape != dataset.positions.shape or not np.all(np.isfinite(position_std) & (position_std > 0)):
            raise ValueError(f"{where}: per-point position standard deviations must be positive and finite, "
                             f"shape {dataset.positions.shape}")
    problem = Problem(model=model, measured=dataset.positions, mask=resolve_mask(model, mask), rng=rng,
                      position_std=position_std)
    start = time.perf_counter()
    result = function(problem, **options)
    result.run_time_s = time.perf_counter() - start
    result.method = method
    result.groups = model.groups
    if result.mask is None:
        result.mask = problem.mask
    return result
