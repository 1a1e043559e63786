"""``kincal exercises``: list the course exercises and check a student's notebook."""

from __future__ import annotations

import argparse
from pathlib import Path

from kincal.cli import EXIT_FAILURE, CommandError


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "exercises",
        help="list the course exercises, or check a student notebook",
        description="Course exercises with automatic checks. 'kincal exercises list' shows every exercise, "
        "its student notebook and the function to write; 'kincal exercises check FILE' executes a student "
        "notebook (cells tagged 'check' and 'open' excepted) or a Python file, and runs the checker of every "
        "exercise it defines. Exit code 0 when all pass, 1 otherwise.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    listing = actions.add_parser("list", help="list the exercises")
    listing.add_argument("--chapter", type=int, choices=[1, 2, 3, 4], help="only this chapter")
    listing.set_defaults(func=run_list)
    checking = actions.add_parser("check", help="check the functions of a student notebook or Python file")
    checking.add_argument("files", nargs="+", type=Path, metavar="FILE", help=".ipynb notebook or .py file")
    checking.add_argument("--seed", type=int, help="seed of the test inputs (default: the notebook's seed)")
    checking.set_defaults(func=run_check)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def run_list(args) -> int:
    from kincal.exercises import EXERCISES

    for exercise in EXERCISES.values():
        if args.chapter and exercise.chapter != args.chapter:
            continue
        print(f"{exercise.label:26s} ch{exercise.chapter}  exercises/{exercise.notebook:32s} "
              f"{exercise.function}  — {exercise.title}")
    return 0


def run_check(args) -> int:
    from kincal.exercises.notebook import NotebookError, check_file

    ok = True
    for path in args.files:
        if not path.is_file():
            raise CommandError(f"{path}: no such file")
        try:
            report = check_file(path, seed=args.seed)
        except NotebookError as exc:
            raise CommandError(str(exc)) from None
        print(report)
        if not report.results:
            print(f"{path}: no exercise functions found (expected one of the names 'kincal exercises list' shows)")
        ok = ok and report.passed
    return 0 if ok else EXIT_FAILURE
