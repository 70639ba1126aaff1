"""Strict JSON: non-finite floats become null, NumPy values become the numbers and lists they hold."""

from __future__ import annotations

import json

import numpy as np

from vista_edge import json_safe


def test_numpy_values_and_non_finite_floats_anywhere():
    value = {
        "array": np.array([1.5, np.nan, np.inf]),
        "scalar": np.float32(0.25),
        "count": np.int64(3),
        "flag": np.bool_(True),
        "nested": ({"x": -np.inf}, [float("nan"), 2.0]),
        7: np.float64(np.nan),
    }
    expected = {
        "array": [1.5, None, None],
        "scalar": 0.25,
        "count": 3,
        "flag": True,
        "nested": [{"x": None}, [None, 2.0]],
        "7": None,
    }
    assert json_safe.finite(value) == expected
    text = json_safe.dumps(value)
    assert text.endswith("\n") and json.loads(text) == expected
    assert json_safe.dumps(value, indent=None) == json.dumps(expected) + "\n"


def test_types_survive_as_json_types():
    out = json_safe.finite({"a": np.arange(3), "b": np.zeros((2, 2), np.float32)})
    assert type(out["a"][0]) is int and type(out["b"][0][0]) is float
