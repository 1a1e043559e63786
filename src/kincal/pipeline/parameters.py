"""What a notebook accepts, checked before anything runs: declared names, types, paths and bounds.

:func:`check_run` checks a run's parameters against the notebook's ``parameters`` cell, then calls
the validator its metadata names (``"kincal": {"validator": "module:function"}``, :data:`VALIDATORS`),
so a bad value is refused at once, naming it, not in the kernel after minutes.  Parameters whose
name ends in ``_dir``, ``_path`` or ``_file`` are paths, taken from the current folder like ``--out``.
The chapter validators below bound every count (:data:`LIMITS`), real, name and noise spec; they
import their chapter's own checks when called, so checking one notebook loads only what it needs.
"""

from __future__ import annotations

import ast
import importlib
import math
from pathlib import Path

import papermill

from kincal.errors import InputError, check_integer
from kincal.io.output import check_work_folder
from kincal.pipeline.plan import NotebookRun, PipelineError, PipelineInputError, notebook_metadata

#: Parameter names ending so are paths, resolved against the current folder.
PATH_SUFFIXES = ("_dir", "_path", "_file")

#: Parameters the pipeline sets itself; a user may not.
RESERVED_PARAMETERS = ("output_dir",)


def notebook_parameters(path: Path) -> dict:
    """Declared parameters of a notebook, ``{name: default}`` (from its ``parameters`` cell)."""
    return {name: spec.get("default") for name, spec in papermill.inspect_notebook(str(path)).items()}


def is_path_parameter(name: str) -> bool:
    """A parameter holding a path (its name ends in ``_dir``, ``_path`` or ``_file``)."""
    return name.endswith(PATH_SUFFIXES) and name not in RESERVED_PARAMETERS


def is_written_parameter(name: str) -> bool:
    """A path parameter the notebook writes into (``cache_dir``, ``*_cache_dir``, ``out_*``/``output_*``)."""
    return is_path_parameter(name) and (name == "cache_dir" or name.endswith("_cache_dir")
                                        or name.startswith(("out_", "output_")))


def path_values(checked) -> list[str]:
    """The non-empty string values of the path parameters of ``[(run, values), ...]``."""
    return [value for _, values in checked for name, value in values.items()
            if is_path_parameter(name) and isinstance(value, str) and value]


def check_written_parameters(checked, inputs=()) -> None:
    """The output policy (:func:`kincal.io.output.check_work_folder`) for every written path parameter."""
    for run, values in checked:
        for name, value in values.items():
            if is_written_parameter(name) and isinstance(value, str) and value:
                others = [path for path in inputs if path != value]
                check_work_folder(value, inputs=others, label=f"{run.notebook.name}: parameter {name}")


def resolve_path_parameters(parameters: dict, base: Path | None = None) -> dict:
    """Make the relative string values of path parameters absolute, from ``base`` (default: cwd)."""
    base = Path(base or Path.cwd())
    return {name: str((base / value).absolute()) if is_path_parameter(name) and isinstance(value, str) and value
            and not Path(value).is_absolute() else value for name, value in parameters.items()}


def check_run(run: NotebookRun) -> dict:
    """Validate a run's parameters before anything executes; return the merged values.

    Raises
    ------
    PipelineInputError
        The notebook does not exist, a parameter is not declared or is ``output_dir``, a value's
        type differs from the default's (an ``int`` takes only integers), or the validator refuses.
    """
    where = run.notebook.name
    if not run.notebook.exists():
        raise PipelineInputError(f"notebook {str(run.notebook)!r} does not exist")
    reserved = sorted(set(run.parameters) & set(RESERVED_PARAMETERS))
    if reserved:
        raise PipelineInputError(f"{where}: parameter {', '.join(reserved)} is set by kincal (RUN/results/{run.name}); "
                                 "choose the run folder with --out instead")
    declared = notebook_parameters(run.notebook)
    unknown = sorted(set(run.parameters) - set(declared))
    if unknown:
        raise PipelineInputError(f"{where}: unknown parameter(s) {', '.join(unknown)}; "
                                 f"declared: {', '.join(sorted(declared)) or 'none'}")
    merged = {name: _literal(value) if isinstance(value, str) else value for name, value in declared.items()}
    for name, value in run.parameters.items():
        default = merged.get(name)
        if default is not None and not _compatible(default, value):
            raise PipelineInputError(f"{where}: parameter {name!r} expects {_type_name(default)} "
                                     f"(default {default!r}), got {value!r}")
        merged[name] = value
    validator = _validator(run.notebook)
    if validator is not None:
        try:
            validator(**{k: v for k, v in merged.items() if k not in RESERVED_PARAMETERS})
        except (ValueError, TypeError, KeyError, OverflowError) as exc:
            message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            raise PipelineInputError(f"{where}: invalid parameters: {message}") from None
    return merged


def _validator(path: Path):
    target = notebook_metadata(path).get("validator")
    if not target:
        return None
    module, _, function = target.partition(":")
    try:
        return getattr(importlib.import_module(module), function)
    except (ImportError, AttributeError) as exc:
        raise PipelineError(f"{path.name}: validator {target!r} in its metadata cannot be loaded: {exc}") from None


def _literal(text: str):
    """A default from a parameters cell (a Python literal), or the text unchanged."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError):
        return text


def _type_name(default) -> str:
    return "int (a whole number)" if type(default) is int else type(default).__name__


def _compatible(default, value) -> bool:
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if isinstance(default, (list, tuple)):
        return isinstance(value, (list, tuple))
    return isinstance(value, type(default))


# ---------------------------------------------------------------- the chapters' validators

#: Upper bounds of the notebooks' counts (e.g. 10^5 poses of 24 parameters: a 58 MB Jacobian).
LIMITS = {"poses": 100_000, "particles": 100_000, "samples": 1_000_000, "steps": 100_000, "repeats": 1_000,
          "scales": 200, "workers": 256}


# One check per kind of parameter: ``check(name, value)`` raises an InputError naming it.

def _count(low: int, high: int | None = None):
    return lambda name, value: check_integer(name, value, low, high)


def _real(low: float, high: float, *, low_open: bool = False):
    """A finite number in ``[low, high]`` (``(low, high]`` with ``low_open``)."""
    def check(name, value):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{name} must be a number, got {value!r}")
        if not math.isfinite(value) or (value <= low if low_open else value < low) or value > high:
            raise InputError(f"{name} must be a finite number in {'(' if low_open else '['}{low:g}, {high:g}], "
                             f"got {float(value)!r}")
    return check


def _choice(allowed):
    def check(name, value):
        if not isinstance(value, str) or value not in allowed:
            raise InputError(f"{name} must be one of {', '.join(map(str, allowed))}, got {value!r}")
    return check


def _methods(name, value):
    """A non-empty list of distinct registered calibration methods."""
    from kincal.calibration import available_methods

    allowed = available_methods()
    if not isinstance(value, (list, tuple)) or not value:
        raise InputError(f"{name} must be a list of at least 1 of: {', '.join(allowed)}; got {value!r}")
    for item in value:
        _choice(allowed)(f"{name} entry", item)
    if len(set(value)) != len(value):
        raise InputError(f"{name} has a repeated entry: {value!r}")


def noise_spec(name: str, value) -> str:
    """A noise spec :func:`kincal.simulation.parse_noise` accepts, with finite, bounded numbers."""
    from kincal.simulation import parse_noise

    if not isinstance(value, str) or len(value) > 200:
        raise InputError(f"{name} must be a noise spec such as 'gaussian:0.01', got {value!r}")
    try:
        spec = parse_noise(value).spec
    except (ValueError, TypeError, OverflowError) as exc:
        raise InputError(f"{name}: {exc}") from None
    for part in value.replace(",", ":").split(":")[1:]:
        try:
            number = float(part)
        except ValueError:
            continue
        if not math.isfinite(number) or abs(number) > 1e4 or (number != 0 and abs(number) < 1e-12):
            raise InputError(f"{name}: every number must be finite, between 1e-12 and 1e4 in size, got {part!r} "
                             f"in {value!r}")
    return spec


def _vector(n: int, low: float, high: float, what: str, *, first: int = 0):
    def check(name, value):
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise InputError(f"{name} must be a list of {n} {what}, got {value!r}")
        for i, item in enumerate(value, start=first):
            _real(low, high)(f"{name}[{i}]", item)
    return check


_SEED, _IDENTIFICATION, _VALIDATION = _count(0, 2**63 - 1), _count(8, LIMITS["poses"]), _count(1, LIMITS["poses"])
_PARTICLES, _REPEATS, _SIGMA = _count(10, LIMITS["particles"]), _count(1, LIMITS["repeats"]), _real(0.0, 1e3, low_open=True)


def _check(values: dict, **checks) -> None:
    """Each ``check`` of ``checks``, in order, on the value of that name in ``values`` (when it has one)."""
    for name, check in checks.items():
        if name in values:
            check(name, values[name])


def dh_modelling(**values) -> None:
    """Validator of ``notebooks/01_dh_modelling``."""
    _check(values, seed=_SEED, n_workspace_samples=_count(1, LIMITS["samples"]),
           pose_deg=_vector(6, -720.0, 720.0, "joint angles in degrees", first=1),
           scale_min=_real(0.0, 1e3, low_open=True), scale_max=_real(0.0, 1e3, low_open=True))
    low, high = values["scale_min"], values["scale_max"]
    if not low < high:
        raise InputError(f"scale_min must be below scale_max, got {float(low)!r} and {float(high)!r}")
    _check(values, n_scales=_count(2, LIMITS["scales"]), angle_sigma_rad=_real(0.0, 1.0),
           length_sigma_mm=_real(0.0, 1e3), noise_sigma_mm=_real(0.0, 1e3))


def kalman_filters(**values) -> None:
    """Validator of ``notebooks/02_kalman_filters``."""
    _check(values, seed=_SEED, n_identification=_IDENTIFICATION, n_validation=_VALIDATION, noise_sigma=_SIGMA,
           methods=_methods)


def particle_filters(**values) -> None:
    """Validator of ``notebooks/03_particle_filters``."""
    from kincal.simulation.truth import TRUTH_PRESETS

    _check(values, seed=_SEED, n_particles=_PARTICLES, n_particles_smc=_PARTICLES,
           n_identification=_count(8, 10_000), truth=_choice(TRUTH_PRESETS), noise=noise_spec,
           smc_ekf_method=_choice(("ekf", "ekf-memoir")), toy_steps=_count(1, LIMITS["steps"]))


def rs10n_campaign(**values) -> None:
    """Validator of ``notebooks/04_rs10n_campaign``."""
    _check(values, seed=_SEED, n_identification=_IDENTIFICATION, n_validation=_VALIDATION, noise=noise_spec,
           coverage=_choice(("small", "large", "full")))


def rs10n_experiments(**parameters) -> None:
    """Validator of ``notebooks/04_rs10n_experiments``: the notebook's own checks and messages, then the bounds."""
    from kincal.experiments import check_parameters

    check_parameters(**parameters)
    _check(parameters, seed=_SEED, n_identification=_IDENTIFICATION, n_validation=_VALIDATION,
           n_particles=_PARTICLES, smc_particles=_PARTICLES, ekf_p0=_real(0.0, 1e6, low_open=True),
           ekf_q=_real(0.0, 1e6), ekf_r=_real(0.0, 1e6, low_open=True), noise=noise_spec,
           smr_offset_mm=_vector(3, -1e4, 1e4, "numbers [mm]"))  # check_parameters checks the methods


def identifiability(**values) -> None:
    """Validator of ``notebooks/05_identifiability``."""
    from kincal.analysis.observability import CRITERIA

    _check(values, seed=_SEED, n_candidates=_count(24, LIMITS["poses"]), n_validation=_VALIDATION)
    pose_counts, n_candidates = values["pose_counts"], values["n_candidates"]
    if not isinstance(pose_counts, (list, tuple)) or not pose_counts or len(pose_counts) > LIMITS["scales"]:
        raise InputError(f"pose_counts must be a non-empty list of at most {LIMITS['scales']} pose counts, "
                         f"got {pose_counts!r}")
    for i, count in enumerate(pose_counts):
        check_integer(f"pose_counts[{i}]", count, 1, n_candidates)
    _check(values, n_repeats=_REPEATS, index=_choice(tuple(CRITERIA)),
           selection_method=_choice(("greedy", "exchange")), n_compare=_count(1, n_candidates),
           n_random_sets=_REPEATS, estimators=_methods, methods=_methods, noise_std=_SIGMA)


def monte_carlo(size="ci", seeds=None, seed=0, n_jobs=1, cache_dir=None, full_size_dir=None) -> None:
    """Validator of ``notebooks/06_monte_carlo``: bounds, then :func:`kincal.study.report.validate_notebook_parameters`."""
    from kincal.study.report import validate_notebook_parameters

    if seeds is not None:
        _REPEATS("seeds", seeds)
    _SEED("seed", seed)
    if n_jobs != -1:
        check_integer("n_jobs", n_jobs, 1, LIMITS["workers"])
    if cache_dir is not None and (not isinstance(cache_dir, str) or not cache_dir):
        raise InputError(f"cache_dir must be None or a folder path, got {cache_dir!r}")
    if full_size_dir is not None and not all(isinstance(full_size_dir, str) and (Path(full_size_dir) / name).is_file()
                                             for name in ("claims.csv", "timing.json")):
        raise InputError(f"full_size_dir must be the --out folder of a full-size `kincal study` run "
                         f"(with claims.csv and timing.json), got {full_size_dir!r}")
    validate_notebook_parameters(size=size, seeds=seeds, seed=seed, n_jobs=n_jobs, cache_dir=cache_dir)


#: Notebook stem -> validator (``module:function``), as written in each notebook's metadata; the
#: "Using kincal" chapters keep theirs beside their code.
VALIDATORS = {
    **{stem: f"kincal.pipeline.parameters:{function}" for stem, function in (
        ("01_dh_modelling", "dh_modelling"), ("02_kalman_filters", "kalman_filters"),
        ("03_particle_filters", "particle_filters"), ("04_rs10n_campaign", "rs10n_campaign"),
        ("04_rs10n_experiments", "rs10n_experiments"), ("05_identifiability", "identifiability"),
        ("06_monte_carlo", "monte_carlo"))},
    "07_ur10_real_arm": "kincal.experiments.real_arm:check_parameters",
    "08_shop_floor": "kincal.experiments.shop_floor:check_parameters",
}
