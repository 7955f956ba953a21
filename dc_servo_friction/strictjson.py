"""Strict JSON: every document the package writes has no NaN or Infinity (strict parsers reject them).

A value that is unknown or undefined (a ratio against a zero error, a statistic of no samples) is written
as ``null``. The nodes' timing report, ``dc-servo analyze --json``, ``simulate --json`` and the sweep
summary all go through :func:`dumps`.
"""

from __future__ import annotations

import json
import math
from typing import Any


def strict(value: Any) -> Any:
    """A copy of plain JSON data with every non-finite float (NaN, +-inf) replaced by None, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    return value


def dumps(value: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`strict` ``(value)``; refuses a non-finite number that survives (e.g. numpy's)."""
    return json.dumps(strict(value), allow_nan=False, **kwargs)
