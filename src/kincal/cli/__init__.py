"""The ``kincal`` command line.

Each subcommand lives in its own module of this package, which defines
``add_parser(subparsers)`` (registering its arguments and ``func``) and the
function that runs it.  Exit codes: 0 success, 1 a computation or output
problem, 2 bad usage or bad input (argparse's convention).
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: Subcommand modules, in the order ``kincal --help`` lists them.
COMMANDS = [
    "fk",
    "reproduce",
    "simulate",
    "calibrate",
    "exercises",
    "study",
    "import_",
    "plan",
    "export",
    "compensate",
]

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


class CommandError(Exception):
    """A failure a subcommand reports as one clear line, with an exit code."""

    def __init__(self, message: str, exit_code: int = EXIT_USAGE):
        super().__init__(message)
        self.exit_code = exit_code


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    from kincal import __version__

    parser = argparse.ArgumentParser(
        prog="kincal",
        description="Kinematic calibration of serial arms with Kalman and particle filters "
        "(companion to a memoir on the Kawasaki RS10N).",
    )
    parser.add_argument("--version", action="version", version=f"kincal {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"kincal.cli.{name}").add_parser(subparsers)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``kincal`` script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args) or EXIT_OK)
    except CommandError as exc:
        print(f"kincal {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except (ValueError, KeyError, FileNotFoundError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"kincal {args.command}: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"kincal {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
