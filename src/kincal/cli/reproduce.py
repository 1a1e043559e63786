"""``kincal reproduce`` and ``kincal run-notebook``: the main job and single re-runs."""

from __future__ import annotations

import ast
import re
import sys

from kincal.cli.arguments import EXIT_FAILURE, CommandError, add_command, add_jobs, add_output, parse_number, resolve_jobs
from kincal.errors import InputError

_EPILOG = """\
paths: --out and every path parameter (a name ending in _dir, _path or _file) are taken from the
folder you run the command in.

the book: --book (run-notebook) and reproduce --only build a complete book: the chapters not
executed are copied from the last complete run (runs/latest, or 'latest' beside --out) when it
executed the same notebook source with the same parameters, and executed again otherwise.
runs/latest is moved only to a complete run (every notebook and a built book).

output: DIR/index.html (open it: command line, parameters, links to tables and figures),
DIR/run.json, DIR/notebooks/NAME.ipynb, DIR/results/NAME/, DIR/book/_build/html/index.html.
A failed run is kept as DIR.failed, with the outputs of the notebooks that succeeded (a failing notebook does not
stop the others; every failure is reported by chapter).

parallel: --jobs N executes N notebooks at once, each in its own process with its own kernel, the
longest first (by the last complete run's times, else the notebooks' hints); without a terminal
progress bar when N > 1. The outputs do not depend on N.

bad input (exit 2): an unknown or repeated parameter, a wrong type, a value the notebook's
validator rejects, a refused --out; a notebook or the book that fails is exit 1.
"""


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers, "reproduce", run_reproduce, help="execute every chapter notebook with papermill and build the book",
        description="The main job. Executes every notebook in notebooks/ (plus the extra runs of notebooks/runs.toml) "
        "with papermill into a new run folder, regenerating the memoir's tables and figures, then builds the book "
        "(Jupyter Book 1, warnings as errors) from the executed notebooks.", epilog=_EPILOG)
    parser.add_argument("--only", metavar="NAME", action="append", help="execute only this run (repeatable)")
    parser.add_argument("--no-book", action="store_true", help="execute the notebooks but do not build the book")
    single = add_command(
        subparsers, "run-notebook", run_single, help="re-run one notebook with new parameters into a new output folder",
        description="Execute one chapter notebook with papermill, overriding parameters of its first cell (tagged "
        "'parameters'), e.g. kincal run-notebook 04_rs10n_experiments -p seed 7 -p noise student-t:0.01:3. Values "
        "are Python literals (numbers, strings, lists); anything else is a string. Parameters are checked before "
        "anything executes. Outputs go to DIR/results/NAME, the executed notebook to DIR/notebooks/NAME.ipynb.",
        epilog=_EPILOG)
    single.add_argument("name", metavar="NAME", help="notebook or runs.toml run name, with or without .ipynb")
    single.add_argument("-p", "--parameter", nargs=2, action="append", default=[], metavar=("KEY", "VALUE"),
                        help="set a parameter (repeatable, each KEY once)")
    single.add_argument("--book", action="store_true", help="also build the complete book of this run")
    for command in (parser, single):
        add_output(command, help="run folder (default: runs/run-<UTC timestamp>)", required=False)
        add_jobs(command, "notebooks executed at once, each in its own process; the outputs are the same for any N")


def parse_value(text: str, key: str = "VALUE"):
    """A ``-p`` value: a Python literal if it parses as one, else the string itself.

    A number is read as the command line's other numbers are (:func:`~kincal.cli.arguments.parse_number`):
    Python's ``1_0`` (ten) or a non-finite float is refused, naming the parameter.
    """
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return text
    if isinstance(value, (int, float, list, tuple)) and not isinstance(value, bool):
        unquoted = re.sub(r"'[^']*'|\"[^\"]*\"", "''", text)
        for number in re.findall(r"(?<![\w.])[0-9][0-9_]*(?:\.[0-9_]*)?(?:[eE][+-]?[0-9_]+)?", unquoted):
            parse_number(number, f"-p {key}")  # every number of the literal as written
    return value


def parse_parameters(pairs) -> dict:
    """``-p KEY VALUE`` pairs as a dict; a repeated KEY is an :class:`InputError` (exit 2)."""
    parameters: dict = {}
    for key, value in pairs:
        if key in parameters:
            raise InputError(f"-p {key} given twice ({parameters[key]!r} and {value!r}); give each parameter once")
        parameters[key] = parse_value(value, key)
    return parameters


def _run(args, **kwargs) -> int:
    from kincal.pipeline.plan import PipelineError, PipelineInputError
    from kincal.pipeline.run import reproduce

    try:
        out = reproduce(args.out, force=args.force, progress=not args.quiet, quiet=args.quiet,
                        command=["kincal", *sys.argv[1:]], jobs=resolve_jobs(args.jobs), **kwargs)
    except PipelineInputError:
        raise  # bad input: exit 2
    except PipelineError as exc:
        raise CommandError(str(exc), EXIT_FAILURE) from None
    print(out)
    return 0


def run_reproduce(args) -> int:
    return _run(args, only=args.only, book=not args.no_book)


def run_single(args) -> int:
    from kincal.pipeline.parameters import resolve_path_parameters
    from kincal.pipeline.plan import planned_runs

    name = args.name.removesuffix(".ipynb")
    names = [r.name for r in planned_runs()]
    if name not in names:
        raise InputError(f"unknown notebook {args.name!r}; available: {', '.join(names)}")
    parameters = resolve_path_parameters(parse_parameters(args.parameter))
    return _run(args, only=[name], extra_parameters={name: parameters}, book=args.book)
