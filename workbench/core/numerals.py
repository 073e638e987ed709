"""Numbers written as text: ASCII decimal notation only, parsed by a grammar of our own.

Python's ``float`` and ``int`` accept far more than a number flag should: other scripts'
digits (``'１２'`` is 12), digit-group underscores (``'1_0'`` is 10), ``nan`` and ``inf``,
surrounding Unicode whitespace. A flag that runs with τ = 12 s because of a full-width digit
is a silent wrong answer, so every number the command line or a spec file gives is read
here instead:

* a real: ``[+-]digits[.digits][(e|E)[+-]digits]`` (``.5`` and ``5.`` too), finite, and not
  a subnormal: a non-zero number written below the smallest normal double
  (2.2250738585072014e-308) would be stored with fewer digits than it has, or as 0 — it
  cannot mean what it says (``--tau 1e-320`` would act as no delay at all);
* an integer: ``[+-]digits``.

Spaces and tabs around the number are ignored; nothing else is.

Examples
--------
>>> parse_real("1.5e-3", "tau")
0.0015
>>> parse_real("１２", "tau")
Traceback (most recent call last):
...
ValueError: tau must be a number in ASCII decimal notation, e.g. 0.01 or 1e-3 (got '１２')
>>> parse_integer("1_0", "seed")
Traceback (most recent call last):
...
ValueError: seed must be an integer in ASCII digits (got '1_0')
"""

from __future__ import annotations

import math
import re
import sys

__all__ = ["parse_integer", "parse_real"]

_REAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_INTEGER = re.compile(r"[+-]?[0-9]+")
#: Longest number text accepted (a 5000-digit integer costs quadratic time to convert).
MAX_DIGITS = 400


def _stripped(text: str) -> str:
    return text.strip(" \t") if isinstance(text, str) else text


def parse_real(text: str, name: str) -> float:
    """``text`` as a finite float, or ``ValueError`` naming ``name`` (see the module).

    Parameters
    ----------
    text : str
        The number as written.
    name : str
        The parameter it is for, named in the error.
    """
    body = _stripped(text)
    if not isinstance(body, str) or len(body) > MAX_DIGITS or not _REAL.fullmatch(body):
        raise ValueError(f"{name} must be a number in ASCII decimal notation, e.g. 0.01 or "
                         f"1e-3 (got {text!r})")
    value = float(body)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number (got {text!r}: beyond the largest "
                         "double)")
    mantissa = re.split("[eE]", body)[0]
    if (value != 0 and abs(value) < sys.float_info.min) or (
            value == 0 and any(c in "123456789" for c in mantissa)):
        raise ValueError(f"{name} must be 0 or of magnitude >= {sys.float_info.min:g} (got "
                         f"{text!r}: below the smallest normal double, it would not keep "
                         "its digits)")
    return value


def parse_integer(text: str, name: str) -> int:
    """``text`` as an int, or ``ValueError`` naming ``name`` (see the module)."""
    body = _stripped(text)
    if not isinstance(body, str) or len(body) > MAX_DIGITS or not _INTEGER.fullmatch(body):
        raise ValueError(f"{name} must be an integer in ASCII digits (got {text!r})")
    return int(body)
