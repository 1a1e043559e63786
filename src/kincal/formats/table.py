"""Tables of measurements (datasets, instrument exports, targets): rows and numbers with named errors.

Every reader of :mod:`kincal.formats` takes the same steps: :func:`kincal.io.csv.rows` (with the reader's
own error type), :func:`data_rows` (blank lines only at the end, one field per
header column), :func:`parse_numbers` (the strict syntax of :mod:`kincal.io.numbers`, finite values)
and :func:`library_units` (mm and rad, impossible magnitudes refused).  Each takes ``where`` (the file,
for messages) and ``error`` (the exception type raised).  Data rows are numbered from 1; data row ``r``
is file line ``r + 1``.  A reader that has the whole text takes its header with :func:`header_cells_of`,
tries :func:`fast_values` (numpy's C reader, for a clean file) and splits the cells only when it must
(:class:`LazyRows`).
"""

from __future__ import annotations

import difflib
import re

import numpy as np

from kincal.io.csv import rows as read_rows
from kincal.io.numbers import first_non_number

__all__ = ["LazyRows", "cell_ref", "check_finite", "data_rows", "fast_values", "header_cells_of", "library_units",
           "parse_numbers", "row_ref", "suggest"]

_HEADER = re.compile(r"(?:[^\S\n]*\n)*[^\n]*")  # blank lines, then the header line (up to its \n)


def row_ref(row: int) -> str:
    """``"data row R (file line R + 1)"``."""
    return f"data row {row} (file line {row + 1})"


def cell_ref(where: str, row: int, column: str) -> str:
    """``"FILE: data row R (file line R + 1), column 'NAME'"``."""
    return f"{where}: {row_ref(row)}, column {column!r}"


def suggest(name: str, known) -> str:
    """`` (did you mean 'X'?)`` for the closest of ``known`` (case-insensitive), or ``""``."""
    lower = {k.lower(): k for k in known}
    match = difflib.get_close_matches(name.lower(), list(lower), n=1, cutoff=0.6)
    return f" (did you mean {lower[match[0]]!r}?)" if match else ""


def data_rows(reader, width: int, where: str, error: type, *, trailing_delimiter: bool = False) -> list[list[str]]:
    """The rows after the header (``reader``), cells stripped; each must have ``width`` fields.

    A blank line is refused before the last data row; with ``trailing_delimiter`` one empty field
    after the last column is dropped (instrument exports end their lines with the delimiter).
    """
    rows: list = []
    for fields in reader:
        if not fields or (len(fields) == 1 and not fields[0].strip()):
            rows.append(None)  # blank line: allowed only at the end
            continue
        if trailing_delimiter and len(fields) == width + 1 and not fields[-1].strip():
            fields = fields[:-1]
        rows.append([f.strip() for f in fields])
    while rows and rows[-1] is None:
        rows.pop()
    if not rows:
        raise error(f"{where}: no data rows after the header")
    for r, row in enumerate(rows, start=1):
        if row is None:
            raise error(f"{where}: {row_ref(r)} is blank (blank lines are allowed only at the end)")
        if len(row) != width:
            raise error(f"{where}: {row_ref(r)} has {len(row)} fields but the header has {width} columns")
    return rows


def parse_numbers(rows, columns, names, where: str, error: type, *, decimal: str = ".") -> np.ndarray:
    """The cells of the file ``columns`` of ``rows`` as finite floats, shape (len(rows), len(columns)).

    ``names`` is the header (for messages); with ``decimal=","`` the cells use a decimal comma and
    a decimal point is refused.
    """
    table = [[row[k] for k in columns] for row in rows]
    for r, cells in enumerate(table, start=1):
        if decimal == ",":
            c = next((c for c, cell in enumerate(cells) if "." in cell), None)  # 1.5e0 too: a point, not a comma
            if c is not None:
                raise error(f"{cell_ref(where, r, names[columns[c]])}: {cells[c]!r} has a decimal point but the "
                            "mapping says decimal = ','")
            cells = table[r - 1] = [cell.replace(",", ".") for cell in cells]
        c = first_non_number(cells)
        if c is not None:
            raise error(f"{cell_ref(where, r, names[columns[c]])}: {rows[r - 1][columns[c]] or '<empty>'!r} is not "
                        "a number (digits 0-9, a decimal point, an optional exponent)")
    return check_finite(np.array(table, dtype=float).reshape(len(rows), len(columns)), rows, columns, names, where,
                        error)


def check_finite(values, rows, columns, names, where: str, error: type) -> np.ndarray:
    """``values`` (M, k) read from the file ``columns`` of ``rows``; ``error`` naming the first NaN or inf cell."""
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise error(f"{cell_ref(where, r + 1, names[columns[c]])}: {rows[r][columns[c]]!r} is not a finite number")
    return values


def library_units(values, rows, columns, names, blocks, where: str, error: type) -> dict:
    """Blocks of ``values`` (M, k) in library units (mm, rad), refusing impossible values.

    ``columns`` gives the file column of each column of ``values`` (for messages, with ``rows`` and
    ``names``).  Each block is ``(key, part, factor, bound, why)``: ``part`` the columns of ``values``,
    ``factor`` (scalar or per column) to library units, ``bound`` the largest magnitude possible in
    library units, ``why`` (a string, or one per column) completes "VALUE is impossible …".  A key
    ending in ``_std`` must also be positive.  Returns ``{key: ndarray (M, len(part))}``.
    """
    out = {}
    for key, part, factor, bound, why in blocks:
        block = values[:, part] * factor if np.any(np.asarray(factor) != 1.0) else values[:, part].copy()
        nonpositive = (block <= 0) if key.endswith("_std") else np.zeros(block.shape, bool)
        bad = (np.abs(block) > bound) | nonpositive
        if bad.any():
            r, c = np.argwhere(bad)[0]
            k = columns[part[c]]
            reason = ("a standard deviation must be positive" if nonpositive[r, c]
                      else "impossible " + (why if isinstance(why, str) else why[c]))
            raise error(f"{cell_ref(where, r + 1, names[k])}: {rows[r][k]} is {reason}")
        out[key] = block
    return out


# ---------------------------------------------------------------------------
# A CSV text: its header, and the fast path (numpy's C reader for a clean file)
# ---------------------------------------------------------------------------

def header_cells_of(text: str, where: str, error: type) -> list[str]:
    """The cells of the header line of a CSV text (blank lines before it allowed), ``[]`` for none."""
    return next(read_rows([text[:_header_end(text)].strip("\r\n")], where, error=error, skipinitialspace=True), [])


def fast_values(text: str, width: int) -> np.ndarray | None:
    """All data rows as floats (M, width) by :func:`numpy.loadtxt`, or None to take the checking path.

    Only a file without quotes whose lines (blank ones inside included) all hold ``width`` numbers
    is read here, every value to the same double as ``float``; anything else goes to the row-by-row
    reader, which names the culprit.
    """
    end = len(text.rstrip())
    if '"' in text:
        return None
    skip = _header_line(text)
    n_rows = text.count("\n", 0, end) + 1 - skip
    if n_rows <= 0:
        return None
    try:  # the text already read, never the file again (it may have changed since)
        values = np.loadtxt(_lines(text), delimiter=",", skiprows=skip, ndmin=2, dtype=float, comments=None)
    except (ValueError, UnicodeDecodeError):
        return None
    return values if values.shape == (n_rows, width) else None


def _lines(text: str, chunk: int = 1 << 20):
    """The lines of ``text`` (``\\n`` or ``\\r\\n`` ends), split a chunk at a time so memory stays bounded."""
    start, n = 0, len(text)
    while start < n:
        end = text.find("\n", min(start + chunk, n))
        end = n if end < 0 else end + 1
        yield from text[start:end].replace("\r\n", "\n").split("\n")[: -1 if text[end - 1] == "\n" else None]
        start = end


def _header_end(text: str) -> int:
    """Index just after the header line (blank lines before it allowed)."""
    return _HEADER.match(text).end()


def _header_line(text: str) -> int:
    """Number of lines up to and including the header (blank lines before it allowed)."""
    return text.count("\n", 0, _header_end(text)) + 1


class LazyRows:
    """The data rows' cells of a CSV text (checked by :func:`data_rows`, errors raised as ``error``),
    split from the text only when first needed: by the checking path, or by a message after the fast path."""

    def __init__(self, text: str, width: int, where: str, error: type):
        self._args, self._rows = (text, width, where, error), None

    def all(self) -> list[list[str]]:
        if self._rows is None:
            text, width, where, error = self._args
            reader = read_rows(text[_header_end(text):], where, error=error, first_line=_header_line(text),
                               skipinitialspace=True)
            next(reader, None)  # the rest of the header line (its line end)
            self._rows = data_rows(reader, width, where, error)
        return self._rows

    def __getitem__(self, r: int) -> list[str]:
        return self.all()[r]
