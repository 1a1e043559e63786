"""One interface for every identification method: ``@register_method("ekf") def ekf(problem, **options)``,
called through :func:`calibrate`, which checks the options (:func:`check_options`: an
:class:`~kincal.errors.InputError` naming the method and the option) and the data before any computation,
builds the :class:`Problem`, times the run and stamps the result.  The options are the fields of
:class:`~kincal.calibration.spec.IdentificationSpec` (see there) plus the method's own.
"""

from __future__ import annotations

import difflib
import inspect
import numbers
import os
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from kincal.calibration.alarms import outcome
from kincal.calibration.diagnostics import Diagnostics
from kincal.calibration.spec import SPEC_FIELDS, IdentificationSpec, is_trivial, spec_options
from kincal.model.dataset import Dataset
from kincal.errors import InputError, check_integer
from kincal.io.json import to_jsonable
from kincal.model.error_model import CalibrationModel
from kincal.model.orientation import rpy_to_matrix
from kincal.formats.robots import load_robot
from kincal.workers import one_blas_thread

_METHODS: dict[str, Callable] = {}

#: Why a method does not use a field it was given, where its ``not_used`` (:func:`register_method`) does not say.
_GENERIC_REASON = {
    "start": "it takes no initial guess", "prior_mean": "it has no prior mean",
    **dict.fromkeys(("prior_std", "prior_covariance"), "it has no prior"),
    **dict.fromkeys(("process_std", "process_covariance"), "its state is static (no process noise)"),
    **dict.fromkeys(("measurement_std", "measurement_covariance"), "it has no measurement-noise model")}


def register_method(name: str, *, not_used: dict | None = None, defaults: IdentificationSpec | None = None):
    """Decorator registering ``function(problem, **options) -> CalibrationResult`` as ``name``.

    Parameters
    ----------
    name : str
    not_used : dict of str to str, optional
        Why the method does not use a spec field absent from its signature
        (recorded with the field in ``result.options["not_used"]``).
    defaults : IdentificationSpec, optional
        The method's defaults where they are not the common ones (the one
        default prior, a static state): ``ekf-memoir``'s are
        :data:`~kincal.calibration.spec.MEMOIR`.
    """

    def decorator(function):
        if name in _METHODS and _METHODS[name] is not function:
            raise ValueError(f"calibration method {name!r} is registered twice")
        _METHODS[name] = function
        function.not_used = dict(not_used or {})
        function.spec_defaults = defaults if defaults is not None else IdentificationSpec()
        return function

    return decorator


def available_methods() -> list[str]:
    """Names accepted by :func:`calibrate` and ``kincal calibrate --method``."""
    return sorted(_METHODS)


def method_function(name: str) -> Callable:
    """The function registered as ``name``; a clear error for an unknown name."""
    if name not in _METHODS:
        raise ValueError(f"unknown calibration method {name!r}; available: {', '.join(available_methods())}")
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
        The dataset's per-point σ of the measured positions [mm], if any.
    orientations, orientation_std : ndarray, shape (M, 3, 3) and (M, 3), optional
        Measured probe rotations (world frame) and their per-point σ [rad] when the dataset has
        them (used by ``full-pose``).
    """

    model: CalibrationModel
    measured: np.ndarray
    mask: np.ndarray
    rng: np.random.Generator
    position_std: np.ndarray | None = None
    orientations: np.ndarray | None = None
    orientation_std: np.ndarray | None = None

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
    names, units : tuple of str
        Parameter names and units (``"mm"`` or ``"rad"``), length p.
    estimate : ndarray, shape (p,)
        Estimated deviations from nominal [mm, rad]; unidentified entries are 0.
    covariance : ndarray, shape (p, p) or None
        Estimate covariance (zero rows/columns for unidentified entries).
    mask : ndarray of bool, shape (p,)
        Identified parameters.
    history : dict of str to ndarray
        Per measurement or iteration, e.g. ``"estimate"`` and ``"variance"`` (K, p).
    diagnostics : ~kincal.calibration.diagnostics.Diagnostics
        Common and method-family parts; ``as_dict()`` is what ``result.json`` holds.
    options : dict
        The options the method ran with (after defaults).
    run_time_s : float
        Wall-clock time of the run [s].
    alarms : list of Alarm
        Failed self-checks (:mod:`kincal.calibration.alarms`).
    success, message : bool, str
        Derived from ``alarms`` (:func:`kincal.calibration.alarms.outcome`).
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
    def success(self) -> bool:
        """True when every self-check passed (no alarm), as :class:`scipy.optimize.OptimizeResult` has."""
        return outcome(self.alarms)[0]

    @property
    def message(self) -> str:
        """One line: ``"no alarm"``, or the alarms' codes and the first one's message."""
        return outcome(self.alarms)[1]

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
            "success": self.success,
            "message": self.message,
            "groups": list(self.groups),
            "parameters": [{"name": n, "unit": u, "estimate": float(v), "std": None if std is None else float(std[i]),
                            "identified": bool(self.mask[i]) if self.mask is not None else True}
                           for i, (n, u, v) in enumerate(zip(self.names, self.units, self.estimate))],
            "diagnostics": to_jsonable(self.diagnostics.as_dict()),
            "alarms": [alarm.as_dict() for alarm in self.alarms],
            "options": to_jsonable(self.options),
            "run_time_s": float(self.run_time_s),
        }


#: Numeric options that also accept a word (ukf's ``kappa="memoir"``).
_TEXT_ALLOWED = {"kappa"}

#: Ranges of the methods' numeric options, by name: ``(low, high, low_open)`` (None: unbounded).
#: Every option with a numeric default is also checked for type: a whole number for an int
#: default (``true``, ``2.5`` and ``1e9`` are refused), a finite number for a float default.
OPTION_RANGES = {
    "n_particles": (2, None, False), "iterations": (1, None, False), "passes": (1, None, False),
    "n_moves": (1, None, False), "max_moves": (1, None, False), "max_steps": (1, None, False),
    "max_nfev": (1, None, False), "xtol": (0.0, None, True), "ftol": (0.0, None, True), "gtol": (0.0, None, True),
    "tol": (0.0, None, True), "rtol": (0.0, None, True), "f_scale": (0.0, None, True),
    "initial_scale": (0.0, None, True), "credible_level": (0.0, 1.0, True), "resample_threshold": (0.0, 1.0, False),
    "collapse_fraction": (0.0, 1.0, False), "target_ess": (0.0, 1.0, True), "move_correlation": (0.0, 1.0, False),
    "dof": (0.0, None, True), "outlier_fraction": (0.0, 1.0, False), "outlier_scale": (0.0, None, True),
    "alpha": (0.0, None, True),
}

#: Options that take one of a few words, by name (``lm``, ``lse``, ``smc``, ``ekf+pf``).
OPTION_CHOICES = {"loss": ("linear", "soft_l1", "huber", "cauchy", "arctan"), "solver": ("auto", "lm", "trf"),
                  "sigma": ("estimate", "known"), "initialisation": ("laplace", "reference"),
                  "particle_method": ("pf-memoir", "smc")}

#: Bytes a particle method holds per particle and identified parameter (the cloud, its resampled
#: copy, the moves' proposals and the chunked predictions, float64): the memory check of n_particles.
_BYTES_PER_PARTICLE_PARAMETER = 8 * 8


def check_particle_memory(method: str, n_particles: int, n_parameters: int) -> None:
    """Refuse a cloud that cannot fit in this machine's memory, naming n_particles and both sizes."""
    need = n_particles * max(n_parameters, 1) * _BYTES_PER_PARTICLE_PARAMETER
    try:
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not a POSIX system
        return
    if need > have / 2:
        raise InputError(f"method {method!r}: n_particles={n_particles:,} needs about {need / 1e9:.3g} GB for "
                         f"{n_parameters} parameters, more than half of this machine's {have / 1e9:.3g} GB of memory; "
                         "use fewer particles")


def _check_value(method: str, key: str, value, default) -> None:
    """The type and range of one option whose default is a number or a bool."""
    label = f"method {method!r}: option {key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{label} must be true or false, got {value!r}")
        return
    low, high, low_open = OPTION_RANGES.get(key, (None, None, False))
    if isinstance(default, numbers.Integral) or key in ("n_particles", "max_nfev"):
        check_integer(label, value, low, high)
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(value):
        raise InputError(f"{label} must be a finite number, got {value!r}")
    below = low is not None and (value <= low if low_open else value < low)
    if below or (high is not None and value > high):
        bracket = "(" if low_open else "["
        raise InputError(f"{label} must be in {bracket}{'-inf' if low is None else f'{low:g}'}, "
                         f"{'inf' if high is None else f'{high:g}'}], got {value!r}")


def _parameters(method: str) -> dict:
    return dict(list(inspect.signature(method_function(method)).parameters.items())[1:])


def method_options(method: str) -> list[str]:
    """The option names of a method (the spec fields it uses and its extras), in signature order."""
    return [name for name, p in _parameters(method).items() if p.kind is not p.VAR_KEYWORD]


def uses_field(method: str, field_name: str) -> bool:
    """Whether ``method`` uses (has in its signature) the spec field ``field_name``."""
    if field_name not in SPEC_FIELDS:
        raise ValueError(f"{field_name!r} is not a spec field; fields: {', '.join(SPEC_FIELDS)}")
    return field_name in method_options(method)


def method_defaults(method: str) -> IdentificationSpec:
    """The spec fields a method defaults differently from the common defaults (empty for most)."""
    return method_function(method).spec_defaults


def extra_options(method: str) -> list[str]:
    """The method's own options: its signature without the spec fields."""
    return [name for name in method_options(method) if name not in SPEC_FIELDS]


def check_options(method: str, options: dict) -> None:
    """Every option named, typed and in range, before any computation.

    Unknown options are refused with a "did you mean"; an option with a numeric or boolean default is
    checked for type and range (:data:`OPTION_RANGES`), a word against :data:`OPTION_CHOICES`, the spec
    fields for their form (:class:`~kincal.calibration.spec.IdentificationSpec`).  Every spec field is
    accepted by every method (:func:`resolve_options`).

    Raises
    ------
    InputError
        Naming the method and the option.
    """
    parameters = _parameters(method)
    accepts_any = any(p.kind is p.VAR_KEYWORD for p in parameters.values())
    allowed = [*SPEC_FIELDS, *extra_options(method)]
    known = set(parameters) | set(SPEC_FIELDS)
    for key, value in options.items():
        if key not in known:
            if accepts_any:
                continue
            raise InputError(unknown_option_message(method, key, allowed))
        if key in SPEC_FIELDS:
            continue
        if key in OPTION_CHOICES and value not in OPTION_CHOICES[key]:
            raise InputError(f"method {method!r}: option {key} must be one of {', '.join(OPTION_CHOICES[key])}, "
                             f"got {value!r}")
        default = parameters[key].default
        if value is None or (key in _TEXT_ALLOWED and isinstance(value, str)):
            continue
        if isinstance(default, (bool, numbers.Real)) or key in OPTION_RANGES:
            _check_value(method, key, value, default)
    try:
        IdentificationSpec(**{k: v for k, v in options.items() if k in SPEC_FIELDS})
    except InputError as exc:
        raise InputError(f"method {method!r}: {exc}") from None


def unknown_option_message(method: str, key: str, allowed) -> str:
    """``method 'X' has no option 'k' (did you mean ...?); its options: ...``."""
    match = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
    hint = f" (did you mean {match[0]!r}?)" if match else ""
    return f"method {method!r} has no option {key!r}{hint}; its options: {', '.join(allowed) or 'none'}"


def resolve_options(method: str, options: dict, spec: IdentificationSpec | None = None) -> tuple[dict, dict]:
    """The keyword arguments of a method, and the spec fields it does not use.

    The spec's fields are merged in and the options checked (:func:`check_options`).
    A field set but not in the method's signature is left out and returned with
    the reason; a process noise of 0 asks nothing of a static method and is left out silently.

    Returns
    -------
    kwargs : dict
    not_used : dict of str to str
        ``{field: reason}``.
    """
    options = spec_options(spec, options)
    check_options(method, options)
    accepted = set(method_options(method))
    kwargs, not_used = {}, {}
    for key, value in options.items():
        if key in SPEC_FIELDS and key not in accepted:
            if value is not None and not is_trivial(key, value):
                not_used[key] = method_function(method).not_used.get(key, _GENERIC_REASON[key])
            continue
        kwargs[key] = value
    return kwargs, not_used


def call_method(method: str, problem: Problem, options: dict, spec: IdentificationSpec | None = None):
    """Run a registered method on a built problem; ``result.options["not_used"]`` records the fields it did not use."""
    return _run(method_function(method), problem, *resolve_options(method, options, spec))


def _run(function, problem: Problem, kwargs: dict, not_used: dict):
    result = function(problem, **kwargs)
    result.options = dict(result.options)
    result.options["not_used"] = {**result.options.get("not_used", {}), **not_used}
    return result


def not_used_note(method: str, not_used: dict) -> str | None:
    """One line naming the fields a method did not use, or None."""
    if not not_used:
        return None
    parts = [f"{key} ({reason})" for key, reason in not_used.items()]
    return f"{method} does not use " + "; ".join(parts)


def resolve_mask(model: CalibrationModel, mask) -> np.ndarray:
    """The identified parameters as a boolean array (p,) from None (all), a boolean array (p,), parameter
    names or a comma-separated string of them."""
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


def calibrate(robot, dataset: Dataset, method: str = "ekf", *, identify=("dh",), mask=None,
              rng: np.random.Generator | int | None = None, spec: IdentificationSpec | None = None,
              **options) -> CalibrationResult:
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
        Randomness for stochastic methods; an int seeds a new generator (default 0: reproducible).
    spec : IdentificationSpec, optional
        The spec fields at once (or as options, not both).
    **options
        Spec fields and the method's own options; fields it does not use go to ``result.options["not_used"]``.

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
        raise ValueError(f"{where} has {dataset.joints.shape[1]} joint columns but robot {robot.name!r} "
                         f"has {robot.n_joints} joints")
    if not np.all(np.isfinite(dataset.positions)):
        raise ValueError(f"{where} has non-finite measured positions")
    kwargs, not_used = resolve_options(method, options, spec)
    model = CalibrationModel(robot, dataset.joints, identify=identify)
    if rng is None or isinstance(rng, (int, np.integer)):
        rng = np.random.default_rng(0 if rng is None else int(rng))
    orientations = dataset.orientations
    problem = Problem(model=model, measured=dataset.positions, mask=resolve_mask(model, mask), rng=rng,
                      position_std=dataset.position_std,  # checked by Dataset: shape (M, 3), positive, finite
                      orientation_std=dataset.orientation_std,
                      orientations=None if orientations is None else rpy_to_matrix(orientations))
    start = time.perf_counter()
    with one_blas_thread():  # small matrices: a threaded BLAS only adds synchronisation (kincal.workers)
        result = _run(function, problem, kwargs, not_used)
    result.run_time_s = time.perf_counter() - start
    result.method = method
    result.groups = model.groups
    if result.mask is None:
        result.mask = problem.mask
    return result
