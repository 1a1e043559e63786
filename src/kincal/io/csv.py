"""CSV through the standard :mod:`csv` module: one writer, and a reader whose errors name the line.

:func:`format_csv` and :func:`write_csv` (atomic) write floats as ``repr``, so they read back bit for bit;
:func:`rows` turns the :mod:`csv` module's errors (a cell longer than :data:`MAX_FIELD_CHARS` characters,
a NUL byte, an unterminated quote) into the caller's error type, naming the file, the line and the limit.
"""

from __future__ import annotations

import csv
import io

from kincal.io.files import InputFileError, atomic_write

__all__ = ["MAX_FIELD_CHARS", "format_csv", "rows", "write_csv"]

#: Longest cell of a CSV input [characters] (the :mod:`csv` module's own default limit).
MAX_FIELD_CHARS = csv.field_size_limit()


def format_csv(header, rows) -> str:
    """The CSV text of ``header`` (names) and ``rows`` (sequences of cells), ``\\n`` line ends."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buffer.getvalue()


def write_csv(path, header, rows):
    """Write :func:`format_csv` ``(header, rows)`` to ``path`` atomically; return ``path``."""
    atomic_write(path, format_csv(header, rows))
    return path


def rows(text_or_lines, where: str, *, first_line: int = 1, error: type = InputFileError, **fmt):
    """Iterate over the rows of CSV text (or an iterable of lines), naming the line of a malformed one.

    Parameters
    ----------
    text_or_lines : str or iterable of str
        The CSV content.
    where : str
        The file, for messages.
    first_line : int
        File line number of the first line given (for messages).
    error : type
        The exception raised for a malformed row (a reader's own, e.g. ``DatasetError``).
    **fmt
        Passed to :func:`csv.reader` (``delimiter``, ``skipinitialspace``, ...).

    Yields
    ------
    list of str
        The cells of each row.

    Raises
    ------
    error
        A cell longer than :data:`MAX_FIELD_CHARS` characters or another :mod:`csv` error.
    """
    source = io.StringIO(text_or_lines, newline="") if isinstance(text_or_lines, str) else text_or_lines
    reader = csv.reader(source, **fmt)
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            line = first_line + reader.line_num - 1
            if "field limit" in str(exc):
                raise error(f"{where}: line {line}: a cell is longer than {MAX_FIELD_CHARS:,} characters "
                                     "(kincal.io.csv.MAX_FIELD_CHARS)") from None
            raise error(f"{where}: line {line}: not readable as CSV ({exc})") from None
        yield row
