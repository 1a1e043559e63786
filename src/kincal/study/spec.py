"""What a Monte Carlo trial is: its specification (:class:`TrialSpec`), its stable key, its seeds.

A trial is one calibration of one simulated campaign, and everything it computes follows from its
specification: its cache key is a hash of it (:meth:`TrialSpec.key`), the campaign's seed depends
on (seed, noise, truth, coverage, robot) only (:func:`data_seed`: every method of a cell sees the
same measurements, for paired comparisons), and a method's generator (:func:`method_seed`) and a
perturbed start (:func:`start_seed`, the same wrong value for every method) derive from it.
Method variants are named (:data:`VARIANTS`: ``"lm-robust"`` is ``lm`` with ``loss="soft_l1"``);
a spec stores the registered method and its options explicitly, so a worker needs only kincal.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

from kincal.calibration.spec import DEFAULT_PRIOR_STD

#: Version of the trial record; part of every key, so changing what a trial
#: records invalidates old cache entries instead of mixing them in.
SCHEMA = "kincal-study-trial/2"  # 2: one default prior (2 mm, 0.05 rad) and START_STD

#: The noise models of the study (:func:`kincal.simulation.parse_noise` specs).
#: σ = 0.01 mm is the memoir's R = 1e-4 I3; the Student-t has 3 degrees of
#: freedom (std 0.017 mm); the outlier model replaces 5 % of the measurements
#: by 1 mm errors; the tracker model is the distance-dependent 15 µm + 6 µm/m
#: (MPE, σ = U/2).
NOISE_MODELS = {
    "gaussian": "gaussian:0.01",
    "student-t": "student-t:0.01:3",
    "outliers": "outliers:0.01:0.05:1.0",
    "laplace": "laplace:0.01",
    "tracker": "tracker:0.015:0.006",
}

#: Truth presets (:func:`kincal.simulation.truth.true_deviations`).
TRUTHS = ("realistic", "memoir")

#: Method variants of the study: label -> (registered method, options).
#: Particle counts are left to the study size (see :mod:`kincal.study.design`).
VARIANTS = {
    "lse": ("lse", {}),
    "ekf-memoir": ("ekf-memoir", {}),
    "ekf": ("ekf", {}),
    "iekf": ("iekf", {}),
    "ukf": ("ukf", {}),
    "lm": ("lm", {}),
    # soft-L1 loss with its knee at 2 noise standard deviations (residuals are
    # whitened by the nominal σ = 0.01 mm).
    "lm-robust": ("lm", {"loss": "soft_l1", "f_scale": 2.0}),
    "pf-memoir": ("pf-memoir", {}),
    "smc": ("smc", {}),
    "ekf+pf": ("ekf+pf", {}),
}

#: Standard deviations of a perturbed start, per unit, times S in
#: ``"perturbed:S"``: the one default prior of the methods
#: (:data:`~kincal.calibration.spec.DEFAULT_PRIOR_STD`, 2 mm, 0.05 rad).  The
#: perturbed value goes to the ``start`` of every method that declares one
#: (:func:`~kincal.calibration.base.uses_field`): ``lse`` and ``ekf-memoir``
#: linearise at the nominal model by construction, and ``ekf+pf`` starts
#: its particles from its own EKF, so none of them takes one.
START_STD = dict(DEFAULT_PRIOR_STD)


def _canonical(value):
    """JSON-stable form of an option value (tuples to lists, numpy to Python)."""
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


@dataclass(frozen=True)
class TrialSpec:
    """One trial of the study.

    Attributes
    ----------
    noise : str
        Noise spec, e.g. ``"gaussian:0.01"``.
    truth : str
        Truth preset, ``"realistic"`` or ``"memoir"``.
    label : str
        Method variant name used in the tables (e.g. ``"lm-robust"``).
    method : str
        Registered calibration method (e.g. ``"lm"``).
    options : str
        The method's options as canonical JSON (use :func:`trial`).
    seed : int
        Replicate number; with noise and truth it fixes the campaign.
    n_identification, n_validation : int
        Poses in each group (the memoir: 100).
    coverage : str
        Workspace region (``"large"``, the memoir's Figure 20).
    start : str
        ``"nominal"`` or ``"perturbed:S"`` (initial value drawn with
        ``S × START_STD``).
    robot : str
        Built-in robot name.
    """

    noise: str
    truth: str
    label: str
    method: str
    options: str = "{}"
    seed: int = 0
    n_identification: int = 100
    n_validation: int = 100
    coverage: str = "large"
    start: str = "nominal"
    robot: str = "rs10n"
    schema: str = field(default=SCHEMA)

    def __post_init__(self):
        if self.truth not in ("realistic", "memoir", "none"):
            raise ValueError(f"truth must be 'realistic', 'memoir' or 'none', got {self.truth!r}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        for name in ("n_identification", "n_validation"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)!r}")
        start_scale(self.start)
        json.loads(self.options)

    @property
    def option_dict(self) -> dict:
        return json.loads(self.options)

    def as_dict(self) -> dict:
        return asdict(self)

    def key(self) -> str:
        """Stable 20-hex-digit key: SHA-256 of the canonical JSON of the spec."""
        text = json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:20]

    def replace(self, **changes) -> "TrialSpec":
        data = self.as_dict()
        if "options" in changes and not isinstance(changes["options"], str):
            changes["options"] = options_json(changes["options"])
        data.update(changes)
        return TrialSpec(**data)


def options_json(options: dict) -> str:
    """Canonical JSON of a method's options (sorted keys, plain values)."""
    return json.dumps(_canonical(dict(options or {})), sort_keys=True, separators=(",", ":"))


def trial(noise: str, truth: str, label: str, *, seed: int = 0, options: dict | None = None, **fields) -> TrialSpec:
    """A :class:`TrialSpec` for a named variant, with extra options merged in.

    Parameters
    ----------
    noise : str
        Noise spec or a key of :data:`NOISE_MODELS`.
    truth : str
    label : str
        A key of :data:`VARIANTS`.
    seed : int
    options : dict, optional
        Options added to (overriding) the variant's.
    **fields
        Other :class:`TrialSpec` fields (n_identification, start...).
    """
    if label not in VARIANTS:
        raise ValueError(f"unknown method variant {label!r}; known: {', '.join(VARIANTS)}")
    method, base = VARIANTS[label]
    merged = {**base, **(options or {})}
    return TrialSpec(noise=NOISE_MODELS.get(noise, noise), truth=truth, label=label, method=method,
                     options=options_json(merged), seed=int(seed), **fields)


def start_scale(start: str) -> float:
    """0 for ``"nominal"``, S for ``"perturbed:S"``; a clear error otherwise."""
    if start == "nominal":
        return 0.0
    if isinstance(start, str) and start.startswith("perturbed:"):
        try:
            value = float(start.split(":", 1)[1])
        except ValueError:
            value = float("nan")
        if value > 0:
            return value
    raise ValueError(f"start must be 'nominal' or 'perturbed:S' with S > 0, got {start!r}")


def _hash_int(*parts) -> int:
    text = "|".join(str(p) for p in parts)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


def data_seed(spec: TrialSpec) -> int:
    """Seed of the simulated campaign, from (seed, noise, truth, coverage, robot) only."""
    return _hash_int("data", spec.seed, spec.noise, spec.truth, spec.coverage, spec.robot)


def campaign_key(spec: TrialSpec) -> tuple:
    """Everything that determines a trial's simulated campaign (and its noise floor).

    ``(robot, truth, noise, n_identification, n_validation, coverage, data seed)``: trials
    with equal keys calibrate the same measurements (the methods of a cell, and the
    perturbed-start trials of a Gaussian cell).
    """
    return (spec.robot, spec.truth, spec.noise, int(spec.n_identification), int(spec.n_validation),
            spec.coverage, data_seed(spec))


def method_seed(spec: TrialSpec) -> int:
    """Seed of the method's generator, from the data seed and the method label."""
    return _hash_int("method", data_seed(spec), spec.label)


def start_seed(spec: TrialSpec) -> int:
    """Seed of a perturbed start, from the data seed only (all methods share it)."""
    return _hash_int("start", data_seed(spec))
