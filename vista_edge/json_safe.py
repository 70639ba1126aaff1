"""JSON that every parser accepts: NaN and infinities become null.

Python's `json.dumps` writes `NaN` and `Infinity`, which `JSON.parse` and most other readers
reject; a summary with no data (no pose sent, an empty run) must still load. NumPy values are
written as the numbers they hold, so a summary can carry them as they come.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def finite(value: Any) -> Any:
    """`value` as plain JSON data: NumPy scalars and arrays as Python numbers and lists, dict keys
    as strings, and every non-finite float (also inside dicts, lists, tuples) replaced by None."""
    if isinstance(value, np.generic | np.ndarray):
        value = value.tolist()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(key): finite(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [finite(item) for item in value]
    return value


def dumps(value: Any, *, indent: int | None = 2) -> str:
    """Strict JSON text of `value` (non-finite floats as null), newline-terminated."""
    return json.dumps(finite(value), indent=indent, allow_nan=False) + "\n"
