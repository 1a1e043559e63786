"""The one description of an identification problem, for every method.

Every registered method takes the fields of :class:`IdentificationSpec` under
the same names — as keyword options of :func:`~kincal.calibration.calibrate`
or all at once as ``calibrate(..., spec=IdentificationSpec(...))`` — and
declares, in its signature, only the fields it can use plus its own extra
options (``iterations``, ``n_particles``, ``kappa``, ``loss``...).

A field that is set (not None) for a method that cannot use it (a prior for
``lm``, process noise for ``smc``) is not an error — the study and the
notebooks pass one spec to every method — but it is not silently dropped
either: :func:`~kincal.calibration.calibrate` records it in
``result.options["not_used"]`` (``{field: reason}``) and ``kincal calibrate``
prints one note line per field.

Semantics, per family:

* Kalman filters (``ekf``, ``iekf``, ``ukf``): the initial state is ``start``
  and the prior ``N(start, P0)`` is centred there; ``P0`` from ``prior_std``
  (or ``prior_covariance``); the random walk ``Q`` from ``process_std``
  (default 0: a static state).  ``ekf-memoir`` linearises at nominal and
  starts there (no ``start``); its defaults are :data:`MEMOIR`.
* ``pf-memoir``: the initial cloud is ``N(start, prior covariance)``; the
  random walk ``U_k`` has covariance from ``process_std`` (default
  :data:`MEMOIR`'s 0.01).
* ``smc``: the posterior's prior is ``N(prior_mean, prior covariance)``;
  ``start`` is where the Gauss–Newton search of the Laplace start begins
  (or, with ``initialisation="reference"``, the centre of the reference
  distribution); by default ``start = prior_mean``.  Static: no process noise.
* ``lm``: ``start`` is the starting point; no prior, no process noise.
* ``lse``: linearised at nominal; only the measurement noise.
* ``ekf+pf``: every field goes to the EKF stage where that method uses it
  (the prior is the EKF's P0); the measurement noise to both stages and the
  process noise to a ``pf-memoir`` stage; the particle stage starts from the
  EKF result (an ``smc`` stage keeps the default prior).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, fields

import numpy as np

from kincal.errors import InputError

__all__ = ["DEFAULT_PRIOR_STD", "IdentificationSpec", "MEMOIR", "SPEC_FIELDS", "spec_options"]

#: The default prior standard deviation of a deviation, by unit, for every
#: method that has a prior (except ``ekf-memoir``, which keeps :data:`MEMOIR`):
#: the size of the deviations the memoir reports (Table 3: up to 2.6 mm and
#: 0.09 rad), so even the memoir's truth is within 1.5 σ, yet finite so the
#: unidentifiable directions keep their prior.  Chosen over 1 mm / 0.01 rad
#: (the former Kalman default) on ``benchmarks/prior_default.py``: the same
#: validation RMS on the ``realistic`` truth (within 0.5 µm but for ukf:
#: 5.7 → 6.2 µm) and far better for ukf on the ``memoir`` truth
#: (0.163 → 0.022 mm, mean of 4 seeds).
DEFAULT_PRIOR_STD = {"mm": 2.0, "rad": 0.05}

#: Range of a tracker noise σ [mm] (1 nm to 10 m): outside it, R = σ² I3 under- or overflows the
#: filters' arithmetic (σ = 1e-300 mm gives R = 0, σ = 1e300 mm gives R = inf) and no instrument is meant.
MEASUREMENT_STD_RANGE = (1e-6, 1e4)


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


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
    """An identification problem, in the one vocabulary of every method.

    Every field defaults to None: "the method's default".  Parameter vectors
    follow the model's parameter order and units (mm for lengths, rad for
    angles); p is the number of parameters of the model, n the number of
    identified ones (``mask``): a per-parameter array may have either length.

    Attributes
    ----------
    measurement_std : float, array (3,), (M,) or (M, 3), optional
        Tracker noise σ [mm]: one for every axis, one per axis (tracker
        frame), one per point, or per point and axis.  Default: the dataset's
        per-point uncertainties, else 0.01 mm (the memoir's R = 1e-4 I3).
    measurement_covariance : array (3, 3) or (M, 3, 3), optional
        Full R [mm²] instead (positive definite).
    prior_mean : array (p,) or (n,), or dict {name: value}, optional
        Centre of the prior [mm, rad] (default 0: nominal).  Used by ``smc``;
        the Kalman filters centre their prior at ``start``.
    prior_std : float, dict or array (p,) or (n,), optional
        Prior σ per parameter in the parameters' units: one number for all,
        ``{"mm": σ_length, "rad": σ_angle}``, ``{name: σ}`` (the others keep
        the default; unit and name keys may be mixed) or an array.  Default
        :data:`DEFAULT_PRIOR_STD` (2 mm, 0.05 rad).
    prior_covariance : float, array (p,) / (n,) or matrix (p, p) / (n, n), optional
        The prior covariance instead [mm², rad², mixed]: a variance times I,
        variances, or a full positive-definite matrix.
    process_std : float, dict or array, optional
        Random-walk σ per step, same forms as ``prior_std``; 0 = a static
        state (the default of every method but the memoir's ``ekf-memoir``
        and ``pf-memoir``, which use 0.01).
    process_covariance : float, array or matrix, optional
        The random-walk covariance per step instead (positive semi-definite).
    start : array (p,) or (n,), or dict {name: value}, optional
        Initial guess [mm, rad] (default: ``prior_mean`` for ``smc``, nominal
        otherwise): a filter's initial state, ``lm``'s starting point, the
        centre of ``pf-memoir``'s initial cloud.

    Raises
    ------
    ValueError
        Naming the field: a string where a number belongs, non-finite or
        non-positive σ, a non-square covariance, or both the σ and the
        covariance form of the prior or of the process noise.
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
            if np.any((array < low) | (array > high)):
                bad = array[(array < low) | (array > high)].ravel()[0]
                raise InputError(f"measurement_std must be between {low:g} and {high:g} mm (a tracker's noise "
                                 f"sigma), got {bad:g}")
        if self.measurement_covariance is not None:
            _check_covariance("measurement_covariance", self.measurement_covariance, semidefinite=False,
                              square_only=True)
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
        return IdentificationSpec(**{**{f.name: getattr(self, f.name) for f in fields(self)}, **changes})


#: The field names, in order.
SPEC_FIELDS = tuple(f.name for f in fields(IdentificationSpec))

#: The memoir's settings, P0 = Q = 1e-4 I and R = 1e-4 I3 (Chapter III), in
#: this vocabulary: σ = 0.01 for every parameter (mm or rad alike — the
#: memoir does not distinguish), per step, and per tracker axis [mm].  The
#: defaults of ``ekf-memoir`` (and the process noise of ``pf-memoir``).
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
    """Keyword options merged with a spec's fields; a field given both ways is an error.

    Raises
    ------
    ValueError
        A field set in ``spec`` and as a keyword option; ``spec`` not an
        :class:`IdentificationSpec`.
    """
    if spec is None:
        return dict(options)
    if not isinstance(spec, IdentificationSpec):
        raise TypeError(f"spec must be an IdentificationSpec, got {type(spec).__name__}")
    given = spec.options()
    both = sorted(set(given) & set(options))
    if both:
        raise InputError(f"{', '.join(both)} given both in spec and as an option")
    return {**given, **options}
