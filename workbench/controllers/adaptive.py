"""The paper's three cases as controllers: ``passive``, ``adaptive``, ``adaptive-nocomp``.

* ``passive`` — no actuator (u = 0), case (c);
* ``adaptive`` — adaptive backstepping with the delay compensation of Eq. 6, case (a);
* ``adaptive-nocomp`` — the same without the compensation integral in ``e2``, case (b).

Declared here without sympy: the parameters (:class:`workbench.core.params.ControllerGains`)
and the numbers of each law (the gains by their symbols' names, θ̂(0), the warning when
θ = 1/m_s lies outside [θ_min, θ_max]); the expressions (Eqs. 5-12) are those of
:mod:`workbench.controllers.backstepping`, loaded when a law's structure is first needed.

Examples
--------
>>> from workbench.models.registry import get_plant
>>> ADAPTIVE.law_numbers(get_plant("quarter-car")).initial
(0.0025,)
"""

from __future__ import annotations

from workbench.controllers.controller import Controller, LawNumbers
from workbench.core.params import ControllerGains

__all__ = ["ADAPTIVE", "ADAPTIVE_NOCOMP", "GAIN_NAMES", "PASSIVE"]

#: The gains a law reads, by the names of their symbols (the fields of ControllerGains).
GAIN_NAMES = ("k1", "k2", "r", "theta_min", "theta_max")


def _structure(active: bool, compensation: bool):
    def structure(plant, gains: ControllerGains, settings):
        from workbench.controllers.backstepping import law_structure
        return law_structure(plant, active, compensation, gains.e2_theta)
    return structure


def _numbers(active: bool):
    def numbers(plant, vehicle, gains: ControllerGains, settings) -> LawNumbers:
        warnings = ()
        true_theta = plant.numbers(vehicle)["theta"]
        if active and not gains.theta_min <= true_theta <= gains.theta_max:
            warnings = (f"theta = 1/m_s = {true_theta:.6g} 1/kg lies outside [theta_min, "
                        f"theta_max] = [{gains.theta_min:.6g}, {gains.theta_max:.6g}] "
                        "(Eq. 3): the estimate cannot reach it",)
        return LawNumbers(values={name: getattr(gains, name) for name in GAIN_NAMES},
                          initial=(gains.theta_hat0,), warnings=warnings)
    return numbers


def _controller(name: str, label: str, active: bool, compensation: bool, description: str):
    return Controller(name, label, parameters=ControllerGains, description=description,
                      structure=_structure(active, compensation), numbers=_numbers(active),
                      source_key=(name,))


PASSIVE = _controller("passive", "Passive", False, False,
                      "no actuator force (u = 0): the paper's case (c)")
ADAPTIVE = _controller("adaptive", "Adaptive, with delay compensation", True, True,
                       "adaptive backstepping, Eqs. 5-12, with the compensation integral "
                       "in e2 (Eq. 6): the paper's case (a)")
ADAPTIVE_NOCOMP = _controller("adaptive-nocomp", "Adaptive, without delay compensation",
                              True, False, "adaptive backstepping without the compensation "
                              "integral: the paper's case (b)")
