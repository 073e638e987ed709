"""Plants by name: ``quarter-car`` (the paper's) and ``quarter-car-actuator`` (the same car
behind a first-order actuator lag, :mod:`workbench.models.actuator_lag`).

The declarations only (names, parameter dataclasses, numbers): importing this module
imports no sympy; each plant's symbolic source is loaded when first asked for.

Examples
--------
>>> get_plant("quarter-car").label
'Quarter car (cubic spring)'
>>> len(get_plant("quarter-car-actuator").state_names)
5
"""

from __future__ import annotations

from workbench.models.actuator_lag import QuarterCarActuatorParameters, with_actuator_lag
from workbench.models.plant import Plant
from workbench.models.quarter_car_declaration import quarter_car_declaration

__all__ = ["PLANTS", "QUARTER_CAR", "QUARTER_CAR_ACTUATOR", "get_plant"]


def _quarter_car_model():
    from workbench.models.quarter_car import quarter_car_model
    return quarter_car_model()


#: The paper's quarter car (Eq. 2, cubic spring).
QUARTER_CAR = quarter_car_declaration("quarter-car", "Quarter car (cubic spring)",
                                      _quarter_car_model, source_key=("quarter-car",))
#: The same car behind a first-order actuator (5 states).
QUARTER_CAR_ACTUATOR = with_actuator_lag(
    QUARTER_CAR, "quarter-car-actuator", "Quarter car with a first-order actuator",
    QuarterCarActuatorParameters, source_key=("quarter-car-actuator",))

#: The built-in plants, by command-line name.
PLANTS: dict[str, Plant] = {p.name: p for p in (QUARTER_CAR, QUARTER_CAR_ACTUATOR)}


def get_plant(name: str | Plant) -> Plant:
    """The plant called ``name`` (a :class:`Plant` is returned as is)."""
    if isinstance(name, Plant):
        return name
    if name not in PLANTS:
        allowed = ", ".join(repr(n) for n in PLANTS)
        raise ValueError(f"plant must be one of {allowed} (got {name!r})")
    return PLANTS[name]
