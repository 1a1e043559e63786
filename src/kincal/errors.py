"""Exception types shared by the library and the command line.

:class:`InputError` is the one type for "the input is wrong": a file, a
parameter or an option the user gave.  The command line reports it as one line
and exit code 2; any other exception is an internal error (exit 1).  It
subclasses :class:`ValueError`, so code that catches ``ValueError`` keeps
working.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: the message names the file, row, column, parameter or option at fault."""


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when the process receives SIGTERM (exit code 143)."""


def input_error_types() -> tuple[type[BaseException], ...]:
    """Every exception type that means bad input (exit 2), including older library types.

    The library's older error types (datasets, robot files, noise specs, registration,
    exercise notebooks) subclass :class:`ValueError` but not :class:`InputError`; they are
    listed here so that the command line maps them to exit 2 too.
    """
    import tomllib

    types: list[type[BaseException]] = [InputError, FileNotFoundError, NotADirectoryError,
                                        IsADirectoryError, tomllib.TOMLDecodeError]
    for module, name in (("kincal.dataset", "DatasetError"), ("kincal.robot", "RobotError"),
                         ("kincal.simulation.noise", "NoiseSpecError"),
                         ("kincal.registration", "RegistrationError"),
                         ("kincal.exercises.notebook", "NotebookError")):
        try:
            types.append(getattr(__import__(module, fromlist=[name]), name))
        except (ImportError, AttributeError):  # pragma: no cover - a module renamed
            pass
    return tuple(types)
