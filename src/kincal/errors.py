"""Exception types shared by the library and the command line.

:class:`InputError` is the one type for "the input is wrong": a file, a
parameter or an option the user gave.  Every bad-input error of the library
subclasses it (``DatasetError``, ``RobotError``, ``NoiseSpecError``,
``PlanError``, ...), so the command line catches it once and reports it as one
line and exit code 2; any other exception is an internal error (exit 1).  It
subclasses :class:`ValueError`, so code that catches ``ValueError`` keeps
working.
"""

from __future__ import annotations

import numbers


class InputError(ValueError):
    """Bad input: the message names the file, row, column, parameter or option at fault."""


class MissingFileError(InputError, FileNotFoundError):
    """An input file the user named does not exist (also a :class:`FileNotFoundError`)."""


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when the process receives SIGTERM (exit code 143)."""


def raise_terminated(signum, frame):
    """The SIGTERM handler that raises :class:`Terminated`, so SIGTERM unwinds like Ctrl-C."""
    raise Terminated


def check_integer(name: str, value, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int in ``[low, high]``; a named :class:`InputError` otherwise.

    The one integer check of kincal (method options, notebook parameters, the command line's
    integer arguments): ``True``, ``2.5``, ``"3"`` and ``1e9`` (a float) are refused, numpy
    integers are accepted.

    Parameters
    ----------
    name : str
        The parameter or option named in the message (``"n_particles"``, ``"--seed"``).
    value : object
        The value to check.
    low, high : int, optional
        Inclusive bounds (none by default).
    """
    span = (f" between {low:,} and {high:,}" if low is not None and high is not None else
            f" of at least {low:,}" if low is not None else f" of at most {high:,}" if high is not None else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} must be a whole number{span}, got {value!r}")
    value = int(value)
    if (low is not None and value < low) or (high is not None and value > high):
        raise InputError(f"{name} must be a whole number{span}, got {value:,}")
    return value
