"""The optional extras: what a plain simulation does not need, installed on request.

``pip install suspension-workbench`` gives the plants, the controllers, the simulation
(every backend), the frequency analysis, the margins and the embedded C. The rest comes
with an extra (``pip install 'suspension-workbench[all]'`` for everything):

* ``sweep`` — dask and xarray: ``sweep``, ``calibrate``, ``bench --sweep``, NetCDF output;
* ``certify`` — cvxpy and Clarabel: ``certify`` and the certified rows of ``derive``;
* ``report`` — nbclient, nbconvert, nbformat, ipykernel: ``reproduce``.

A command that needs an extra checks for it before any work (:func:`require`): a missing
one is one line naming the extra and the command that installs it.

Examples
--------
>>> require("sweep", "sweep")  # installed here: nothing happens
>>> require("plotting", "x")
Traceback (most recent call last):
...
ValueError: no extra named 'plotting' (the extras: certify, report, sweep)
"""

from __future__ import annotations

import importlib.util

__all__ = ["EXTRAS", "MissingExtra", "require"]

#: The modules of each extra (as imported; pyproject.toml names their distributions).
EXTRAS: dict[str, tuple[str, ...]] = {
    "sweep": ("dask", "distributed", "xarray"),
    "certify": ("cvxpy", "clarabel"),
    "report": ("nbclient", "nbconvert", "nbformat", "ipykernel"),
}


class MissingExtra(ImportError):
    """A module of an extra is not installed (the message says which extra to install)."""


def require(extra: str, what: str) -> None:
    """Raise :class:`MissingExtra` if a module of ``extra`` is not installed.

    Parameters
    ----------
    extra : str
        A key of :data:`EXTRAS`.
    what : str
        What needs it, for the message (a command or a function).
    """
    if extra not in EXTRAS:
        raise ValueError(f"no extra named {extra!r} (the extras: {', '.join(sorted(EXTRAS))})")
    missing = [name for name in EXTRAS[extra] if importlib.util.find_spec(name) is None]
    if missing:
        raise MissingExtra(f"{what} needs the {extra!r} extra ({', '.join(missing)} not "
                           f"installed): pip install 'suspension-workbench[{extra}]'")
