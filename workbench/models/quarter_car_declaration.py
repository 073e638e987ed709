"""The quarter car's declaration: its parameter dataclass, its numbers by symbol name,
its static load and working space — plain Python, for any quarter-car source.

:mod:`workbench.models.registry` declares the built-in ``quarter-car`` with it (its source
the paper's Eq. 2, :func:`workbench.models.quarter_car.quarter_car_model`);
:func:`workbench.models.quarter_car.quarter_car` one with another spring.

Examples
--------
>>> from workbench.models.quarter_car_declaration import QuarterCarParameters
>>> round(quarter_car_numbers(QuarterCarParameters())["theta"], 6)
0.003086
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from workbench.core.params import Interval, Parameters
from workbench.models.plant import Plant

__all__ = ["QUARTER_CAR_RANGES", "QuarterCarParameters", "quarter_car_declaration",
           "quarter_car_numbers"]


#: Allowed values of the quarter car's parameters. Wide enough for any road vehicle (and far
#: beyond), narrow enough that products of parameters and states stay finite in double
#: precision on every backend: a value outside is an input error, not a simulation.
QUARTER_CAR_RANGES = {
    "m_s": Interval(1e-3, 1e6, "kg"), "m_u": Interval(1e-3, 1e6, "kg"),
    "k_s": Interval(0.0, 1e9, "N/m", open_low=True), "delta_s": Interval(0.0, 1e12, "N/m³"),
    "k_u": Interval(0.0, 1e10, "N/m", open_low=True),
    "c_s": Interval(0.0, 1e7, "N·s/m"), "c_u": Interval(0.0, 1e7, "N·s/m"),
    "g": Interval(0.0, 100.0, "m/s²", open_low=True),
    "z_max": Interval(0.0, 10.0, "m", open_low=True),
    "u_max": Interval(0.0, 1e10, "N", open_low=True),
    "u_rate_max": Interval(0.0, 1e14, "N/s", open_low=True),
}

@dataclass(frozen=True)
class QuarterCarParameters(Parameters):
    """The nonlinear quarter car of Eq. 1 (Table 1 of the paper).

    The states are measured from the static equilibrium, as in the paper: gravity does
    not appear in Eqs. 1-2 and the cubic term acts on the deviation of the suspension
    deflection from its static value.

    Damping values. Table 1 of the transcription prints the two dampings as "?,000" and
    "500" N·s/m with the first digit and the order lost. Tyre damping is far below
    suspension damping in every quarter-car data set, so "?,000" is ``c_s`` and 500 is
    ``c_u``. The first digit is the one whose passive bump response reproduces Table 3's
    passive RMS sprung acceleration, 0.7868 m/s² over the 5 s bump run: among
    ``c_s = 1000, 2000, …, 9000`` N·s/m only 1000 comes within 1 % (see
    :func:`workbench.paper.omitted_values.damping_digit_study`, which recomputes this, and
    ``tests/test_omitted_values.py``).

    Attributes
    ----------
    m_s : float
        Sprung mass [kg] (nominal; the controller only knows ``θ = 1/m_s`` lies in
        ``[theta_min, theta_max]``, Eq. 3).
    m_u : float
        Unsprung mass [kg].
    k_s : float
        Linear suspension stiffness [N/m].
    delta_s : float
        Cubic suspension stiffness [N/m³] (Table 1 prints N/m; the cubic term needs N/m³).
    k_u : float
        Tyre stiffness [N/m].
    c_s : float
        Suspension damping [N·s/m] (decided, see above).
    c_u : float
        Tyre damping [N·s/m].
    g : float
        Gravitational acceleration [m/s²], for the static tyre load of Eq. 4a.
    z_max : float
        Suspension working space [m] of Eq. 4b. Not given in the paper; 0.08 m is the
        rattle space of the quarter-car benchmarks this controller family is tested on
        (an assumption).
    u_max : float
        Actuator rating [N]: the largest force it delivers, either way. Not given in the
        paper, which models an ideal actuator (and so do the simulations: they never clip
        the command). 3 kN (an assumption) is above every built-in controller's peak
        command on the bump and the ISO C road (1.9 kN at most, measured) with margin;
        the embedded controller limits its command to it by default.
    u_rate_max : float
        Actuator rating [N/s]: the fastest change of its force. 500 kN/s (an assumption)
        is six times the steepest command of the built-in controllers on those roads
        (80 kN/s, measured); the embedded controller's default rate limit.
    """

    m_s: float = 324.0
    m_u: float = 45.0
    k_s: float = 20_000.0
    delta_s: float = 2_000.0
    k_u: float = 180_000.0
    c_s: float = 1_000.0
    c_u: float = 500.0
    g: float = 9.81
    z_max: float = 0.08
    u_max: float = 3_000.0
    u_rate_max: float = 500_000.0

    ranges: ClassVar[dict[str, Interval]] = QUARTER_CAR_RANGES

    @property
    def theta(self) -> float:
        """True ``θ = 1/m_s`` [1/kg] (Eq. 2)."""
        return 1.0 / self.m_s

    @property
    def static_tire_load(self) -> float:
        """Static tyre load ``(m_s + m_u)·g`` [N]."""
        return (self.m_s + self.m_u) * self.g


def quarter_car_numbers(vehicle: QuarterCarParameters) -> dict[str, float]:
    """The number of every parameter symbol of the quarter car by name: the fields of
    :class:`QuarterCarParameters` the model reads and ``θ = 1/m_s`` (Eq. 2)."""
    return {"m_s": vehicle.m_s, "m_u": vehicle.m_u, "k_s": vehicle.k_s,
            "delta_s": vehicle.delta_s, "k_u": vehicle.k_u, "c_s": vehicle.c_s,
            "c_u": vehicle.c_u, "theta": 1.0 / vehicle.m_s}


def _static_load(vehicle: QuarterCarParameters) -> float:
    return vehicle.static_tire_load


def _travel_limit(vehicle: QuarterCarParameters) -> float:
    return vehicle.z_max


def _actuator_rating(vehicle: QuarterCarParameters) -> tuple[float, float]:
    return vehicle.u_max, vehicle.u_rate_max


def quarter_car_declaration(name: str, label: str, model, source_key: tuple | None
                            ) -> Plant:
    """A quarter car of parameters :class:`QuarterCarParameters` with the symbolic source
    ``model``."""
    return Plant(name=name, label=label, parameters=QuarterCarParameters,
                 numbers=quarter_car_numbers,
                 model=model, static_load=_static_load, travel_limit=_travel_limit,
                 actuator_rating=_actuator_rating,
                 source_key=source_key,
                 description="Eq. 2: sprung and unsprung mass, spring and damper, tyre; "
                             "the actuator force u(t − τ) between the masses")
