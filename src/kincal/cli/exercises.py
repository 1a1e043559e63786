"""``kincal exercises``: list the course exercises, check a student's notebook, grade a class."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from kincal.cli import EXIT_FAILURE, CommandError
from kincal.cli.arguments import (EXIT_CHECK_FAILED, add_jobs, add_seed, integer, memory_size, resolve_jobs,
                                  seconds)
from kincal.exercises.registry import NOTEBOOKS

#: Chapters that have exercises.
CHAPTERS = sorted(NOTEBOOKS)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "exercises",
        help="list the course exercises, or check a student notebook",
        description="Course exercises with automatic checks: 'list' the exercises, 'check' a student's notebook, "
        "'grade' a folder of notebooks (see 'kincal exercises ACTION --help').",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    listing = actions.add_parser("list", help="list the exercises")
    listing.add_argument("--chapter", type=int, choices=CHAPTERS, help="only this chapter")
    listing.set_defaults(func=run_list)
    checking = actions.add_parser(
        "check", help="check the functions of a student notebook or Python file",
        description="Execute a student notebook (cells tagged 'check' and 'open' excepted) or a Python file, in this "
        "process, and run the checker of every exercise it defines. Exit code 0 when all pass, 4 when an exercise "
        "fails (a wrong answer, not an error of the command), 2 for bad input (no such file, not a notebook).")
    checking.add_argument("files", nargs="+", type=Path, metavar="FILE", help=".ipynb notebook or .py file")
    checking.add_argument("--seed", type=integer(0, 2**63 - 1), metavar="S",
                          help="seed of the test inputs (a whole number from 0; default: the notebook's seed)")
    checking.set_defaults(func=run_check)
    grading = actions.add_parser(
        "grade", help="grade a folder of student notebooks (one per student) into a CSV grade sheet",
        description="Grade every notebook (*.ipynb, any case) of FOLDER, one per student (the student is the file "
        "name without its suffix); every other entry (a file that is not a notebook, a folder, a symbolic link, a "
        "FIFO) gets one row saying why it is not graded. Each notebook is first copied; only the copy's "
        "definitions (imports, functions, classes, constants of literals, numpy, math and scipy) are executed, "
        "never its other cells, in a process of its own: a time limit per exercise, a memory limit, files it "
        "writes capped at 1 MiB, and — with Landlock (Linux >= 5.13) — no access to any file but the Python "
        "installation and its own throw-away folder (the grader prints which isolation it uses; without Landlock "
        "a user and mount namespace makes the file system read-only where the kernel allows it, files staying "
        "readable, else the definitions run with your file permissions). The checkers and the reference solutions stay in the "
        "grading process and cannot be imported from a submission; an attempt is reported. Each exercise is "
        "checked at --seeds seeds. Writes one row per student and exercise (student, exercise, passed, "
        "diagnosis, seconds, kind, file, details) to --out and a per-exercise summary to --summary, and prints "
        "the summary. Exit code 0 when graded (even if students failed), 2 for bad input, 1 if the grader itself "
        "failed.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    grading.add_argument("folder", type=Path, metavar="FOLDER", help="folder holding the students' notebooks")
    grading.add_argument("--out", type=Path, required=True, help="grade sheet to write (CSV)")
    grading.add_argument("--summary", type=Path,
                         help="per-exercise summary to write (CSV); default: OUT with '-summary' before the suffix")
    grading.add_argument("--chapter", type=int, action="append", choices=CHAPTERS,
                         help="grade this chapter's exercises (repeatable); default: every chapter a notebook attempts")
    add_seed(grading, help="first seed of the test inputs (the same for every student)")
    grading.add_argument("--seeds", type=integer(1, 1000), default=3,
                         help="seeds each exercise is checked at (SEED, SEED+1, ...): a seed-lucky answer fails")
    grading.add_argument("--time-limit", type=seconds, default=60.0,
                         help="wall-clock limit of the student's code for each exercise, all seeds together [s]")
    grading.add_argument("--memory-limit", type=memory_size, default="2GiB",
                         help="address-space limit of each checking process (e.g. 1GiB, 512MiB); includes the "
                              "interpreter and numpy, about 0.3 GiB")
    add_jobs(grading, help="notebooks checked at once")
    grading.add_argument("--require-isolation", action="store_true",
                         help="refuse to grade (exit 2, or 1 if it fails later) unless the kernel offers Landlock, so "
                              "that no submission runs with your file permissions")
    grading.add_argument("--force", action="store_true", help="replace existing output files")
    grading.set_defaults(func=run_grade)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def run_list(args) -> int:
    from kincal.exercises import EXERCISES

    for exercise in EXERCISES.values():
        if args.chapter and exercise.chapter != args.chapter:
            continue
        print(f"{exercise.label:26s} ch{exercise.chapter}  exercises/{exercise.notebook:37s} "
              f"{exercise.function}  — {exercise.title}")
    return 0


def run_check(args) -> int:
    from kincal.exercises.notebook import check_file

    ok = True
    for path in args.files:
        if not path.is_file():
            raise CommandError(f"{path}: no such file")
        report = check_file(path, seed=args.seed)  # a SubmissionError (bad input) is exit 2
        print(report)
        if not report.results:
            print(f"{path}: no exercise functions found (expected one of the names 'kincal exercises list' shows)")
        ok = ok and report.passed
    return 0 if ok else EXIT_CHECK_FAILED


def run_grade(args) -> int:
    from kincal.exercises.grader import GradingError
    from kincal.exercises.grading import GRADE_COLUMNS, SUMMARY_COLUMNS, grade_folder, summarise, survey_folder, write_csv
    from kincal.exercises.sandbox import file_isolation
    from kincal.exercises.submission import format_bytes
    from kincal.io.output import check_output_file

    folder = args.folder
    if not folder.exists():
        raise CommandError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise CommandError(f"{folder}: not a folder (give the folder that holds the students' notebooks)")
    entries = survey_folder(folder)
    submissions = [path for path, refused in entries if refused is None]
    if not submissions:
        raise CommandError(f"{folder}: no notebooks (*.ipynb) to grade")
    if args.require_isolation and not file_isolation().startswith("Landlock"):
        raise CommandError(f"--require-isolation: file isolation is {file_isolation()}; grade in a throw-away "
                           "container or virtual machine instead, or without --require-isolation")
    jobs = resolve_jobs(args.jobs)
    memory_bytes = args.memory_limit
    out = args.out
    summary = args.summary or out.with_name(f"{out.stem}-summary{out.suffix or '.csv'}")
    inputs = {p.resolve() for p in submissions}
    for label, path in (("--out", out), ("--summary", summary)):
        if path.resolve() in inputs or (path.suffix == ".ipynb" and path.resolve().parent == folder.resolve()):
            raise CommandError(f"{label} {path} is one of the notebooks to grade; write the grades elsewhere")
        check_output_file(path, force=args.force, inputs=inputs, label=label)
    if out.resolve() == summary.resolve():
        raise CommandError(f"--out and --summary are the same file ({out})")

    refused = len(entries) - len(submissions)
    print(f"grading {len(submissions)} notebook(s) in {folder}"
          + (f" ({refused} other entr{'y' if refused == 1 else 'ies'} not graded, one row each)" if refused else "")
          + f" — seeds {args.seed}..{args.seed + args.seeds - 1}, {args.time_limit:g} s per exercise, "
          f"{format_bytes(memory_bytes)} per process, {jobs} at once; file isolation: {file_isolation()}")

    def progress(path, outcome):
        results = outcome["results"].values()
        state = (f"unreadable — {outcome['unreadable']}" if outcome["unreadable"] else
                 f"{sum(r['passed'] for r in results)} of {len(results)} checked exercise(s) pass")
        print(f"  {path.name}: {state}", flush=True)

    start = time.monotonic()
    try:
        rows = grade_folder(folder, chapters=args.chapter, seed=args.seed, seeds=args.seeds, time_limit=args.time_limit,
                            memory_bytes=memory_bytes, jobs=jobs, progress=progress,
                            require_isolation=args.require_isolation)
    except GradingError as exc:
        raise CommandError(str(exc), EXIT_FAILURE) from None
    elapsed = time.monotonic() - start
    table = summarise(rows)
    write_csv(out, rows, GRADE_COLUMNS)
    write_csv(summary, table, SUMMARY_COLUMNS)
    students = len({r.file for r in rows if r.kind != "refused"})
    print(f"\n{students} student(s), {len(rows)} row(s) in {elapsed:.1f} s. Per exercise:")
    width = max([len(r["exercise"]) for r in table] + [8])
    print(f"  {'exercise':{width}s}  passed  most common diagnosis among the failures")
    for r in table:
        common = f"{r['most_common_diagnosis']} ({r['most_common_count']})" if r["failed"] else "—"
        print(f"  {r['exercise']:{width}s}  {r['passed']:>2d}/{r['students']:<3d}  {common}")
    print(f"wrote {out} and {summary}")
    return 0
