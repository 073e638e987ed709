"""The quarter car's declaration: its parameter dataclass, its numbers by symbol name,
its static load and working space — plain Python, for any quarter-car source.

:mod:`workbench.models.registry` declares the built-in ``quarter-car`` with it (its source
the paper's Eq. 2, :func:`workbench.models.quarter_car.quarter_car_model`);
:func:`workbench.models.quarter_car.quarter_car` one with another spring.

Examples
--------
>>> from workbench.core.params import Vehicle
>>> round(vehicle_numbers(Vehicle())["theta"], 6)
0.003086
"""

from __future__ import annotations

from workbench.core.params import Vehicle
from workbench.models.plant import Plant

__all__ = ["quarter_car_declaration", "vehicle_numbers"]


def vehicle_numbers(vehicle: Vehicle) -> dict[str, float]:
    """The number of every parameter symbol of the quarter car by name: the fields of
    :class:`Vehicle` the model reads and ``θ = 1/m_s`` (Eq. 2)."""
    return {"m_s": vehicle.m_s, "m_u": vehicle.m_u, "k_s": vehicle.k_s,
            "delta_s": vehicle.delta_s, "k_u": vehicle.k_u, "c_s": vehicle.c_s,
            "c_u": vehicle.c_u, "theta": 1.0 / vehicle.m_s}


def _static_load(vehicle: Vehicle) -> float:
    return vehicle.static_tire_load


def _travel_limit(vehicle: Vehicle) -> float:
    return vehicle.z_max


def quarter_car_declaration(name: str, label: str, model, source_key: tuple | None
                            ) -> Plant:
    """A quarter car of parameters :class:`Vehicle` with the symbolic source ``model``."""
    return Plant(name=name, label=label, parameters=Vehicle, numbers=vehicle_numbers,
                 model=model, static_load=_static_load, travel_limit=_travel_limit,
                 source_key=source_key,
                 description="Eq. 2: sprung and unsprung mass, spring and damper, tyre; "
                             "the actuator force u(t − τ) between the masses")
