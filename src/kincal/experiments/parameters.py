"""Parameters of the memoir's experiments: defaults, labels and the validator.

:data:`DEFAULTS` are the memoir's settings (Schéma 2 and 3); :func:`check_parameters`
checks and normalises a set of them before anything runs (the pipeline calls it
through the notebook's ``kincal.validator``, :func:`~kincal.experiments.run_experiment`
calls it too).  Cheap: no simulation, no calibration.
"""

from __future__ import annotations

import math

import numpy as np

from kincal.calibration import available_methods
from kincal.simulation import parse_noise
from kincal.simulation.truth import TRUTH_PRESETS

__all__ = ["DEFAULTS", "MEMOIR_EKF", "MEMOIR_EKF_PF", "PARTICLE_METHODS", "check_parameters"]

#: Default parameters: the memoir's experiments (Schéma 2 and 3).
DEFAULTS = {
    "seed": 20240601,
    "truth": "memoir",
    "n_identification": 100,
    "n_validation": 100,
    "noise": "gaussian:0.01",
    "smr_offset_mm": [30.0, 20.0, 50.0],
    "ekf_p0": 1e-4,
    "ekf_q": 1e-4,
    "ekf_r": 1e-4,
    "particle_method": "pf-memoir",
    "n_particles": 1000,
    "smc_particles": 200,
    "methods": ["ekf", "ukf", "smc", "lm"],
}

#: Labels of the memoir's two experiments.
MEMOIR_EKF, MEMOIR_EKF_PF = "ekf-memoir", "ekf+pf"

#: Table 3 quantities: column stem, DH letter, unit.
QUANTITIES = (("dalpha", "alpha", "rad"), ("da", "a", "mm"), ("dd", "d", "mm"), ("dtheta", "theta", "rad"))

#: Column stems of Table 3 (``dalpha_rad``, ``da_mm``, ``dd_mm``, ``dtheta_rad``).
TABLE3_STEMS = tuple(f"{stem}_{unit}" for stem, _, unit in QUANTITIES)

#: Particle methods the memoir's pipeline can end with (``"ekf+pf"``'s ``particle_method``).
PARTICLE_METHODS = ("pf-memoir", "smc")


def _integer(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if isinstance(value, float) and not value.is_integer():
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if int(value) < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value!r}")
    return int(value)


def _positive(name: str, value, *, zero_ok: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not zero_ok):
        raise ValueError(f"{name} must be {'non-negative' if zero_ok else 'positive'} and finite, got {value!r}")
    return v


def check_parameters(**parameters) -> dict:
    """The normalised parameters of ``notebooks/04_rs10n_experiments`` (ints, floats, lists), missing ones
    taking their :data:`DEFAULTS`, or a ValueError naming the one at fault (``n_identification`` ≥ 8: 3
    equations per pose)."""
    unknown = sorted(set(parameters) - set(DEFAULTS))
    if unknown:
        raise TypeError(f"check_parameters() got an unexpected keyword argument {unknown[0]!r}")
    p = {**DEFAULTS, **parameters}
    truth, noise, smr_offset_mm, methods = p["truth"], p["noise"], p["smr_offset_mm"], p["methods"]
    out = {"seed": _integer("seed", p["seed"], 0)}
    if truth not in TRUTH_PRESETS:
        raise ValueError(f"truth must be one of {', '.join(TRUTH_PRESETS)}, got {truth!r}")
    out["truth"] = truth
    out.update({name: _integer(name, p[name], low) for name, low in (("n_identification", 8), ("n_validation", 1))})
    if not isinstance(noise, str):
        raise ValueError(f"noise must be a spec string such as 'gaussian:0.01', got {noise!r}")
    try:
        out["noise"] = parse_noise(noise).spec
    except ValueError as exc:
        raise ValueError(f"noise: {exc}") from None
    try:
        smr = np.asarray(smr_offset_mm, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"smr_offset_mm must be 3 numbers [mm], got {smr_offset_mm!r}") from None
    if isinstance(smr_offset_mm, (str, bytes)) or smr.shape != (3,) or not np.all(np.isfinite(smr)):
        raise ValueError(f"smr_offset_mm must be 3 finite numbers [mm] (x, y, z in the flange frame), got {smr_offset_mm!r}")
    if np.linalg.norm(smr) > 1000.0:
        raise ValueError(f"smr_offset_mm is {np.linalg.norm(smr):.0f} mm from the flange: the offset is in mm "
                         f"(an SMR nest sits within centimetres of the flange), got {smr_offset_mm!r}")
    out["smr_offset_mm"] = smr.tolist()
    out.update({name: _positive(name, p[name], zero_ok=name == "ekf_q") for name in ("ekf_p0", "ekf_q", "ekf_r")})
    if p["particle_method"] not in PARTICLE_METHODS:
        raise ValueError(f"particle_method must be one of {', '.join(PARTICLE_METHODS)}, got {p['particle_method']!r}")
    out["particle_method"] = p["particle_method"]
    out.update({name: _integer(name, p[name], 10) for name in ("n_particles", "smc_particles")})
    if isinstance(methods, str) or not isinstance(methods, (list, tuple)):
        raise ValueError(f"methods must be a list of method names, got {methods!r}")
    known = available_methods()
    for m in methods:
        if m in (MEMOIR_EKF, MEMOIR_EKF_PF):
            raise ValueError(f"methods: {m!r} is the memoir's pipeline, which always runs; list only the comparison methods")
        if m not in known:
            raise ValueError(f"methods: unknown method {m!r}; available: {', '.join(k for k in known if k not in (MEMOIR_EKF, MEMOIR_EKF_PF))}")
    repeated = sorted({m for m in methods if list(methods).count(m) > 1})
    if repeated:
        raise ValueError(f"methods: repeated {', '.join(repeated)}")
    out["methods"] = list(methods)
    return out
