"""The command line's one vocabulary: exit codes, ROBOT, numbers, lists, seeds, jobs, units, outputs.

Every subcommand builds its parser and its arguments from this module, so the same thing is
spelt, parsed and checked the same way in every command (``ROBOT``: a built-in name wins over a
file or folder of the same name; write ``./ur5`` for the file).  A type function raises
:class:`argparse.ArgumentTypeError`, which argparse reports with the option's name (exit 2);
checks that need more than one argument raise :class:`kincal.errors.InputError` (also exit 2).
"""

from __future__ import annotations

import argparse
import errno
import json
import logging
import math
import os
import re
import sys
import textwrap
import warnings
from contextlib import contextmanager
from pathlib import Path

from kincal.errors import InputError, check_integer
from kincal.formats.builtin import builtin_robot_names
from kincal.io.numbers import INTEGER, NUMBER
from kincal.io.output import check_output_folder, staged_folder

logger = logging.getLogger("kincal.cli")

# ---------------------------------------------------------------- exit codes: the one list

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_ALARM = 3
EXIT_CHECK_FAILED = 4
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143

#: Every exit code of ``kincal``, with its meaning (``kincal --help`` and the README list them).
EXIT_CODES = {
    EXIT_OK: "success",
    EXIT_FAILURE: "a computation failed (no valid configuration, a method or notebook failed), the output "
                  "could not be written, or an internal error (a bug: one line, --debug for the traceback)",
    EXIT_USAGE: "bad input: an option, argument, robot, file or parameter, or an output folder that cannot be written "
                "where it was asked for (the message names it)",
    EXIT_ALARM: "calibrate --strict: the result raised at least one alarm (the output is written all the same)",
    EXIT_CHECK_FAILED: "exercises check: at least one exercise check failed",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C): nothing half-written is left",
    EXIT_TERMINATED: "terminated (SIGTERM): as for an interruption",
}


#: What every ``--out`` means (``kincal --help``).
OUTPUTS_HELP = """\
outputs: every --out is built in a hidden folder (or file) beside it and renamed into place when
complete, so an interrupted command leaves nothing half-written; an existing output is replaced
only with --force, once the new one is complete, and only if kincal made it. An output may not be
the current folder, nor be, contain or lie inside an input or the repository's sources
(notebooks/, src/, book/, data/, tests/...). Inputs are only read.
"""

#: The exit codes of a command that can neither raise an alarm nor fail a check, and of one that can alarm.
COMMAND_CODES = (EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_TERMINATED)
ALARM_CODES = (EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_ALARM, EXIT_INTERRUPTED, EXIT_TERMINATED)


class CommandError(Exception):
    """A failure a subcommand reports as one clear line, with its exit code (bad input is InputError)."""

    def __init__(self, message: str, exit_code: int = EXIT_USAGE):
        super().__init__(message)
        self.exit_code = exit_code


def exit_codes_help(*codes: int) -> str:
    """The ``exit codes:`` section of a command's help, for ``codes`` (default: every code)."""
    lines = ["exit codes:"]
    for code in codes or EXIT_CODES:
        lines += textwrap.wrap(EXIT_CODES[code], width=92, initial_indent=f"  {code:<4d} ", subsequent_indent=" " * 7)
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- numbers

def parse_number(text: str, name: str) -> float:
    """``text`` as a finite float, or an :class:`InputError` naming ``name``.

    Strict: optional sign, ASCII digits, one decimal point, optional exponent.  ``17_97.06``,
    ``١٢`` (Arabic-Indic), ``１２`` (full-width), ``0x10``, ``nan``, ``inf`` and values that
    overflow (``1e999``) are refused; Python's :func:`float` accepts all but the last two.
    """
    s = str(text).strip()
    if not NUMBER.fullmatch(s):
        if s.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            raise InputError(f"{name} must be a finite number, got {text!r}")
        raise InputError(f"{name} must be a number (digits 0-9, a decimal point, an optional exponent), "
                         f"got {text!r}")
    value = float(s)
    if not math.isfinite(value):
        raise InputError(f"{name} must be a finite number, got {text!r} (too large)")
    return value


def _argparse_type(function, name: str):
    """A type function for argparse: ``function(text)``, its :class:`InputError` as an ArgumentTypeError."""
    def convert(text):
        try:
            return function(text)
        except InputError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = name
    return convert


def integer(low: int | None = None, high: int | None = None):
    """An argparse type: a whole number in ``[low, high]`` (ASCII digits, optional sign)."""
    def convert(text):
        s = str(text).strip()
        return check_integer("the value", int(s) if INTEGER.fullmatch(s) else text, low, high)

    return _argparse_type(convert, "integer")


#: Option strings whose value is a comma list of numbers (see :func:`join_negative_values`).
_LIST_OPTIONS: set[str] = set()


def parse_number_list(text: str, n: int | None = None) -> list[float]:
    """``"X,Y,Z"`` as a list of finite floats (``n`` of them if given; one trailing comma allowed)."""
    parts = [p.strip() for p in str(text).split(",")]
    if n is not None and len(parts) == n + 1 and not parts[-1]:
        parts = parts[:-1]
    for k, part in enumerate(parts):
        if not part:
            raise InputError(f"value {k + 1} of {text!r} is empty (give every value a number)")
    values = [parse_number(p, f"value {k + 1} of {text!r}") for k, p in enumerate(parts)]
    if n is not None and len(values) != n:
        raise InputError(f"must be {n} comma-separated numbers, got {len(values)} in {text!r}")
    return values


def add_number_list(parser, *flags: str, n: int | None = None, **kwargs):
    """Add an option whose value is a comma list of finite numbers (``n`` of them); a leading minus sign is fine."""
    _LIST_OPTIONS.update(flags)
    return parser.add_argument(*flags, type=_argparse_type(lambda text: parse_number_list(text, n), "number list"),
                               **kwargs)


#: The global options that may also be written after the command (``kincal calibrate ... -q``).
GLOBAL_FLAGS = ("-q", "--quiet", "-v", "-vv", "--verbose")


def join_negative_values(argv: list[str]) -> list[str]:
    """The command line as argparse should see it: comma lists joined, global flags first.

    ``["--joints", "-20,-50"]`` becomes ``["--joints=-20,-50"]`` for the comma-list options:
    argparse takes a value starting with ``-`` for an option unless it is a single negative
    number, and joining the option and its value with ``=`` is argparse's own way round it.
    ``-q/--quiet`` and ``-v/--verbose`` are options of ``kincal`` itself, defined once; written
    after the command they are moved before it.
    """
    out: list[str] = []
    flags: list[str] = []
    k = 0
    while k < len(argv):
        token = argv[k]
        if token == "--":
            out += argv[k:]
            break
        if token in _LIST_OPTIONS and k + 1 < len(argv) and re.match(r"-[0-9.]", argv[k + 1]):
            out.append(f"{token}={argv[k + 1]}")
            k += 2
            continue
        (flags if token in GLOBAL_FLAGS else out).append(token)
        k += 1
    return flags + out


_MEMORY_UNITS = {"": 1, "b": 1, "k": 1024, "kib": 1024, "kb": 1000, "m": 1024**2, "mib": 1024**2, "mb": 1000**2,
                 "g": 1024**3, "gib": 1024**3, "gb": 1000**3, "t": 1024**4, "tib": 1024**4, "tb": 1000**4}


def parse_memory(text: str, name: str = "--memory-limit", low: int = 64 * 1024**2) -> int:
    """``"2GiB"``, ``"512MiB"``, ``"1500MB"`` or a number of bytes → bytes, at least ``low``.

    ``low`` (64 MiB by default) is below what an interpreter with numpy needs, so a limit under it
    would fail every check; it is refused here with the number.
    """
    s = str(text).strip()
    m = re.fullmatch(r"([0-9.eE+-]+)\s*([A-Za-z]*)", s)
    if not m or m.group(2).lower() not in _MEMORY_UNITS:
        raise InputError(f"{name} must be a size such as 2GiB, 512MiB or 1500MB, got {text!r}")
    size = parse_number(m.group(1), name) * _MEMORY_UNITS[m.group(2).lower()]
    if not size < 2**63:  # an address-space limit is a signed 64-bit count of bytes
        raise InputError(f"{name} must be below 2^63 bytes (8 EiB), got {text!r}")
    if size < low:
        raise InputError(f"{name} must be at least {low // 1024**2} MiB (the interpreter and numpy alone need "
                         f"more), got {text!r}")
    return int(size)


def _seconds(text: str) -> float:
    value = parse_number(text, "the value")
    if not 0.0 < value <= 86_400.0:
        raise InputError(f"must be a finite number in (0, 86400], got {text!r}")
    return value


#: argparse types for ``kincal exercises grade``: ``--time-limit`` seconds (finite, positive, at most a day)
#: and ``--memory-limit`` bytes.
seconds = _argparse_type(_seconds, "number")
memory_size = _argparse_type(parse_memory, "size")


def _groups(text: str) -> tuple[str, ...]:
    from kincal.calibration.selection import parse_groups

    try:
        return parse_groups(text)
    except ValueError as exc:
        raise InputError(str(exc)) from None


#: argparse type of ``--identify GROUPS`` (calibrate, plan): the group names, in model order.
groups = _argparse_type(_groups, "groups")


def _noise(text: str):
    from kincal.simulation.noise import parse_noise

    return parse_noise(text)


#: argparse type of ``--noise SPEC`` (simulate, plan): a :class:`kincal.simulation.noise.NoiseModel`.
noise_spec = _argparse_type(_noise, "noise spec")


def add_identify(parser, help: str):
    """``--identify GROUPS`` (calibrate, plan): the parameter groups, default ``dh,smr,base``."""
    return parser.add_argument("--identify", type=groups, default=("dh", "smr", "base"), metavar="GROUPS",
                               help=f"{help} (default dh,smr,base)")


# ---------------------------------------------------------------- the shared arguments

#: The robots shipped with kincal (:mod:`kincal.formats.builtin` loads neither numpy nor scipy).
BUILTIN_ROBOTS = tuple(builtin_robot_names())
ROBOT_HELP = f"built-in robot name ({', '.join(BUILTIN_ROBOTS)}), robot file (TOML) or URDF"


def add_command(subparsers, name: str, func, *, help: str, description: str, epilog: str = "",
                codes=COMMAND_CODES) -> argparse.ArgumentParser:
    """A subcommand's parser, running ``func(args)``: its description wrapped, its epilog (kept as written), its exit codes."""
    parser = subparsers.add_parser(name, help=help, description=textwrap.fill(description, width=92),
                                   epilog=(epilog + "\n" if epilog else "") + exit_codes_help(*codes),
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.set_defaults(func=func)
    return parser


def strict_exit(args, alarms) -> int:
    """``--strict``: :data:`EXIT_ALARM` (said on stderr) when the result raised ``alarms``; else :data:`EXIT_OK`."""
    if not (args.strict and alarms):
        return EXIT_OK
    print(f"kincal {args.command}: --strict: {len(alarms)} alarm(s), exit code {EXIT_ALARM}", file=sys.stderr)
    return EXIT_ALARM


def add_robot(parser, dest: str = "robot", metavar: str = "ROBOT", help: str = ROBOT_HELP):
    """The positional ROBOT argument."""
    return parser.add_argument(dest, metavar=metavar, help=help)


def robot_inputs(*robots) -> list:
    """The files among ROBOT arguments (a built-in name reads no file), as :class:`~pathlib.Path`."""
    return [Path(r) for r in robots if r is not None and str(r).lower() not in BUILTIN_ROBOTS and Path(r).exists()]


def add_seed(parser, help: str = "seed of the random generator"):
    """``--seed S``: a whole number from 0, default 0."""
    return parser.add_argument("--seed", type=integer(0, 2**63 - 1), default=0, metavar="S",
                               help=f"{help} (a whole number from 0; default 0)")


def add_jobs(parser, help: str = "processes at once"):
    """``--jobs N``: a whole number from 1, or 0 (the default) for one per CPU core."""
    return parser.add_argument("--jobs", type=integer(0, 4096), default=0, metavar="N",
                               help=f"{help} (default 0: one per CPU core)")


def resolve_jobs(jobs: int) -> int:
    """``--jobs`` as a number of processes: 0 is the number of CPU cores."""
    return jobs if jobs else (os.cpu_count() or 1)


def add_angle_unit(parser, help: str = "unit of the joint angles"):
    """``--angle-unit deg|rad``: default deg."""
    return parser.add_argument("--angle-unit", choices=("deg", "rad"), default="deg",
                               help=f"{help} (default deg; mm for prismatic joints in both)")


def add_output(parser, metavar: str = "DIR", help: str = "output folder", *, required: bool = True):
    """``--out DIR`` and ``--force``: a new output, replaced only with ``--force`` and only once complete."""
    parser.add_argument("--out", type=Path, required=required, metavar=metavar, help=help)
    parser.add_argument("--force", action="store_true", help=f"replace {metavar} if it exists (once the new one is complete)")


@contextmanager
def output_folder(args, inputs=()):
    """The folder ``--out`` becomes (:func:`kincal.io.output.staged_folder`), from the block's writes.

    An output folder that cannot be written there (no permission, a file in its path, a read-only
    file system) is bad input, exit 2; any other write failure (a full disk) is exit 1; both name it.
    """
    try:
        with staged_folder(args.out, force=args.force, inputs=inputs) as tmp:
            yield tmp
    except OSError as exc:
        bad_place = isinstance(exc, (PermissionError, NotADirectoryError, FileExistsError)) or exc.errno == errno.EROFS
        raise CommandError(f"cannot write the output folder {args.out}: {exc.strerror or exc} ({exc.filename})",
                           EXIT_USAGE if bad_place else EXIT_FAILURE) from None


def check_output(args, inputs=()) -> None:
    """The output-folder policy for ``--out``, before any computation (:func:`kincal.io.output.check_output_folder`)."""
    check_output_folder(args.out, force=args.force, inputs=inputs)


@contextmanager
def warnings_logged(category=Warning):
    """Warnings of ``category`` raised in the block, logged as one line each (``kincal CMD: warning: ...``)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", category)
        yield
    for warning in caught:
        logger.warning("%s", warning.message)


def check_same_robot(robot, *datasets) -> None:
    """Refuse a dataset whose sidecar names another robot (an :class:`InputError`)."""
    for data in datasets:
        if data is not None and data.robot and data.robot != robot.name:
            raise InputError(f"dataset {data.source} was measured on {data.robot!r}, not on {robot.name!r} "
                             "(robot names must match; edit the sidecar's \"robot\" if it is the same arm)")


def joint_unit_names(joint_types) -> list[str]:
    """The unit of each joint as the command line writes it: ``deg`` (revolute) or ``mm`` (prismatic)."""
    return ["deg" if t == "R" else "mm" for t in joint_types]


def joints_in_degrees(values, joint_types):
    """Joint values (..., n) [rad, mm] in the command line's units: degrees for revolute joints, mm otherwise."""
    import numpy as np

    return np.where(np.array([t == "R" for t in joint_types]), np.degrees(values), values)


def parse_options(items) -> dict:
    """``-o KEY=VALUE`` items → dict; a value is JSON when it parses, else a string.

    A repeated KEY, a KEY that is not a name, or a value nested deeper than 32 levels is an
    :class:`InputError` naming the item.
    """
    options: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key.isidentifier():
            raise InputError(f"-o must be KEY=VALUE, got {item!r}")
        if key in options:
            raise InputError(f"-o {key} given twice; give each option once")
        if _nesting(value) > 32:
            raise InputError(f"-o {key}: the value is nested more than 32 levels deep")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        if isinstance(parsed, float) and not math.isfinite(parsed):  # json reads NaN, Infinity
            raise InputError(f"-o {key} must be finite, got {value!r}")
        options[key] = parsed
    return options


def _nesting(text: str) -> int:
    depth = deepest = 0
    for char in text:
        if char in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif char in "]}":
            depth -= 1
    return deepest
