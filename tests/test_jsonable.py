"""Plain-Python conversion of nested results (kincal.jsonable)."""

import json
import math

import numpy as np
import pytest

from kincal.jsonable import to_jsonable


def test_numpy_inside_nested_containers_becomes_plain_python():
    value = {1: np.float64(2.5), "a": (np.arange(3), [np.int64(4)]), "b": np.array([[1.0, 2.0]])}
    out = to_jsonable(value)
    assert out == {"1": 2.5, "a": [[0, 1, 2], [4]], "b": [[1.0, 2.0]]}
    assert type(out["1"]) is float and type(out["a"][1][0]) is int
    json.dumps(out, allow_nan=False)


def test_nonfinite_floats_as_text_or_kept():
    value = [np.nan, np.float64(np.inf), -math.inf, 1.0]
    assert to_jsonable(value) == [None, "inf", "-inf", 1.0]
    kept = to_jsonable(value, nonfinite="keep")
    assert math.isnan(kept[0]) and kept[1:] == [math.inf, -math.inf, 1.0]
    with pytest.raises(ValueError, match="nonfinite"):
        to_jsonable(value, nonfinite="drop")
