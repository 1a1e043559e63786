"""Numbers as text: the one strict syntax of every number kincal reads from a file or a command line.

Python's :func:`float` (and numpy's string conversion) accept more than a measurement file or an
option should hold: ``17_97.06`` (digit grouping), ``١٢`` (Arabic-Indic digits), ``１２``
(full-width digits).  A number here is an optional sign, ASCII digits with at most one decimal
point, and an optional exponent; ``nan`` and ``inf`` are recognised as numbers so that the
caller's finiteness check can name them as such.
"""

from __future__ import annotations

import re

__all__ = ["INTEGER", "NUMBER", "first_non_number", "is_number_text"]

#: A finite number: sign, ASCII digits, one decimal point, an optional exponent.
NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
#: A whole number: sign and ASCII digits.
INTEGER = re.compile(r"[+-]?[0-9]+")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


def is_number_text(text: str) -> bool:
    """Whether ``text`` (stripped) is a number in the strict syntax, ``nan`` or ``inf`` included."""
    s = text.strip()
    return bool(NUMBER.fullmatch(s) or _NON_FINITE.fullmatch(s))


def first_non_number(cells) -> int | None:
    """Index of the first cell of ``cells`` (strings) that is not a number in the strict syntax, or None."""
    return next((i for i, cell in enumerate(cells) if not is_number_text(cell)), None)
