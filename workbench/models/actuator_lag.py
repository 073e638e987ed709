"""A plant behind a first-order actuator: ``ḟ_a = ω_a·(u(t − τ) − f_a)``.

:func:`with_actuator_lag` turns a plant whose actuator force enters its right-hand side
directly into one where that force is a new state ``f_a`` driven, through a first-order
lag of bandwidth ``ω_a`` [rad/s], by the delayed command. The built-in
``quarter-car-actuator`` (:mod:`workbench.models.registry`) is the paper's quarter car so
extended (5 states), parameters :class:`QuarterCarActuatorParameters`. Nothing here imports sympy
until
the source is asked for.

Examples
--------
>>> from workbench.models.registry import get_plant
>>> plant = get_plant("quarter-car-actuator")
>>> plant.state_names
('z_s', 'zdot_s', 'z_u', 'zdot_u', 'f_a')
>>> plant.rhs[4]
omega_a*(-f_a + u_delayed)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from workbench.core.params import Interval
from workbench.models.plant import Plant, PlantModel
from workbench.models.quarter_car_declaration import QUARTER_CAR_RANGES, QuarterCarParameters

__all__ = ["QuarterCarActuatorParameters", "lag_model", "with_actuator_lag"]


@dataclass(frozen=True)
class QuarterCarActuatorParameters(QuarterCarParameters):
    """:class:`QuarterCarParameters` and the actuator bandwidth.

    Attributes
    ----------
    omega_a : float
        Bandwidth of the first-order actuator [rad/s]. Default 60 rad/s (≈ 10 Hz, the
        order of an electro-hydraulic suspension actuator; an assumption), in (0, 1e5].
    """

    omega_a: float = 60.0

    ranges: ClassVar[dict[str, Interval]] = {
        **QUARTER_CAR_RANGES, "omega_a": Interval(0.0, 1e5, "rad/s", open_low=True)}


def lag_model(base: PlantModel) -> PlantModel:
    """The source of ``base`` behind the lag: the force state ``f_a`` (appended to the
    states) replaces the actuator input in its expressions; the actuator symbol stays the
    input, ``omega_a`` is a new parameter symbol."""
    import sympy as sp
    f_a = sp.Symbol("f_a", real=True)
    omega_a = sp.Symbol("omega_a", positive=True)
    force = {base.actuator: f_a}
    return PlantModel(
        states=(*base.states, f_a), actuator=base.actuator, road=base.road,
        rhs=(*(e.xreplace(force) for e in base.rhs), omega_a * (base.actuator - f_a)),
        outputs={k: e.xreplace(force) for k, e in base.outputs.items()},
        symbols={**base.symbols, "omega_a": omega_a}, bounded=base.bounded,
        tracked=base.tracked)


def with_actuator_lag(plant: Plant, name: str, label: str, parameters: type,
                      source_key: tuple | None = None) -> Plant:
    """``plant`` behind a first-order lag from the delayed command (:func:`lag_model`);
    ``parameters`` must extend ``plant.parameters`` with ``omega_a``. ``source_key`` as
    :attr:`Plant.source_key` (give one only for a plant of the workbench's own sources)."""
    base_numbers = plant.numbers

    def numbers(params) -> dict[str, float]:
        return {**base_numbers(params), "omega_a": params.omega_a}

    return Plant(
        name=name, label=label, parameters=parameters, numbers=numbers,
        model=lambda: lag_model(plant.symbolic), static_load=plant.static_load,
        travel_limit=plant.travel_limit, actuator_rating=plant.actuator_rating,
        source_key=source_key,
        description=f"{plant.description}; the force through a first-order actuator "
                    "ḟ_a = ω_a(u(t − τ) − f_a)")
