"""The ``kincal`` command line.

Each subcommand module defines ``add_parser(subparsers)`` and the function that runs it, from the
one vocabulary and exit codes of :mod:`kincal.cli.arguments`; it imports the library inside its
functions (the command line's lazy loading: ``kincal --help`` or a usage error does not wait for
numpy, scipy, pandas or matplotlib).  Bad input (:class:`kincal.errors.InputError`) is one line,
exit 2; a :class:`~kincal.cli.arguments.CommandError` has its own exit code; any other exception
is an internal error, one line naming its type, exit 1 (``--debug``: the traceback).  A closed
pipe on stdout (``kincal ... | head``) ends the command quietly.  :func:`main` shows the library's
log on stderr for the run (INFO; ``-v`` DEBUG; ``-q`` warnings and errors, no progress bars).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys

from kincal import __version__
from kincal.cli.arguments import (EXIT_ALARM, EXIT_CHECK_FAILED, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK,
                                  EXIT_TERMINATED, EXIT_USAGE, OUTPUTS_HELP, CommandError, exit_codes_help,
                                  join_negative_values)
from kincal.errors import InputError, Terminated, raise_terminated
from kincal.progress import report_progress, tqdm_progress

#: Subcommand modules, in the order ``kincal --help`` lists them.
COMMANDS = ["fk", "reproduce", "simulate", "calibrate", "validate", "exercises", "study", "import_", "plan", "export",
            "compensate"]


__all__ = ["EXIT_ALARM", "EXIT_CHECK_FAILED", "EXIT_FAILURE", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_TERMINATED",
           "EXIT_USAGE", "CommandError", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="kincal",
        description="Kinematic calibration of serial arms with Kalman and particle filters "
        "(companion to a memoir on the Kawasaki RS10N).",
        epilog=OUTPUTS_HELP + "\n" + exit_codes_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"kincal {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback of an internal error (exit 1)")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="only warnings and errors on stderr, no progress bars")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="also debug messages on stderr")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"kincal.cli.{name}").add_parser(subparsers)
    return parser


class _CommandHandler(logging.StreamHandler):
    """``kincal CMD: [warning: |error: ]message`` on whatever :data:`sys.stderr` is when a message comes."""

    def __init__(self, command: str):
        super().__init__()
        self.command = command

    stream = property(lambda self: sys.stderr, lambda self, value: None)

    def format(self, record: logging.LogRecord) -> str:
        level = f"{record.levelname.lower()}: " if record.levelno >= logging.WARNING else ""
        return f"{self.command}: {level}{super().format(record)}"


def main(argv=None) -> int:
    """Entry point of the ``kincal`` script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    except SystemExit as exc:  # --help, --version (0) or a usage error argparse has printed (2)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    command = f"kincal {args.command}"
    quiet = args.quiet
    logger = logging.getLogger("kincal")  # the library's messages, shown for the run
    level, handler = logger.level, _CommandHandler(command)
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING if quiet else logging.DEBUG if args.verbose else logging.INFO)
    try:  # SIGTERM unwinds like Ctrl-C: staged folders are cleaned up, workers stopped
        previous = signal.signal(signal.SIGTERM, raise_terminated)
    except ValueError:  # not the main thread (tests): leave SIGTERM alone
        previous = None
    try:
        with report_progress(None if quiet else tqdm_progress()):  # bars only on a terminal
            return int(args.func(args) or EXIT_OK)
    except (CommandError, InputError) as exc:
        print(f"{command}: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", EXIT_USAGE)
    except BrokenPipeError:
        # The reader went away (``| head``): stop quietly; point stdout at /dev/null so the
        # interpreter's final flush does not complain again.
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return EXIT_OK
    except Terminated:
        print(f"{command}: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print(f"{command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # an internal error: say so, in one line unless --debug
        if args.debug:
            raise
        print(f"{command}: internal error: {type(exc).__name__}: {exc} "
              "(a bug in kincal; rerun with --debug for the traceback)", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)

