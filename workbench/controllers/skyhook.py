"""Skyhook damping: ``u = −c_sky·ż_s`` (Karnopp's ideal damper to an inertial "sky").

The classic comfort baseline of active suspensions: a damper between the body and a
fixed point in the sky, realised by the actuator. It reads one sampled state, the body
velocity ``zdot_s``; it keeps no memory and does nothing about the delay.

Default ``c_sky``: see :class:`SkyhookParameters` (chosen by a stated criterion,
:mod:`workbench.explore.baselines`). The law reads only ``zdot_s``, so it runs on any plant
with that state (the actuator plant too).

Examples
--------
>>> from workbench.models.registry import get_plant
>>> law = SKYHOOK.law(get_plant("quarter-car"), params=SkyhookParameters(c_sky=1500.0))
>>> law.command, law.values
(-c_sky*zdot_s, {c_sky: 1500.0})
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from workbench.controllers.controller import Controller, LawNumbers
from workbench.core.params import Interval, Parameters

__all__ = ["SKYHOOK", "SkyhookParameters"]


@dataclass(frozen=True)
class SkyhookParameters(Parameters):
    """Parameters of :data:`SKYHOOK`.

    Attributes
    ----------
    c_sky : float
        Skyhook damping [N·s/m], in [0, 1e7] (0 is the passive car). Default
        15 400 N·s/m, by the criterion of :mod:`workbench.explore.baselines`
        (:func:`~workbench.explore.baselines.skyhook_default`): the best comfort (smallest
        RMS sprung acceleration on Table 3's ISO 8608 class C road, τ = 0.01 s in the
        loop) among the values whose RMS suspension travel does not exceed the passive
        car's. On that road the comfort improves monotonically with ``c_sky`` (checked
        from 250 to 45 000 N·s/m; the loop diverges at 64 000) while the travel, smallest
        near 2000 N·s/m, grows beyond, so the travel limit decides: it is reached at
        ≈ 15 415 N·s/m, and 15 400 is the 3-digit value below it (RMS acceleration
        0.798 m/s² against the passive 1.065, travel 12.278 mm against 12.280 mm). The
        delay margin of the loop at this value is 0.035 s (3.5 times the paper's τ).
    """

    c_sky: float = 15_400.0

    ranges: ClassVar[dict[str, Interval]] = {"c_sky": Interval(0.0, 1e7, "N·s/m")}


def _structure(plant, params: SkyhookParameters, settings):
    import sympy as sp

    from workbench.controllers.law import Law
    velocity = next((s for s in plant.states if str(s) == "zdot_s"), None)
    if velocity is None:
        raise ValueError(f"skyhook reads the body velocity zdot_s; plant {plant.name} has "
                         "no state of that name")
    c_sky = sp.Symbol("c_sky", real=True)
    return Law(command=-c_sky * velocity, parameters=(c_sky,))


def _numbers(plant, plant_params, params: SkyhookParameters, settings) -> LawNumbers:
    return LawNumbers(values={"c_sky": params.c_sky})


SKYHOOK = Controller("skyhook", "Skyhook damping", parameters=SkyhookParameters,
                     description="u = −c_sky·ż_s: an ideal damper from the body to the sky",
                     structure=_structure, numbers=_numbers, source_key=("skyhook",))
