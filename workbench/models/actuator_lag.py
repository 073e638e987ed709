"""A plant behind a first-order actuator: ``ḟ_a = ω_a·(u(t − τ) − f_a)``.

:func:`with_actuator_lag` turns a plant whose actuator force enters its right-hand side
directly into one where that force is a new state ``f_a`` driven, through a first-order
lag of bandwidth ``ω_a`` [rad/s], by the delayed command. :func:`quarter_car_actuator` is
the paper's quarter car so extended (5 states), parameters :class:`ActuatorVehicle`.

Examples
--------
>>> plant = quarter_car_actuator()
>>> plant.state_names
('z_s', 'zdot_s', 'z_u', 'zdot_u', 'f_a')
>>> plant.rhs[4]
omega_a*(-f_a + u_delayed)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import ClassVar

import sympy as sp

from workbench.core.params import VEHICLE_RANGES, Interval, Vehicle
from workbench.models.plant import Plant
from workbench.models.quarter_car import quarter_car

__all__ = ["ActuatorVehicle", "f_a", "omega_a", "quarter_car_actuator", "with_actuator_lag"]

#: Actuator force state [N] and bandwidth [rad/s].
f_a = sp.Symbol("f_a", real=True)
omega_a = sp.Symbol("omega_a", positive=True)


@dataclass(frozen=True)
class ActuatorVehicle(Vehicle):
    """:class:`Vehicle` and the actuator bandwidth.

    Attributes
    ----------
    omega_a : float
        Bandwidth of the first-order actuator [rad/s]. Default 60 rad/s (≈ 10 Hz, the
        order of an electro-hydraulic suspension actuator; an assumption), in (0, 1e5].
    """

    omega_a: float = 60.0

    ranges: ClassVar[dict[str, Interval]] = {
        **VEHICLE_RANGES, "omega_a": Interval(0.0, 1e5, "rad/s", open_low=True)}


def with_actuator_lag(plant: Plant, name: str, label: str, parameters: type) -> Plant:
    """``plant`` with its actuator input replaced by the state ``f_a`` of a first-order lag
    from the delayed command (the plant's own actuator symbol stays the input)."""
    force = {plant.actuator: f_a}
    base_values = plant.values

    def values(params):
        return {**base_values(params), omega_a: params.omega_a}
    return Plant(
        name=name, label=label, states=(*plant.states, f_a), actuator=plant.actuator,
        road=plant.road,
        rhs=(*(e.xreplace(force) for e in plant.rhs), omega_a * (plant.actuator - f_a)),
        outputs={k: e.xreplace(force) for k, e in plant.outputs.items()},
        parameters=parameters, values=values, bounded=plant.bounded,
        static_load=plant.static_load, tracked=plant.tracked,
        travel_limit=plant.travel_limit,
        description=f"{plant.description}; the force through a first-order actuator "
                    "ḟ_a = ω_a(u(t − τ) − f_a)")


@lru_cache(maxsize=1)
def quarter_car_actuator() -> Plant:
    """The paper's quarter car behind a first-order actuator (5 states)."""
    return with_actuator_lag(quarter_car(), "quarter-car-actuator",
                             "Quarter car with a first-order actuator", ActuatorVehicle)
