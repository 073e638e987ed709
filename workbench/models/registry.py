"""Plants by name: ``quarter-car`` (the paper's) and ``quarter-car-actuator`` (the same car
behind a first-order actuator lag, :mod:`workbench.models.actuator_lag`).

Examples
--------
>>> get_plant("quarter-car").label
'Quarter car (cubic spring)'
>>> len(get_plant("quarter-car-actuator").states)
5
"""

from __future__ import annotations

from workbench.models.actuator_lag import quarter_car_actuator
from workbench.models.plant import Plant
from workbench.models.quarter_car import quarter_car

__all__ = ["PLANTS", "get_plant"]

#: The built-in plants, by command-line name.
PLANTS: dict[str, Plant] = {p.name: p for p in (quarter_car(), quarter_car_actuator())}


def get_plant(name: str | Plant) -> Plant:
    """The plant called ``name`` (a :class:`Plant` is returned as is)."""
    if isinstance(name, Plant):
        return name
    if name not in PLANTS:
        allowed = ", ".join(repr(n) for n in PLANTS)
        raise ValueError(f"plant must be one of {allowed} (got {name!r})")
    return PLANTS[name]
