"""Standard JSON output: no ``NaN`` or ``Infinity``, numpy numbers as plain numbers.

Python's ``json`` writes ``NaN`` and ``Infinity``, which are not JSON (RFC 8259) and which
strict parsers (JavaScript's ``JSON.parse``, ``jq``) reject. Every document the workbench
prints or writes goes through :func:`dumps`: a non-finite number becomes ``null`` (the
producer states the reason in a neighbouring key where it matters, e.g. a delay margin's
``"reason"``).

Examples
--------
>>> dumps({"margin": float("inf"), "values": [1.0, float("nan")]})
'{"margin": null, "values": [1.0, null]}'
"""

from __future__ import annotations

import json
import math
import numbers

__all__ = ["dumps", "standard"]


def standard(value):
    """``value`` with non-finite floats replaced by ``None`` and numpy scalars and arrays
    turned into Python numbers and lists (recursively through dicts, lists, tuples)."""
    if isinstance(value, dict):
        return {str(k): standard(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [standard(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if hasattr(value, "tolist") and not isinstance(value, numbers.Number):
        return standard(value.tolist())  # numpy arrays
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def dumps(document, indent: int | None = None) -> str:
    """Standard JSON text of ``document`` (see the module docstring)."""
    return json.dumps(standard(document), indent=indent, allow_nan=False)
