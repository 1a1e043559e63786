"""Tables as the book shows them: human headers with units, sensible precision, a box that scrolls.

The library's tables keep machine names (``val_rms_vs_truth_mm``) and full precision, for CSV
files and code; :func:`readable`, the one way the book shows a table, turns one into what a
reader wants without changing the numbers.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd

from kincal.units import DEG

#: Unit suffixes of column names and how a header shows them.
UNITS = {"mm": "mm", "um": "µm", "m": "m", "deg": "deg", "rad": "rad", "s": "s", "ms": "ms", "min": "min",
         "pct": "%", "mm2": "mm²"}
#: Words of column names that read better spelled out or capitalised.
WORDS = {"val": "validation", "ident": "identification", "rms": "RMS", "nis": "NIS", "ess": "ESS", "std": "σ",
         "n": "number of", "vs": "vs", "max": "max", "min": "min", "ekf": "EKF", "ukf": "UKF", "pf": "PF",
         "smc": "SMC", "lm": "LM", "lse": "LSE", "iqr": "IQR", "sigma": "σ", "cond": "condition number",
         "param": "parameter"}
#: Whole names that read better rewritten.
NAMES = {"n_identification": "identification poses", "n_validation": "validation poses", "n_poses": "poses",
         "n_particles": "particles", "n_steps": "steps"}


def header(name) -> str:
    """A column name in words, its unit in brackets: ``"val_rms_vs_truth_mm"`` → ``"validation RMS vs truth [mm]"``.

    Names that are not snake_case (already written for people, e.g. ``"run time [s]"``) are kept.
    Tuples (MultiIndex columns) are converted element by element and joined with a space.
    """
    if isinstance(name, tuple):
        return " ".join(header(part) for part in name if str(part))
    text = str(name)
    if text in NAMES:
        return NAMES[text]
    if not re.fullmatch(r"[a-z0-9]+(_[a-z0-9]+)+|[a-z]+", text):
        return text
    words = text.split("_")
    unit = ""
    if len(words) > 1 and words[-1] in UNITS:
        unit = f" [{UNITS[words.pop()]}]"
    spelled = [WORDS.get(word, word) for word in words]
    if spelled and spelled[0] == "number of" and len(spelled) == 1:
        spelled = ["n"]
    return " ".join(spelled) + unit


#: What a missing value (NaN, None) reads in a table; the table's note says why it is missing.
MISSING = "—"
#: The minus sign of a negative number in a table (U+2212: as wide as "+", never a hyphen).
MINUS = "\u2212"


def number(value, digits: int = 4, *, decimals: int | None = None) -> str:
    """One cell as text.

    Floats to ``digits`` significant digits (or ``decimals`` fixed decimals), whole floats and
    integers as integers (``2573.000000`` reads ``2573``), a negative zero as ``0``, negative numbers
    with a true minus sign, missing values (None, NaN) as :data:`MISSING`.
    """
    if value is None:
        return MISSING
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value)).replace("-", MINUS)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if math.isnan(value):
            return MISSING
        if math.isinf(value):
            return "∞" if value > 0 else MINUS + "∞"
        if decimals is not None:
            text = f"{value:.{decimals}f}"
        elif value == int(value) and abs(value) < 1e7:
            text = str(int(value))
        else:
            text = f"{value:.{digits}g}"
        if text.lstrip("-").strip("0.") == "":  # -0, -0.0000: rounded to zero
            text = text.lstrip("-")
        return text.replace("-", MINUS) if text.startswith("-") or "e-" in text else text
    if isinstance(value, (list, tuple, np.ndarray)):
        return "(" + ", ".join(number(v, digits, decimals=decimals) for v in np.asarray(value).ravel().tolist()) + ")"
    return str(value)


class Tables:
    """Several tables shown one under the other (a wide table split by :func:`readable`)."""

    def __init__(self, parts):
        self.parts = list(parts)

    def to_html(self) -> str:
        return '<div class="kincal-tables">' + "".join(part.to_html() for part in self.parts) + "</div>"

    _repr_html_ = to_html


def readable(frame, *, digits: int = 4, decimals: int | None = None, caption: str | None = None,
             headers: dict | None = None, index: bool | None = None, missing: str | None = None,
             split: int | None = None, repeat: int = 0):
    """A pandas ``Styler`` (class ``kincal-table``) of ``frame`` for the book.

    Headers in words with units (:func:`header`), numbers to ``digits`` significant digits (or
    ``decimals`` decimals) by :func:`number`, text left-aligned, missing values as "—" with the
    note ``missing`` (default "not applicable") under the table; a wide table scrolls in its box.

    Parameters
    ----------
    frame : pandas.DataFrame or pandas.Series
        The table (a Series is one column); its values are not changed.
    caption : str, optional
    headers : dict, optional
        ``{column name: header}`` overriding :func:`header`.
    index : bool, optional
        Show the index (default: unless it is a bare ``0..n-1`` range).
    split, repeat : int, optional
        Show a table of more than ``split`` columns as several :class:`Tables`, one under the
        other, each with the index and the first ``repeat`` columns.
    """
    if isinstance(frame, pd.Series):
        frame = frame.to_frame()
    if split is not None and frame.shape[1] - repeat > split:
        keep, rest = list(frame.columns[:repeat]), list(frame.columns[repeat:])
        chunks = [keep + rest[i:i + split] for i in range(0, len(rest), split)]
        return Tables(readable(frame[chunk], digits=digits, decimals=decimals, headers=headers, index=index,
                               missing=missing, caption=caption if k == len(chunks) - 1 else None)
                      for k, chunk in enumerate(chunks))
    if index is None:
        index = not (isinstance(frame.index, pd.RangeIndex) and frame.index.name is None)
    headers = headers or {}
    shown = frame.copy()
    if isinstance(shown.columns, pd.MultiIndex):
        shown.columns = pd.MultiIndex.from_tuples([tuple(headers.get(part, header(part)) for part in c) for c in frame.columns])
    else:
        shown.columns = [headers.get(c, header(c)) for c in frame.columns]
    shown.index = shown.index.set_names([headers.get(n, header(n)) if n is not None else None for n in shown.index.names])
    styler = shown.style.format(lambda v: number(v, digits, decimals=decimals)).set_table_attributes('class="kincal-table"')
    styler = styler.format_index(lambda v: number(v, digits) if isinstance(v, (float, np.floating))
                                 else header(v) if isinstance(v, str) else str(v), axis=0)  # row names in words too
    text_columns = [c for c, (_, column) in zip(shown.columns, frame.items())
                    if not pd.api.types.is_numeric_dtype(column) or pd.api.types.is_bool_dtype(column)
                    or not all(isinstance(v, (int, float, np.number, type(None))) for v in column)]
    if text_columns:
        styler = styler.set_properties(subset=text_columns, **{"text-align": "left", "white-space": "normal",
                                                               "min-width": "6em"})  # text wraps, numbers do not
    if frame.map(lambda v: v is None or (isinstance(v, float) and math.isnan(v))).to_numpy().any():
        caption = f"{caption + ' ' if caption else ''}({MISSING}: {missing or 'not applicable'})"
    if caption:
        styler = styler.set_caption(caption)
    if not index:
        styler = styler.hide(axis="index")
    return styler


def clean(array, decimals: int = 4):
    """``array`` rounded to ``decimals`` for printing, with no negative zero (``-0.``)."""
    return np.round(np.asarray(array, dtype=float), decimals) + 0.0


def dh_table(robot):
    """The DH table of ``robot`` as the memoir prints Table 2, one row per joint (index ``i`` from 1):
    twist [deg], length [mm] (headers ``αᵢ₋₁``, ``aᵢ₋₁`` in modified DH), ``d_i`` [mm], θ offset [deg]."""

    cols = ["αᵢ₋₁ [deg]", "aᵢ₋₁ [mm]"] if robot.convention == "modified" else ["αᵢ [deg]", "aᵢ [mm]"]
    return pd.DataFrame({cols[0]: robot.dh[:, 0] / DEG, cols[1]: robot.dh[:, 1], "dᵢ [mm]": robot.dh[:, 2],
                         "θᵢ offset [deg]": robot.dh[:, 3] / DEG},
                        index=pd.Index(range(1, robot.n_joints + 1), name="i"))
