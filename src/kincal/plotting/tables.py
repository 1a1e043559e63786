"""Tables as the book shows them: human headers with units, sensible precision, a box that scrolls.

The library's tables keep machine names (``val_rms_vs_truth_mm``) and full precision, which is what
CSV files and code want.  :func:`readable` turns one into what a reader wants, without changing
the numbers: headers in words with the unit in brackets (``validation RMS vs truth [mm]``), floats
to four significant digits (``29.999999999999996`` reads ``30``), integers as integers, missing
values as a dash.
"""

from __future__ import annotations

import math
import re

import numpy as np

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


def number(value, digits: int = 4) -> str:
    """One cell as text: floats to ``digits`` significant digits, integers whole, missing values "–"."""
    if value is None:
        return "–"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if math.isnan(value):
            return "–"
        if math.isinf(value):
            return "∞" if value > 0 else "−∞"
        if value == int(value) and abs(value) < 1e7:
            return str(int(value))
        return f"{value:.{digits}g}"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "(" + ", ".join(number(v, digits) for v in np.asarray(value).ravel().tolist()) + ")"
    return str(value)


def readable(frame, *, digits: int = 4, caption: str | None = None, headers: dict | None = None,
             index: bool = True):
    """A pandas ``Styler`` of ``frame`` for the book: readable headers, ``digits`` significant digits.

    Parameters
    ----------
    frame : pandas.DataFrame or pandas.Series
        The table; a Series is shown as one column.  Its values are not changed.
    digits : int
        Significant digits of floats.
    caption : str, optional
        Table caption.
    headers : dict, optional
        ``{column name: header}`` overriding the automatic headers of :func:`header`.
    index : bool
        Show the index (``False`` hides it).

    Returns
    -------
    pandas.io.formats.style.Styler
        With the class ``kincal-table``; the book's output boxes scroll horizontally when a table is
        wider than the page.
    """
    import pandas as pd

    if isinstance(frame, pd.Series):
        frame = frame.to_frame()
    headers = headers or {}
    shown = frame.copy()
    shown.columns = [headers.get(c, header(c)) for c in frame.columns]
    shown.index = shown.index.set_names([headers.get(n, header(n)) if n is not None else None for n in shown.index.names])
    styler = shown.style.format(lambda v: number(v, digits)).set_table_attributes('class="kincal-table"')
    styler = styler.format_index(lambda v: number(v, digits) if isinstance(v, (float, np.floating)) else str(v), axis=0)
    if caption:
        styler = styler.set_caption(caption)
    if not index:
        styler = styler.hide(axis="index")
    return styler


def dh_table(robot):
    """The DH table of ``robot`` as the memoir prints Table 2: angles in degrees, lengths in mm.

    Parameters
    ----------
    robot : kincal.robot.Robot
        Modified DH (headers ``alpha_{i-1}``, ``a_{i-1}``) or standard DH (``alpha_i``, ``a_i``).

    Returns
    -------
    pandas.DataFrame
        One row per joint (index ``i`` from 1): twist [deg], length [mm], ``d_i`` [mm] and
        the θ offset [deg].
    """
    import pandas as pd

    from kincal.units import angle_factor

    deg = angle_factor("deg")
    cols = ["alpha_{i-1} (deg)", "a_{i-1} (mm)"] if robot.convention == "modified" else ["alpha_i (deg)", "a_i (mm)"]
    return pd.DataFrame({cols[0]: robot.dh[:, 0] / deg, cols[1]: robot.dh[:, 1], "d_i (mm)": robot.dh[:, 2],
                         "theta offset (deg)": robot.dh[:, 3] / deg},
                        index=pd.Index(range(1, robot.n_joints + 1), name="i"))
