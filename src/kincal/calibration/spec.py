"""The one description of an identification problem, for every method, and its resolution into arrays.

Every registered method takes the fields of :class:`IdentificationSpec` under
the same names (keyword options of :func:`~kincal.calibration.calibrate`, or
``spec=IdentificationSpec(...)``) and declares in its signature only the
fields it uses plus its own options.  A field set for a method that cannot
use it is recorded in ``result.options["not_used"]`` (``{field: reason}``),
never silently dropped.  Per family:

* Kalman filters (``ekf``, ``iekf``, ``ukf``): initial state ``start``, prior
  ``N(start, P0)``, random walk ``Q`` from ``process_std`` (default 0:
  static).  ``ekf-memoir`` linearises at nominal and starts there; its
  defaults are :data:`MEMOIR`.
* ``pf-memoir``: initial cloud ``N(start, P0)``; random walk ``U_k`` from
  ``process_std`` (default :data:`MEMOIR`'s 0.01).
* ``smc``: prior ``N(prior_mean, P0)``; ``start`` is where the Laplace
  start's Gauss–Newton search begins (default ``prior_mean``).  Static.
* ``lm``: ``start`` only; ``lse``: only the measurement noise.
* ``ekf+pf``: every field to the EKF stage where it is used; the measurement
  noise to both stages and the process noise to a ``pf-memoir`` stage.

:func:`measurement_noise`, :func:`initial_state` and :func:`covariance_option`
turn the fields into the arrays of one :class:`~kincal.calibration.base.Problem`.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, fields

import numpy as np

from kincal.errors import InputError
from kincal.kalman.linear import check_covariance

#: The default prior σ of a deviation, by unit, for every method with a prior but ``ekf-memoir``: the size
#: of the memoir's deviations (Table 3: up to 2.6 mm, 0.09 rad), finite so unidentifiable directions keep
#: their prior.  Chosen over 1 mm / 0.01 rad on ``benchmarks/prior_default.py`` (ukf on the ``memoir``
#: truth: 0.163 → 0.022 mm; the same validation RMS elsewhere).
DEFAULT_PRIOR_STD = {"mm": 2.0, "rad": 0.05}

#: Range of a tracker noise σ [mm] (1 nm to 10 m): outside it, R = σ² I3 under- or overflows the
#: filters' arithmetic (σ = 1e-300 mm gives R = 0, σ = 1e300 mm gives R = inf) and no instrument is meant.
MEASUREMENT_STD_RANGE = (1e-6, 1e4)

#: The measurement σ without an option or per-point uncertainties [mm]: the memoir's R = 1e-4 I3.
DEFAULT_MEASUREMENT_STD = 0.01


def _check_std(name: str, value, *, allow_zero: bool, max_ndim: int = 1) -> None:
    """Scalar, {"mm"/"rad"/parameter name: σ} or array of σ: finite, positive (or ≥ 0)."""
    if value is None:
        return
    if isinstance(value, str):
        raise InputError(f"{name} must be a number, a dict or an array of standard deviations, got {value!r}")
    items = value.items() if isinstance(value, dict) else [(None, value)]
    for key, item in items:
        label = name if key is None else f"{name} for {key}"
        try:
            array = np.asarray(item, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{label} must hold numbers, got {item!r}") from None
        if np.asarray(item).dtype == bool:
            raise InputError(f"{label} must hold numbers, got {item!r}")
        if array.ndim > max_ndim or (key is not None and array.ndim):
            raise InputError(f"{label} must be a scalar, a dict of scalars or a 1-D array, got shape {array.shape}")
        ok = np.isfinite(array) & ((array >= 0) if allow_zero else (array > 0))
        if not np.all(ok):
            bad = array[~ok].ravel()[0] if array.ndim else float(array)
            raise InputError(f"{label} must be {'non-negative' if allow_zero else 'positive'} and finite, got {bad}")


def _check_covariance(name: str, value, *, semidefinite: bool, square_only: bool = False) -> None:
    """Scalar variance, variances (1-D) or a symmetric matrix (2-D), finite."""
    if value is None:
        return
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a variance, variances or a covariance matrix, got {value!r}") from None
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} has non-finite entries")
    if array.ndim == 2 and array.shape[0] != array.shape[1]:
        raise InputError(f"{name} must be a square matrix, got shape {array.shape}")
    if array.ndim > 2 and not square_only:
        raise InputError(f"{name} must be a scalar, a vector of variances or a matrix, got shape {array.shape}")
    if array.ndim <= 1 and np.any(array < 0 if semidefinite else array <= 0):
        raise InputError(f"{name} variances must be {'non-negative' if semidefinite else 'positive'}")


@dataclass(frozen=True)
class IdentificationSpec:
    """An identification problem, in the one vocabulary of every method (how each family uses a field: the
    module docstring).

    Every field defaults to None, "the method's default".  Parameter vectors
    follow the model's order and units [mm, rad]; a per-parameter array may have
    p (all parameters) or n (identified) entries.

    Attributes
    ----------
    measurement_std : float, array (3,), (M,) or (M, 3), optional
        Tracker noise σ [mm]: one for every axis, one per axis (tracker
        frame), one per point, or per point and axis.  Default: the dataset's
        per-point uncertainties, else 0.01 mm (the memoir's R = 1e-4 I3).
    measurement_covariance : array (3, 3) or (M, 3, 3), optional
        Full R [mm²] instead (positive definite).
    prior_mean : array (p,) or (n,), or dict {name: value}, optional
        Centre of the prior [mm, rad] (default 0: nominal).
    prior_std : float, dict or array (p,) or (n,), optional
        Prior σ per parameter in the parameters' units: one number for all,
        ``{"mm": σ_length, "rad": σ_angle}``, ``{name: σ}`` (the others keep
        the default; unit and name keys may be mixed) or an array.  Default
        :data:`DEFAULT_PRIOR_STD` (2 mm, 0.05 rad).
    prior_covariance : float, array (p,) / (n,) or matrix (p, p) / (n, n), optional
        The prior covariance instead [mm², rad², mixed]: a variance times I,
        variances, or a full positive-definite matrix.
    process_std : float, dict or array, optional
        Random-walk σ per step, same forms as ``prior_std``; 0 = a static state.
    process_covariance : float, array or matrix, optional
        The random-walk covariance per step instead (positive semi-definite).
    start : array (p,) or (n,), or dict {name: value}, optional
        Initial guess [mm, rad].

    Raises
    ------
    InputError
        Naming the field: a string where a number belongs, non-finite or
        non-positive σ, a non-square covariance, both forms of one noise.
    """

    measurement_std: object = None
    measurement_covariance: object = None
    prior_mean: object = None
    prior_std: object = None
    prior_covariance: object = None
    process_std: object = None
    process_covariance: object = None
    start: object = None

    def __post_init__(self):
        if isinstance(self.measurement_std, dict):
            raise InputError("measurement_std must be a number [mm], 3 per axis or one per point, not a dict")
        _check_std("measurement_std", self.measurement_std, allow_zero=False, max_ndim=2)
        if self.measurement_std is not None:
            low, high = MEASUREMENT_STD_RANGE
            array = np.asarray(self.measurement_std, dtype=float)
            out = (array < low) | (array > high)
            if np.any(out):
                raise InputError(f"measurement_std must be between {low:g} and {high:g} mm (a tracker's noise "
                                 f"sigma), got {array[out].ravel()[0]:g}")
        _check_covariance("measurement_covariance", self.measurement_covariance, semidefinite=False, square_only=True)
        _check_std("prior_std", self.prior_std, allow_zero=False)
        _check_std("process_std", self.process_std, allow_zero=True)
        _check_covariance("prior_covariance", self.prior_covariance, semidefinite=False)
        _check_covariance("process_covariance", self.process_covariance, semidefinite=True)
        for name in ("prior_mean", "start"):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, str):
                raise InputError(f"{name} must be an array or a dict of parameter values, got {value!r}")
            items = value.values() if isinstance(value, dict) else [value]
            for item in items:
                try:
                    array = np.asarray(item, dtype=float)
                except (TypeError, ValueError):
                    raise InputError(f"{name} must hold numbers, got {item!r}") from None
                if array.ndim > 1 or not np.all(np.isfinite(array)):
                    raise InputError(f"{name} must be a finite vector of parameter values")
        for kind in ("measurement", "prior", "process"):
            if getattr(self, f"{kind}_std") is not None and getattr(self, f"{kind}_covariance") is not None:
                raise InputError(f"give {kind}_std or {kind}_covariance, not both")

    def options(self) -> dict:
        """The fields that are set, as keyword options ``{name: value}``."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    def replace(self, **changes) -> "IdentificationSpec":
        """A copy with some fields changed (None resets a field to the method's default)."""
        return dataclasses.replace(self, **changes)


#: The field names, in order.
SPEC_FIELDS = tuple(f.name for f in fields(IdentificationSpec))

#: The memoir's P0 = Q = 1e-4 I and R = 1e-4 I3 (Chapter III): σ = 0.01 for every parameter (mm or rad alike,
#: as the memoir), per step and per tracker axis [mm].  The defaults of ``ekf-memoir`` (process noise: ``pf-memoir``).
MEMOIR = IdentificationSpec(measurement_std=0.01, prior_std=0.01, process_std=0.01)


def is_trivial(name: str, value) -> bool:
    """True for a value that asks for nothing a method could ignore (process noise 0)."""
    if name in ("process_std", "process_covariance"):
        try:
            return not np.any(np.asarray(value if not isinstance(value, dict) else list(value.values()), dtype=float))
        except (TypeError, ValueError):
            return False
    return False


def spec_options(spec: IdentificationSpec | None, options: dict) -> dict:
    """Keyword options merged with a spec's fields (InputError for a field given both ways)."""
    if spec is None:
        return dict(options)
    if not isinstance(spec, IdentificationSpec):
        raise TypeError(f"spec must be an IdentificationSpec, got {type(spec).__name__}")
    given = spec.options()
    both = sorted(set(given) & set(options))
    if both:
        raise InputError(f"{', '.join(both)} given both in spec and as an option")
    return {**given, **options}


# --------------------------------------------------------------------------- the fields on one problem


def _identified(problem) -> int:
    return int(problem.mask.sum())


def per_parameter(problem, value, name: str, *, length=None, angle=None) -> np.ndarray:
    """Per-parameter values of the identified entries, shape (n,) [mm or rad].

    ``value`` is None (``length`` for mm, ``angle`` for rad parameters), a
    scalar, an array of length p or n, or a dict ``{"mm": .., "rad": .., name: ..}``
    (unit keys replace ``length``/``angle``, name keys set one parameter).
    """
    model = problem.model
    if isinstance(value, dict):
        length = float(value["mm"]) if "mm" in value else length
        angle = float(value["rad"]) if "rad" in value else angle
    full = np.where(np.array(model.units) == "mm", np.nan if length is None else length,
                    np.nan if angle is None else angle).astype(float)
    if isinstance(value, dict):
        for key, v in value.items():
            if key not in ("mm", "rad"):
                full[model.index(str(key))] = float(v)
    elif value is not None:
        array = np.asarray(value, dtype=float)
        if array.ndim == 0:
            full[:] = float(array)
        elif array.shape == (model.n_params,):
            full = array.copy()
        elif array.shape == (_identified(problem),):
            full[:] = np.nan
            full[problem.mask] = array
        else:
            raise ValueError(f"{name} must be a scalar, a dict by parameter name or an array of length "
                             f"{model.n_params} (or {_identified(problem)} identified), got shape {array.shape}")
    return full[problem.mask]  # the values' signs: IdentificationSpec, checked before any computation


@dataclass(frozen=True, eq=False)
class MeasurementNoise:
    """The measurement noise of every method: one covariance R for all poses, or one per pose.

    Attributes
    ----------
    covariance : ndarray, shape (3, 3) or (M, 3, 3)
        R [mm²].
    per_point : bool
        True when ``covariance`` has one matrix per pose.
    source : str
        ``"measurement_std"``, ``"measurement_covariance"``, ``"dataset"`` (the
        file's per-point uncertainties) or ``"default"``.
    """

    covariance: np.ndarray
    per_point: bool
    source: str

    def at(self, k: int) -> np.ndarray:
        """R of measurement k, shape (3, 3) [mm²]."""
        return self.covariance[k] if self.per_point else self.covariance

    @functools.cached_property
    def cholesky(self) -> np.ndarray:
        """Lower Cholesky factor(s) L, R = L Lᵀ, shape (3, 3) or (M, 3, 3) [mm]."""
        return np.linalg.cholesky(self.covariance)

    @functools.cached_property
    def whitener(self) -> np.ndarray:
        """L⁻¹, shape (3, 3) or (M, 3, 3) [1/mm]: ``whitener @ r`` has identity covariance."""
        return np.linalg.inv(self.cholesky)

    def whiten(self, values: np.ndarray) -> np.ndarray:
        """L⁻¹ applied pose by pose to residuals (M, 3) [mm] or Jacobians (M, 3, n); same shape, in units of σ."""
        values = np.asarray(values, dtype=float)
        if values.ndim == 2:
            return (self.whitener @ values[..., None])[..., 0]
        return self.whitener @ values

    @property
    def std(self) -> np.ndarray:
        """Per-axis standard deviations, shape (3,) or (M, 3) [mm]."""
        return np.sqrt(np.diagonal(self.covariance, axis1=-2, axis2=-1))


def measurement_noise(problem, measurement_std=None, measurement_covariance=None, *,
                      method: str = "") -> MeasurementNoise:
    """The measurement-noise fields of every method, checked.

    With neither ``measurement_std`` nor ``measurement_covariance``: the dataset's per-point
    uncertainties (``problem.position_std``) when it has them, else :data:`DEFAULT_MEASUREMENT_STD`.

    Parameters
    ----------
    problem : Problem
        The calibration problem.
    measurement_std : float, array (3,), (M,) or (M, 3), optional
        σ of the measured positions [mm]: one, one per axis, one per point (and axis).
    measurement_covariance : array (3, 3) or (M, 3, 3), optional
        Full R [mm²] (overrides ``measurement_std``).

    Raises
    ------
    ValueError
        Naming the option: a shape that does not fit the M poses, R not positive definite (the values
        themselves are checked by :class:`IdentificationSpec`).
    """
    label = f"{method}: " if method else ""
    M = problem.model.n_poses
    if measurement_covariance is not None:  # numbers, finite: IdentificationSpec, before any computation
        cov = np.asarray(measurement_covariance, dtype=float)
        if cov.shape == (3, 3):
            return MeasurementNoise(check_covariance(cov, 3, "measurement_covariance (R)"), False,
                                    "measurement_covariance")
        if cov.shape != (M, 3, 3):
            raise ValueError(f"{label}measurement_covariance must have shape (3, 3) or ({M}, 3, 3), got {cov.shape}")
        cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise ValueError(f"{label}measurement_covariance must be positive definite at every point") from None
        return MeasurementNoise(cov, True, "measurement_covariance")
    source = "measurement_std"
    if measurement_std is None:
        measurement_std, source = ((problem.position_std, "dataset") if problem.position_std is not None
                                   else (DEFAULT_MEASUREMENT_STD, "default"))
    std = np.asarray(measurement_std, dtype=float)  # positive numbers: IdentificationSpec (the dataset's: Dataset)
    shared = std.ndim == 0 or std.shape == (3,)
    if not shared and std.shape not in ((M,), (M, 3)):
        raise ValueError(f"{label}measurement_std must be a scalar, 3 values (x, y, z), {M} values (one per point) "
                         f"or ({M}, 3), got shape {std.shape}")
    variance = np.broadcast_to((std[:, None] if std.ndim == 1 and not shared else std) ** 2, (3,) if shared else (M, 3))
    cov = np.zeros(variance.shape + (3,))
    cov[..., np.arange(3), np.arange(3)] = variance
    return MeasurementNoise(cov, not shared, source)


def options_record(arguments: dict) -> dict:
    """The options record of a method from its ``locals()`` on entry: without ``problem``, with
    ``measurement_covariance`` as whether it was given (the matrix is not recorded)."""
    out = {k: v for k, v in arguments.items() if k != "problem" and not k.startswith("_")}
    if "measurement_covariance" in out:
        out["measurement_covariance"] = out["measurement_covariance"] is not None
    return out


def initial_state(problem, x0, name: str = "start", default=None) -> np.ndarray:
    """Identified entries of a parameter vector (``start``, ``prior_mean``), shape (n,) [mm, rad].

    ``x0`` is None (``default``, else zeros = nominal), a scalar, an array of
    length p or n, or a dict ``{name: value}`` (the others 0).
    """
    p, n = problem.model.n_params, _identified(problem)
    if x0 is None:
        return np.zeros(n) if default is None else np.asarray(default, dtype=float)
    if isinstance(x0, dict):
        full = np.zeros(p)
        for key, v in x0.items():
            full[problem.model.index(str(key))] = float(v)
        x0 = full
    x0 = np.asarray(x0, dtype=float)
    if x0.ndim == 0:
        x0 = np.full(n, float(x0))
    if x0.shape == (p,):
        x0 = x0[problem.mask]
    if x0.shape != (n,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"{name} must be finite with {p} (or {n} identified) entries")
    return x0


def covariance_option(problem, std, covariance, name: str, *, default=None, semidefinite=False,
                      default_matrix=None) -> np.ndarray:
    """The covariance of the identified entries from a σ field or a covariance field, shape (n, n).

    Parameters
    ----------
    problem : Problem
    std : float, dict or array, optional
        σ per parameter (``prior_std``, ``process_std``; see :func:`per_parameter`).
    covariance : float, array (p,) / (n,) or matrix (p, p) / (n, n), optional
        Variance times I, variances, or a full matrix (``{name}_covariance``).
    name : str
        ``"prior"``, ``"process"``...: the option names in messages.
    default : dict {"mm", "rad"} or float, optional
        σ when neither is given.
    semidefinite : bool
        Accept zero variances (process noise).
    default_matrix : ndarray (n, n), optional
        Returned as is when neither is given.
    """
    p, n, label = problem.model.n_params, _identified(problem), f"{name}_covariance"
    if covariance is not None:
        c = np.asarray(covariance, dtype=float)
        if c.ndim == 0:
            c = float(c) * np.eye(n)
        elif c.ndim == 1:
            if c.shape not in ((p,), (n,)):
                raise ValueError(f"{label} must have {p} entries (all parameters) or {n} (identified), got {c.shape}")
            c = np.diag(c[problem.mask] if c.shape == (p,) and p != n else c)
        elif c.shape == (p, p) and n != p:
            c = c[np.ix_(problem.mask, problem.mask)]
        P = check_covariance(c, n, label, semidefinite=semidefinite)
        return 0.5 * (P + P.T)
    if std is None and default_matrix is not None:
        return default_matrix
    if default is not None:
        length, angle = (default["mm"], default["rad"]) if isinstance(default, dict) else (default, default)
    else:
        length, angle = (0.0, 0.0) if semidefinite else (None, None)
    sigma = per_parameter(problem, std, f"{name}_std", length=length, angle=angle)
    return np.diag(sigma**2)
