"""The system file of ``workbench certify --system``: ``{"A": [[…]], "Ad": [[…]]}``, read
by a bounded reader (checked, never run), every failure one ``ValueError`` naming
``system:`` and the file."""

from __future__ import annotations

import math
from pathlib import Path

from workbench.core.numerals import MAX_DIGITS, parse_real

__all__ = ["MAX_SYSTEM_BYTES", "MAX_SYSTEM_DEPTH", "MAX_SYSTEM_ENTRY", "MAX_SYSTEM_STATES",
           "json_depth", "read_system"]

#: Largest system ``certify --system`` accepts (the LMI has (N + 3)·n rows).
MAX_SYSTEM_STATES = 12
#: Largest magnitude of an entry of ``--system``'s matrices: sums, norms and the squares
#: in the LMI blocks stay finite (1e308 + 1e308 overflows).
MAX_SYSTEM_ENTRY = 1e100
#: Largest ``--system`` file [bytes].
MAX_SYSTEM_BYTES = 1_000_000
#: Deepest nesting of ``--system``'s JSON (the document needs 3: object, rows, entries).
MAX_SYSTEM_DEPTH = 16


def read_system(path: str):
    """``(A, Ad)`` from a JSON file ``{"A": [[…]], "Ad": [[…]]}`` (checked, never run).

    Every failure is ``ValueError`` ``system: FILE: …``. The JSON is bounded before and
    while it is parsed, not by what Python's parser happens to survive: at most 1 MB
    (read so, even if the file grows), nesting at most :data:`MAX_SYSTEM_DEPTH` deep
    (checked before parsing: ``json`` recurses), every number read by
    :func:`workbench.core.numerals.parse_real` as it is met (at most ``MAX_DIGITS``
    characters, finite, no subnormal: a 401-digit integer would overflow the float
    conversion, a 5000-digit one Python's integer limit), no ``NaN``/``Infinity``.
    """
    import json

    import numpy as np

    from workbench.core.output_file import failure_reason
    where = f"system: {path!r}"
    file = Path(path)
    try:
        if not file.is_file():
            raise ValueError(f"{where} is not a readable file")
        with open(file, "rb") as handle:
            data = handle.read(MAX_SYSTEM_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"{where}: cannot read it ({failure_reason(exc)})") from None
    if len(data) > MAX_SYSTEM_BYTES:
        raise ValueError(f"{where} is larger than 1 MB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where} is not JSON (not UTF-8 text: {exc.reason} at byte "
                         f"{exc.start})") from None
    depth = json_depth(text)
    if depth > MAX_SYSTEM_DEPTH:
        raise ValueError(f"{where}: JSON nested {depth} levels deep (at most "
                         f"{MAX_SYSTEM_DEPTH}; the system needs 3)")

    def number(token: str) -> float:
        if len(token) > MAX_DIGITS:
            raise ValueError(f"{where}: a number of {len(token)} characters (at most "
                             f"{MAX_DIGITS})")
        try:
            return parse_real(token, "an entry")
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    def constant(token: str):
        raise ValueError(f"{where}: {token} is not a JSON number (the entries must be "
                         "finite)")
    try:
        doc = json.loads(text, parse_int=number, parse_float=number,
                         parse_constant=constant)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where} is not JSON ({exc})") from None
    except RecursionError:  # not reached after the depth check; never a traceback
        raise ValueError(f"{where}: JSON nested too deep") from None
    if not (isinstance(doc, dict) and {"A", "Ad"} <= doc.keys()):
        raise ValueError(f"{where} must hold an object {{\"A\": [[...]], \"Ad\": [[...]]}}")
    matrices = []
    for key in ("A", "Ad"):
        value = doc[key]
        rows = value if isinstance(value, list) else None
        if not (rows and len(rows) <= MAX_SYSTEM_STATES
                and all(isinstance(r, list) and len(r) == len(rows) for r in rows)
                and all(isinstance(v, float) and math.isfinite(v) for r in rows for v in r)):
            raise ValueError(f"{where}: {key} must be a square list of lists of finite "
                             f"numbers, 1 to {MAX_SYSTEM_STATES} rows")
        matrices.append(np.array(rows, dtype=float))
    a, ad = matrices
    if a.shape != ad.shape:
        raise ValueError(f"{where}: A and Ad must have one shape, n × n with n in "
                         f"[1, {MAX_SYSTEM_STATES}] (got {a.shape} and {ad.shape})")
    largest = max(float(np.max(np.abs(a))), float(np.max(np.abs(ad))))
    if largest > MAX_SYSTEM_ENTRY:
        raise ValueError(f"{where}: entries of A and Ad must have magnitude <= "
                         f"{MAX_SYSTEM_ENTRY:g} (got {largest:g}; larger ones overflow "
                         "A + Ad and the LMI blocks)")
    return a, ad


def json_depth(text: str) -> int:
    """Deepest nesting of arrays and objects in JSON ``text`` (brackets inside strings
    not counted), found without parsing: one pass, no recursion, linear time (a string
    runs to its closing quote or, unterminated, to the end: the regex never retries)."""
    import re
    depth = deepest = 0
    for token in re.finditer(r'"(?:[^"\\]|\\.)*"?|[][{}]', text):
        character = token.group()[0]
        if character in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif character in "]}":
            depth -= 1
    return deepest
