"""Renamed keywords and attributes of the Python API: the old name works for one release
with a ``DeprecationWarning`` naming the new one (the changelog lists them); both names at
once is an error.

Examples
--------
>>> import warnings
>>> with warnings.catch_warnings(record=True) as caught:
...     warnings.simplefilter("always")
...     renamed_keyword("f", "gains", 3, "controller_params", None)
3
>>> str(caught[0].message)
'f: gains= is deprecated, use controller_params= (removed in 0.3.0)'
"""

from __future__ import annotations

import warnings

__all__ = ["REMOVED_IN", "deprecated_name", "renamed_keyword"]

#: The release that drops the former names.
REMOVED_IN = "0.3.0"


def deprecated_name(where: str, old: str, new: str, stacklevel: int = 3) -> None:
    """Warn that ``where``'s ``old`` is now ``new`` (``DeprecationWarning``)."""
    warnings.warn(f"{where}: {old} is deprecated, use {new} (removed in {REMOVED_IN})",
                  DeprecationWarning, stacklevel=stacklevel)


def renamed_keyword(where: str, old: str, old_value, new: str, new_value):
    """The value of a keyword given under its former name ``old`` (with a warning) or its
    name ``new``; ``None`` when neither (``ValueError`` when both)."""
    if old_value is None:
        return new_value
    if new_value is not None:
        raise ValueError(f"{where}: give {new} only ({old} is its deprecated name)")
    deprecated_name(where, f"{old}=", f"{new}=", stacklevel=4)
    return old_value
