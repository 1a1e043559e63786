"""``kincal reproduce`` and ``kincal run-notebook``: the main job and single re-runs."""

from __future__ import annotations

import ast
import argparse
from pathlib import Path

from kincal.cli import CommandError, EXIT_FAILURE


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "reproduce",
        help="execute every chapter notebook with papermill and build the book",
        description="The main job. Executes every notebook in notebooks/ (plus the extra runs of "
        "notebooks/runs.toml) with papermill into a new run folder, regenerating the memoir's "
        "tables and figures, then builds the book (Jupyter Book 1, warnings as errors) from the "
        "executed notebooks. The run is written to DIR.partial and renamed to DIR at the end; "
        "runs/latest points to the newest run.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--out", type=Path, metavar="DIR", help="run folder (default: runs/run-<UTC timestamp>)")
    parser.add_argument("--only", metavar="NAME", action="append", help="execute only this run (repeatable)")
    parser.add_argument("--no-book", action="store_true", help="execute the notebooks but do not build the book")
    parser.add_argument("--force", action="store_true", help="replace DIR if it exists")
    parser.set_defaults(func=run_reproduce)

    single = subparsers.add_parser(
        "run-notebook",
        help="re-run one notebook with new parameters into a new output folder",
        description="Execute one chapter notebook with papermill, overriding parameters of its "
        "first cell (tagged 'parameters'), e.g. "
        "kincal run-notebook 04_rs10n_experiments -p seed 7 -p noise student-t:0.01:3. "
        "Values are Python literals (numbers, strings, lists); anything else is a string. "
        "Parameters are checked before anything executes. Outputs go to DIR/results/NAME, "
        "the executed notebook to DIR/notebooks/NAME.ipynb.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    single.add_argument("name", metavar="NAME", help="notebook name, with or without .ipynb (see notebooks/)")
    single.add_argument("-p", "--parameter", nargs=2, action="append", default=[], metavar=("KEY", "VALUE"),
                        help="set a parameter (repeatable)")
    single.add_argument("--out", type=Path, metavar="DIR", help="run folder (default: runs/run-<UTC timestamp>)")
    single.add_argument("--book", action="store_true", help="also build the book from this single run")
    single.add_argument("--force", action="store_true", help="replace DIR if it exists")
    single.set_defaults(func=run_single)


def parse_value(text: str):
    """A ``-p`` value: a Python literal if it parses as one, else the string itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def run_reproduce(args) -> int:
    from kincal.pipeline import PipelineError, reproduce

    try:
        reproduce(args.out, only=args.only, book=not args.no_book, force=args.force)
    except PipelineError as exc:
        raise CommandError(str(exc), EXIT_FAILURE) from None
    return 0


def run_single(args) -> int:
    from kincal.pipeline import PipelineError, planned_runs, reproduce

    name = args.name.removesuffix(".ipynb")
    names = [r.name for r in planned_runs()]
    if name not in names:
        raise CommandError(f"unknown notebook {args.name!r}; available: {', '.join(names)}")
    parameters = {key: parse_value(value) for key, value in args.parameter}
    try:
        reproduce(args.out, only=[name], extra_parameters={name: parameters}, book=args.book, force=args.force)
    except PipelineError as exc:
        raise CommandError(str(exc), EXIT_FAILURE) from None
    return 0
