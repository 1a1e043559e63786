"""Laser-tracker measurement-noise models.

The tracker measures the SMR position ``p`` with an error ``e``, ``measured = p + e`` (mm, world
frame); the memoir assumes ``e ~ N(0, R)``, ``R = 1e-4 I3`` mm², σ = 0.01 mm per axis (III.20).
Every model is a small frozen class with ``sample(rng, true_positions (..., 3), tracker_position=None)
-> measured (..., 3)``, ``std(true_positions, tracker_position=None) -> (..., 3)`` (per-axis std
[mm], ``inf`` where it does not exist), ``describe() -> dict`` and ``spec``, the string
:func:`parse_noise` reads back.  All errors are zero-mean and independent between axes and
measurements.

Specs (lengths in mm)
---------------------
``gaussian:SIGMA`` or ``gaussian:SX,SY,SZ``
    Gaussian, per-axis std σ (default ``gaussian:0.01``).
``student-t:SCALE:NU``
    Student-t per axis; SCALE is the scale, not the std (``SCALE·sqrt(ν/(ν−2))`` for ν > 2).
``outliers:SIGMA:FRACTION:OUTLIER_SIGMA``
    Contaminated Gaussian: with probability FRACTION a measurement's error is N(0, OUTLIER_SIGMA² I3)
    instead of N(0, SIGMA² I3) (a beam break, a wrong target, a nest not seated).
``laplace:SIGMA``
    Laplace per axis with std SIGMA (scale SIGMA/√2): the Gaussian's variance, heavier tails.
``tracker:A:B`` or ``tracker:A:B:mpe|sigma``
    Distance-dependent accuracy ``U(d) = A + B·d`` (A mm, B mm per metre of tracker–SMR
    distance, e.g. 15 µm + 6 µm/m is ``tracker:0.015:0.006``); by default U is a maximum
    permissible error (ISO 10360-10) and σ = U/2 per axis, with ``:sigma`` σ = U.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from kincal.errors import InputError
from kincal.formats.dataset import MAX_ABS_LENGTH_MM
from kincal.units import LENGTH_TO_MM

#: The memoir's measurement noise: R = 1e-4·I3 mm², σ = 0.01 mm (III.20).
MEMOIR_SIGMA_MM = 0.01


#: Largest |coordinate| of a simulated measurement [mm]: the dataset reader's bound, so a
#: simulated campaign can always be read back.
MAX_MEASURED_MM = MAX_ABS_LENGTH_MM


class NoiseSpecError(InputError):
    """A noise spec string cannot be parsed."""


def _positions(true_positions) -> np.ndarray:
    p = np.asarray(true_positions, dtype=float)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f"true_positions must have shape (..., 3) [mm], got {p.shape}")
    return p


def _fmt(value: float) -> str:
    return repr(float(value))


def _check_non_negative(what: str, value, unit: str = " [mm]") -> None:
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{what} must be finite and non-negative{unit}, got {value!r}")


class NoiseModel:
    """Base class: ``measured = true + error(rng)``; see the module docstring."""

    name = "noise"

    def error(self, rng: np.random.Generator, true_positions: np.ndarray, tracker_position) -> np.ndarray:
        raise NotImplementedError

    def sample(self, rng: np.random.Generator, true_positions, tracker_position=None) -> np.ndarray:
        """Measured positions ``(..., 3)`` [mm] for true SMR positions ``(..., 3)`` [mm]."""
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        p = _positions(true_positions)
        measured = p + self.error(rng, p, tracker_position)
        bad = ~(np.abs(measured) <= MAX_MEASURED_MM)
        if bad.any():
            worst = measured[bad].ravel()[0]
            raise NoiseSpecError(
                f"noise spec {self.spec!r} produced a measured coordinate of {worst:.6g} mm "
                f"({int(bad.sum())} of {bad.size} values non-finite or beyond ±{MAX_MEASURED_MM:g} mm, the largest a "
                "measurement file may hold): the noise is far too large or its tails too heavy (student-t ν → 0)")
        return measured

    def std(self, true_positions, tracker_position=None) -> np.ndarray:
        """Per-axis standard deviation of the error, shape (..., 3) [mm]."""
        raise NotImplementedError

    @property
    def spec(self) -> str:
        """``NAME:FIELD:...``, the fields in their order (numbers as :func:`repr` of the float)."""
        values = (getattr(self, f.name) for f in dataclasses.fields(self))
        return ":".join([self.name, *(v if isinstance(v, str) else _fmt(v) for v in values)])

    def describe(self) -> dict:
        """JSON-ready description: model name, spec and parameters."""
        raise NotImplementedError

    def __str__(self) -> str:
        return self.spec


@dataclass(frozen=True)
class Gaussian(NoiseModel):
    """Zero-mean Gaussian error, per-axis standard deviation ``sigma`` [mm]."""

    sigma: tuple[float, float, float] = (MEMOIR_SIGMA_MM,) * 3
    name = "gaussian"

    def __post_init__(self):
        sigma = np.broadcast_to(np.asarray(self.sigma, dtype=float), (3,))
        if not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
            raise ValueError(f"gaussian sigma must be finite and non-negative [mm], got {self.sigma!r}")
        object.__setattr__(self, "sigma", tuple(float(v) for v in sigma))

    def error(self, rng, true_positions, tracker_position):
        return rng.normal(size=true_positions.shape) * np.array(self.sigma)

    def std(self, true_positions, tracker_position=None):
        return np.broadcast_to(np.array(self.sigma), _positions(true_positions).shape).copy()

    @property
    def spec(self):
        s = self.sigma
        return f"gaussian:{_fmt(s[0])}" if s[0] == s[1] == s[2] else "gaussian:" + ",".join(map(_fmt, s))

    def describe(self):
        return {"model": self.name, "spec": self.spec, "sigma_mm": list(self.sigma),
                "covariance_mm2": [v * v for v in self.sigma]}


@dataclass(frozen=True)
class StudentT(NoiseModel):
    """Student-t error per axis: ``scale · T_nu`` (scale [mm], not the std)."""

    scale: float = MEMOIR_SIGMA_MM
    nu: float = 3.0
    name = "student-t"

    def __post_init__(self):
        _check_non_negative("student-t scale", self.scale)
        if not (math.isfinite(self.nu) and self.nu > 0):
            raise ValueError(f"student-t degrees of freedom nu must be a positive number, got {self.nu!r}")

    def error(self, rng, true_positions, tracker_position):
        return self.scale * rng.standard_t(self.nu, size=true_positions.shape)

    def std(self, true_positions, tracker_position=None):
        value = self.scale * math.sqrt(self.nu / (self.nu - 2.0)) if self.nu > 2 else math.inf
        return np.full(_positions(true_positions).shape, value)

    def describe(self):
        std = self.std(np.zeros(3))[0]
        return {"model": self.name, "spec": self.spec, "scale_mm": self.scale, "nu": self.nu,
                "std_mm": std if math.isfinite(std) else None}


@dataclass(frozen=True)
class GaussianOutliers(NoiseModel):
    """Contaminated Gaussian: with probability ``fraction`` a measurement's error is
    ``N(0, outlier_sigma² I3)``, else ``N(0, sigma² I3)`` [mm]; std ``sqrt((1 − f) σ² + f σ_out²)``."""

    sigma: float = MEMOIR_SIGMA_MM
    fraction: float = 0.05
    outlier_sigma: float = 1.0
    name = "outliers"

    def __post_init__(self):
        for key in ("sigma", "outlier_sigma"):
            _check_non_negative(f"outliers {key}", getattr(self, key))
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"outliers fraction must be in [0, 1], got {self.fraction!r}")

    def outlier_mask(self, rng, shape) -> np.ndarray:
        """Which measurements ``shape[:-1]`` are outliers (drawn first, then the errors)."""
        return rng.random(shape[:-1]) < self.fraction

    def error(self, rng, true_positions, tracker_position):
        outlier = self.outlier_mask(rng, true_positions.shape)
        sigma = np.where(outlier, self.outlier_sigma, self.sigma)[..., None]
        return rng.normal(size=true_positions.shape) * sigma

    def std(self, true_positions, tracker_position=None):
        value = math.sqrt((1 - self.fraction) * self.sigma**2 + self.fraction * self.outlier_sigma**2)
        return np.full(_positions(true_positions).shape, value)

    def describe(self):
        return {"model": self.name, "spec": self.spec, "sigma_mm": self.sigma, "fraction": self.fraction,
                "outlier_sigma_mm": self.outlier_sigma, "std_mm": float(self.std(np.zeros(3))[0])}


@dataclass(frozen=True)
class Laplace(NoiseModel):
    """Laplace error per axis with standard deviation ``sigma`` [mm] (scale σ/√2)."""

    sigma: float = MEMOIR_SIGMA_MM
    name = "laplace"

    def __post_init__(self):
        _check_non_negative("laplace sigma", self.sigma)

    @property
    def scale(self) -> float:
        """Laplace scale b = σ/√2 [mm]."""
        return self.sigma / math.sqrt(2.0)

    def error(self, rng, true_positions, tracker_position):
        return rng.laplace(0.0, self.scale, size=true_positions.shape)

    def std(self, true_positions, tracker_position=None):
        return np.full(_positions(true_positions).shape, float(self.sigma))

    def describe(self):
        return {"model": self.name, "spec": self.spec, "sigma_mm": self.sigma, "scale_mm": self.scale}


@dataclass(frozen=True)
class TrackerAccuracy(NoiseModel):
    """Distance-dependent Gaussian error ``U(d) = a + b·d`` (d in m), isotropic.

    Parameters
    ----------
    a : float
        Constant term [mm].
    b : float
        Distance term [mm per m of tracker–SMR distance].
    interpretation : {"mpe", "sigma"}
        ``"mpe"``: U is a maximum permissible error, σ = U/2 per axis; ``"sigma"``: σ = U.
    """

    a: float = 0.015
    b: float = 0.006
    interpretation: str = "mpe"
    name = "tracker"

    def __post_init__(self):
        for key in ("a", "b"):
            _check_non_negative(f"tracker {key}", getattr(self, key), "")
        if self.interpretation not in ("mpe", "sigma"):
            raise ValueError(f"tracker interpretation must be 'mpe' or 'sigma', got {self.interpretation!r}")

    def std(self, true_positions, tracker_position=None):
        p = _positions(true_positions)
        if tracker_position is None:
            raise ValueError("the tracker noise model needs the tracker position (mm, world frame)")
        distance_m = np.linalg.norm(p - np.asarray(tracker_position, dtype=float), axis=-1) / LENGTH_TO_MM["m"]
        u = self.a + self.b * distance_m
        sigma = u / 2.0 if self.interpretation == "mpe" else u
        return np.repeat(sigma[..., None], 3, axis=-1)

    def error(self, rng, true_positions, tracker_position):
        return rng.normal(size=true_positions.shape) * self.std(true_positions, tracker_position)

    def describe(self):
        return {"model": self.name, "spec": self.spec, "a_mm": self.a, "b_mm_per_m": self.b,
                "interpretation": self.interpretation,
                "sigma_per_axis": "U/2" if self.interpretation == "mpe" else "U"}


#: Spec grammar per model: (name, argument names, help).
SPEC_HELP = {
    "gaussian": ("SIGMA | SX,SY,SZ", "Gaussian, per-axis std [mm]"),
    "student-t": ("SCALE:NU", "Student-t, scale [mm] (not std) and degrees of freedom"),
    "outliers": ("SIGMA:FRACTION:OUTLIER_SIGMA", "Gaussian [mm] with a fraction of outliers of std OUTLIER_SIGMA [mm]"),
    "laplace": ("SIGMA", "Laplace, per-axis std [mm]"),
    "tracker": ("A:B[:mpe|sigma]", "tracker accuracy A [mm] + B [mm/m] x distance, as MPE (sigma = U/2) or sigma"),
}


def _number(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise NoiseSpecError(f"noise spec {spec!r}: {what} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise NoiseSpecError(f"noise spec {spec!r}: {what} must be finite, got {text!r}")
    return value


def parse_noise(spec) -> NoiseModel:
    """A noise model from a spec string such as ``"gaussian:0.01"`` (module docstring), or a
    :class:`NoiseModel` unchanged; NoiseSpecError naming the spec and the field otherwise."""
    if isinstance(spec, NoiseModel):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise NoiseSpecError(f"noise spec must be a non-empty string such as 'gaussian:0.01', got {spec!r}")
    text = spec.strip()
    name, _, rest = text.partition(":")
    name = name.strip().lower()
    fields = [f.strip() for f in rest.split(":")] if rest else []
    if name not in SPEC_HELP:
        raise NoiseSpecError(
            f"noise spec {spec!r}: unknown model {name!r} (known: {', '.join(SPEC_HELP)}); "
            f"e.g. gaussian:0.01, student-t:0.01:3, outliers:0.01:0.05:1.0, laplace:0.01, tracker:0.015:0.006"
        )
    expected = {"gaussian": (1, 1), "student-t": (2, 2), "outliers": (3, 3), "laplace": (1, 1), "tracker": (2, 3)}
    low, high = expected[name]
    if not low <= len(fields) <= high:
        args = SPEC_HELP[name][0]
        raise NoiseSpecError(
            f"noise spec {spec!r}: {name} takes {args} ({SPEC_HELP[name][1]}), got {len(fields)} field(s)"
        )
    try:
        if name == "gaussian":
            parts = fields[0].split(",")
            if len(parts) not in (1, 3):
                raise NoiseSpecError(f"noise spec {spec!r}: gaussian takes one sigma or three (SX,SY,SZ)")
            sigma = [_number(p, "sigma", spec) for p in parts]
            return Gaussian(tuple(sigma * 3) if len(sigma) == 1 else tuple(sigma))
        model, what = {"student-t": (StudentT, ("scale", "nu")), "laplace": (Laplace, ("sigma",)),
                       "outliers": (GaussianOutliers, ("sigma", "fraction", "outlier sigma")),
                       "tracker": (TrackerAccuracy, ("A", "B"))}[name]
        values = [_number(field, key, spec) for field, key in zip(fields, what)]
        return model(*values, *([fields[2].lower() if len(fields) == 3 else "mpe"] if name == "tracker" else []))
    except NoiseSpecError:
        raise
    except ValueError as exc:
        raise NoiseSpecError(f"noise spec {spec!r}: {exc}") from None
