"""Writing an experiment's results: ``metrics.json``, the tables and figures, all or nothing.

A run never overwrites another run's results (:func:`check_output_dir`); every file is made
before the first is written, and each is put in place atomically.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from kincal.io.files import atomic_write
from kincal.plotting import save_figure

__all__ = ["OUTPUT_FILES", "check_output_dir", "write_outputs"]

#: Files :func:`write_outputs` writes (figures in PNG and SVG).  All but
#: ``timings.json`` (wall-clock times) are byte-identical for the same parameters.
OUTPUT_FILES = ("table3.csv", "summary.csv", "estimates.csv", "metrics.json", "timings.json")


def _previous_config(folder: Path):
    metrics = folder / "metrics.json"
    if not metrics.exists():
        return None
    try:
        return json.loads(metrics.read_text(encoding="utf-8")).get("config")
    except (OSError, ValueError):
        return "unreadable"


def check_output_dir(output_dir, config: dict | None = None, *, figures=("figure23", "figure24")) -> Path:
    """Refuse (FileExistsError) an output folder that holds another run's results; return it as a Path.

    Accepted: a folder without this experiment's files, or one whose ``metrics.json`` records
    exactly ``config`` (a rerun regenerates the same files).

    Parameters
    ----------
    output_dir : str or os.PathLike
    config : dict, optional
        The normalised parameters of the run about to write
        (:func:`~kincal.experiments.parameters.check_parameters`); ``None`` accepts only a folder without results.
    figures : sequence of str
        Figure stems (PNG and SVG) the run writes.
    """
    folder = Path(output_dir)
    if folder.exists() and not folder.is_dir():
        raise FileExistsError(f"output_dir {str(folder)!r} is a file, not a folder")
    names = list(OUTPUT_FILES) + [f"{f}.{ext}" for f in figures for ext in ("png", "svg")]
    present = [n for n in names if (folder / n).exists()]
    if not present:
        return folder
    previous = _previous_config(folder)
    if config is not None and previous == json.loads(json.dumps(config)):
        return folder
    reason = ("made with other parameters" if isinstance(previous, dict) else
              "whose parameters are unknown" if previous is None else "with an unreadable metrics.json")
    raise FileExistsError(
        f"output_dir {str(folder)!r} already holds a result {reason} ({', '.join(present)}); "
        "a run never overwrites another run's results: choose a new output_dir (kincal run-notebook "
        "gives each run its own folder) or delete that one"
    )


def write_outputs(result, output_dir, *, figures: dict | None = None) -> list[Path]:
    """Write an :class:`~kincal.experiments.result.ExperimentResult`'s :data:`OUTPUT_FILES` and, per
    ``{stem: figure}``, ``stem.png`` and ``stem.svg`` into ``output_dir``, all or nothing; returns
    the paths (FileExistsError: :func:`check_output_dir`).

    Every file is made first (the figures drawn into a temporary folder), so a failure writes
    nothing; then each is put in place by :func:`~kincal.io.files.atomic_write`.
    """
    figures = dict(figures or {})
    folder = check_output_dir(output_dir, result.config, figures=tuple(figures))
    folder.mkdir(parents=True, exist_ok=True)
    timings = {label: float(res.run_time_s) for label, res in result.results.items()}
    contents = {
        "table3.csv": result.table3().to_csv(), "summary.csv": result.summary().to_csv(),
        "estimates.csv": result.estimates().to_csv(),
        "timings.json": json.dumps({"run_time_s": timings}, indent=2) + "\n",
        "metrics.json": json.dumps(result.metrics(), indent=2, sort_keys=True) + "\n",
    }
    with tempfile.TemporaryDirectory(prefix="kincal-figures-") as drawn:
        for stem, fig in figures.items():
            save_figure(fig, Path(drawn) / stem)
        contents.update((path.name, path.read_bytes()) for path in Path(drawn).iterdir())
    return [atomic_write(folder / name, data) for name, data in sorted(contents.items())]
