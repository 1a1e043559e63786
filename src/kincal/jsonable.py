"""Plain-Python copies of nested results, ready for ``json.dump``."""

from __future__ import annotations

import math

import numpy as np


def to_jsonable(value, *, nonfinite: str = "text"):
    """Convert numpy scalars and arrays inside nested dicts, lists and tuples to plain Python.

    Parameters
    ----------
    value : object
        Nested dicts (keys become ``str``), lists, tuples, numpy arrays and scalars.
    nonfinite : {"text", "keep"}
        ``"text"`` turns NaN into ``None`` and ±inf into ``"inf"``/``"-inf"`` (strict JSON);
        ``"keep"`` leaves them as floats (for Python's ``json``, which writes ``NaN``).
    """
    if nonfinite not in ("text", "keep"):
        raise ValueError(f"nonfinite must be 'text' or 'keep', got {nonfinite!r}")
    if isinstance(value, dict):
        return {str(k): to_jsonable(v, nonfinite=nonfinite) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v, nonfinite=nonfinite) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist(), nonfinite=nonfinite)
    if isinstance(value, np.generic):
        value = value.item()
    if nonfinite == "text" and isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value
