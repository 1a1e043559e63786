"""The study's grids, at three sizes (:data:`SIZES`).

Three sub-studies, run by the same engine (a trial they share is run once: same spec, same key):
``main`` (noise models × truth presets × method variants × seeds, 100 identification and 100
validation poses, started at the nominal model), ``poses`` (n_identification in
:data:`POSE_COUNTS` × truth presets × a few cheap methods × seeds, Gaussian noise: do eight
measurements suffice, do more stabilise the estimates?) and ``start`` (the methods that take an
initial value, started from ``"perturbed:2"``, twice :data:`~kincal.study.spec.START_STD`, on
Gaussian noise, paired with the ``main`` trials).

``full`` is 50 seeds of everything with the methods' default particle counts; ``book`` (chapter 6)
is that grid with :data:`BOOK_SEEDS` seeds, so that ``kincal reproduce`` stays within minutes on
two cores; ``ci`` has 2 seeds, the Gaussian, Student-t and outlier noise (the reference and the two
heavy-tailed cases of the PF claim) and the SMC sampler cut to 100 particles and 10 Metropolis
sweeps a step (its ~10 s a trial otherwise dominates), and finishes in minutes on two cores.
"""

from __future__ import annotations

from kincal.calibration.base import uses_field
from kincal.study.spec import NOISE_MODELS, TRUTHS, VARIANTS, TrialSpec, trial

#: Method variants in table order.
METHODS = tuple(VARIANTS)

#: Identification pose counts of the ``poses`` sub-study.
POSE_COUNTS = (8, 12, 25, 50, 100)

#: Seeds of every sub-study of the ``book`` size (chapter 6's default).
BOOK_SEEDS = 5

_FULL = {
    "seeds": 50,
    "noises": tuple(NOISE_MODELS),
    "truths": TRUTHS,
    "methods": METHODS,
    "options": {},
    "n_identification": 100,
    "n_validation": 100,
    "pose_counts": POSE_COUNTS,
    "pose_seeds": 50,
    "pose_methods": ("lse", "ekf-memoir", "ekf", "lm", "ekf+pf"),
    "start_seeds": 50,
    "start": "perturbed:2",
}

SIZES = {
    "ci": {**_FULL, "seeds": 2, "noises": ("gaussian", "student-t", "outliers"), "pose_seeds": 3, "start_seeds": 2,
           "options": {"smc": {"n_particles": 100, "max_moves": 10}}},
    "book": {**_FULL, "seeds": BOOK_SEEDS, "pose_seeds": BOOK_SEEDS, "start_seeds": BOOK_SEEDS},
    "full": _FULL,
}


def settings(size: str = "ci", **overrides) -> dict:
    """The settings of a size, with overrides (e.g. ``seeds=3``); a clear error for unknown keys."""
    if size not in SIZES:
        raise ValueError(f"study size must be one of {', '.join(SIZES)}, got {size!r}")
    out = dict(SIZES[size])
    unknown = [k for k in overrides if k not in out]
    if unknown:
        raise ValueError(f"unknown study setting(s) {', '.join(unknown)}; known: {', '.join(out)}")
    out.update({k: v for k, v in overrides.items() if v is not None})
    for name in ("noises", "truths", "methods", "pose_methods"):
        out[name] = tuple(out[name])
    bad = [m for m in out["methods"] + out["pose_methods"] if m not in VARIANTS]
    if bad:
        raise ValueError(f"unknown method variant(s) {', '.join(bad)}; known: {', '.join(VARIANTS)}")
    return out


def design(size: str = "ci", *, base_seed: int = 0, **overrides) -> dict[str, list[TrialSpec]]:
    """The trials of each sub-study.

    Parameters
    ----------
    size : {"ci", "book", "full"}
    base_seed : int
        Replicates are ``base_seed, base_seed + 1, ...``.
    **overrides
        Settings of :data:`SIZES` to change (``seeds``, ``noises``, ``methods``...).

    Returns
    -------
    dict of str to list of TrialSpec
        ``"main"``, ``"poses"``, ``"start"``.
    """
    s = settings(size, **overrides)
    options = s["options"]
    common = dict(n_validation=s["n_validation"])

    def make(noise, truth, label, seed, **fields):
        return trial(noise, truth, label, seed=seed, options=options.get(label), **{**common, **fields})

    seeds = range(base_seed, base_seed + int(s["seeds"]))
    main = [make(n, t, m, seed, n_identification=s["n_identification"])
            for seed in seeds for t in s["truths"] for n in s["noises"] for m in s["methods"]]
    poses = [make("gaussian", t, m, seed, n_identification=k)
             for seed in range(base_seed, base_seed + int(s["pose_seeds"]))
             for t in s["truths"] for k in s["pose_counts"] for m in s["pose_methods"]]
    startable = [m for m in s["methods"] if uses_field(VARIANTS[m][0], "start")]  # the methods' declarations
    start = [make("gaussian", t, m, seed, n_identification=s["n_identification"], start=s["start"])
             for seed in range(base_seed, base_seed + int(s["start_seeds"]))
             for t in s["truths"] for m in startable]
    return {"main": main, "poses": poses, "start": start}


def all_trials(sub_studies: dict[str, list[TrialSpec]]) -> list[TrialSpec]:
    """Every unique trial of a design, in order."""
    return list(dict.fromkeys(spec for specs in sub_studies.values() for spec in specs))


def run_design(sub_studies: dict[str, list[TrialSpec]], **run_options) -> dict:
    """Run every trial once (:func:`~kincal.study.engine.run_study`) and split the table by sub-study.

    Returns
    -------
    dict of str to pandas.DataFrame
        One frame per sub-study, plus ``"all"`` (every unique trial).
    """
    from kincal.study.engine import run_study

    frame = run_study(all_trials(sub_studies), **run_options)
    by_key = frame.set_index("key", drop=False)
    out = {"all": frame}
    for name, specs in sub_studies.items():
        out[name] = by_key.loc[[spec.key() for spec in specs]].reset_index(drop=True)
    return out
