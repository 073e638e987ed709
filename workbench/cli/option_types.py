"""The argparse ``type`` of every number option and of ``--controller``, and the bounds of
the integer options.

A bad value is one line naming the option and what it allows (argparse prefixes
``argument --OPTION:``): number options are read by :mod:`workbench.core.numerals` (ASCII
decimal notation only), never by Python's ``float`` or ``int``, which take ``'１２'``,
``'1_0'`` and ``nan``.
"""

from __future__ import annotations

import argparse

from workbench.controllers.registry import get_controller
from workbench.core.numerals import parse_integer, parse_real

__all__ = ["MAX_POINTS", "MAX_REPEAT", "MAX_SEED", "controller_name", "integer", "max_order",
           "max_workers", "real"]

#: Most repetitions of a run (``--repeat``): enough for a stable median.
MAX_REPEAT = 1000
#: Largest seed: numpy's and the NetCDF files' 64-bit integers hold it.
MAX_SEED = 2**63 - 1
#: Most frequencies of ``freq --points`` (far beyond any memory budget, which refuses
#: them first; the bound keeps the estimate a float).
MAX_POINTS = 10**12


def max_order() -> int:
    """The bound of certify's ``--order`` (its module imported only when it is needed)."""
    from workbench.lti.delay_certificate import MAX_ORDER
    return MAX_ORDER


def max_workers() -> int:
    """The bound of sweep's ``--workers`` and calibrate's ``--threads``: one place."""
    from workbench.explore.sweep import MAX_WORKERS
    return MAX_WORKERS


def real(name: str):
    """The argparse ``type`` of a real option: ASCII decimal notation, finite, not a
    subnormal (:func:`workbench.core.numerals.parse_real`: Python's ``float`` would take
    ``'１２'``, ``'1_0'``, ``nan``), the error naming ``name``."""
    def parse(text: str) -> float:
        try:
            return parse_real(text, name)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = name
    return parse


def integer(name: str, low: int, high=None):
    """The argparse ``type`` of an integer option in ``[low, high]``: ASCII digits only
    (:func:`workbench.core.numerals.parse_integer`; ``int`` would take ``'１２'`` and
    ``'1_0'``), one message for every bad text, naming ``name`` and the range. ``high``
    may be a function giving it (a bound of a module imported only when it is needed)."""
    def parse(text: str) -> int:
        top = high() if callable(high) else high
        shown = "2^63 - 1" if top == MAX_SEED else top
        allowed = f">= {low}" if top is None else f"in [{low}, {shown}]"
        try:
            value = parse_integer(text, name)
        except ValueError:
            value = None
        if value is None or value < low or (top is not None and value > top):
            raise argparse.ArgumentTypeError(f"{name} must be an integer {allowed} "
                                             f"(got {text!r})")
        return value
    parse.__name__ = name
    return parse


def controller_name(text: str) -> str:
    """A built-in controller's name or a plug-in ``PATH.py:NAME`` (loaded, checked)."""
    try:
        get_controller(text)
        return text
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
