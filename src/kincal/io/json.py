"""JSON of kincal's results: the one numpy-to-JSON converter, and JSON/TOML files read with limits.

:func:`to_jsonable` turns numpy scalars and arrays, tuples and paths inside nested
containers into plain Python, so ``json.dumps`` writes them; :func:`dumps` is that plus
``json.dumps``.  :func:`read_json` and :func:`read_toml` read a file through
:func:`kincal.io.files.read_input` (once, regular files only, size limited) and refuse a
document nested deeper than :data:`MAX_NESTING` levels, naming the file and the limit.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import PurePath

import numpy as np

from kincal.io.files import InputFileError, read_text

__all__ = ["MAX_NESTING", "dumps", "loads", "loads_toml", "nesting_depth", "read_json", "read_toml", "to_jsonable"]

#: Deepest nesting of arrays/objects (tables) accepted in a JSON or TOML input.  kincal's own files
#: nest at most 5 levels; the limit leaves room and keeps Python's recursion far away.
MAX_NESTING = 32


def to_jsonable(value, *, nonfinite: str = "text"):
    """Convert numpy scalars and arrays inside nested dicts, lists and tuples to plain Python.

    Parameters
    ----------
    value : object
        Nested dicts (keys become ``str``), lists, tuples, numpy arrays and scalars, paths
        (become ``str``).  Other objects are returned unchanged.
    nonfinite : {"text", "keep"}
        ``"text"`` turns NaN into ``None`` and ±inf into ``"inf"``/``"-inf"`` (strict JSON);
        ``"keep"`` leaves them as floats (for Python's ``json``, which writes ``NaN``).
    """
    if nonfinite not in ("text", "keep"):
        raise ValueError(f"nonfinite must be 'text' or 'keep', got {nonfinite!r}")
    return _convert(value, nonfinite == "text")


def _convert(value, text: bool):
    if isinstance(value, dict):
        return {str(k): _convert(v, text) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_convert(v, text) for v in value]
    if isinstance(value, np.ndarray):
        return _convert(value.tolist(), text)
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, PurePath):
        return str(value)
    if text and isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def dumps(value, **kwargs) -> str:
    """``json.dumps(to_jsonable(value), allow_nan=False, **kwargs)``: strict JSON (NaN as null, ±inf as text)."""
    return json.dumps(to_jsonable(value), allow_nan=False, **kwargs)


def nesting_depth(value) -> int:
    """Levels of nested lists/dicts in ``value`` (a scalar is 0, ``[]`` is 1); iterative, so any depth is safe."""
    depth, stack = 0, [(value, 1)]
    while stack:
        item, level = stack.pop()
        if isinstance(item, dict):
            children = item.values()
        elif isinstance(item, (list, tuple)):
            children = item
        else:
            continue
        depth = max(depth, level)
        stack.extend((child, level + 1) for child in children)
    return depth


def _parsed(parse, text: str, where: str, what: str):
    """``parse(text)``, refused (naming ``where``) when it nests deeper than :data:`MAX_NESTING` levels."""
    try:
        value = parse(text)
        deep = nesting_depth(value) > MAX_NESTING
    except RecursionError:
        deep = True
    if deep:
        raise InputFileError(f"{where}: {what} nests deeper than {MAX_NESTING} levels (kincal.io.json.MAX_NESTING)")
    return value


def loads(text: str, where: str, what: str = "JSON document"):
    """``json.loads`` with a named error: invalid JSON or nesting beyond :data:`MAX_NESTING`."""
    try:
        return _parsed(json.loads, text, where, what)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{where}: not valid JSON ({exc})") from None


def read_json(path, what: str = "JSON file"):
    """A JSON file read once (:func:`kincal.io.files.read_text`) and parsed with :func:`loads`."""
    return loads(read_text(path, what), str(path), what)


def loads_toml(text: str, where: str, what: str = "TOML document") -> dict:
    """``tomllib.loads`` with a named error: nesting beyond :data:`MAX_NESTING` (``TOMLDecodeError`` is kept)."""
    return _parsed(tomllib.loads, text, where, what)


def read_toml(path, what: str = "TOML file") -> dict:
    """A TOML file read once (:func:`kincal.io.files.read_text`) and parsed with :func:`loads_toml`."""
    return loads_toml(read_text(path, what), str(path), what)
