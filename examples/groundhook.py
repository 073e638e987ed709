"""Groundhook damping as a controller plug-in: ``u = c_gnd·ż_u``.

The example to copy for a controller of your own. A plug-in is a Python file that
defines a :class:`~workbench.controllers.controller.Controller`; the workbench runs it
through every backend, the C generator and (if the law is one it can linearise) the
frequency analysis:

    workbench simulate --controller examples/groundhook.py:groundhook --json
    workbench simulate --controller examples/groundhook.py:groundhook --c-gnd 3000 --backend c
    workbench codegen --controller examples/groundhook.py:groundhook --out groundhook_c
    workbench margin --controller examples/groundhook.py:groundhook

What a law may read (sympy symbols): the plant's states (here the quarter car's
``z_s, zdot_s, z_u, zdot_u``), the reference ``x1r, x1r_dot, x1r_ddot``, the window
integral ``I`` and the command reaching the plant (the plant's ``actuator`` symbol), and
memory symbols it declares itself; it returns its command and, if it has memory, the
memory's update (see ``workbench/controllers/controller.py``). Its parameters are a
frozen dataclass deriving from ``Parameters`` with a range for every field: each field
becomes a command-line flag (``c_gnd`` → ``--c-gnd``) and is checked before anything runs.

The groundhook force acts between the masses against the wheel's absolute velocity: it
damps the wheel hop (≈ 10 Hz) at the price of the body. The plant pushes the body up and
the wheel down with a positive force, so damping the wheel's motion is ``+c_gnd·ż_u``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import sympy as sp

from workbench.controllers.controller import Controller, Law
from workbench.core.params import Interval, Parameters


@dataclass(frozen=True)
class GroundhookParameters(Parameters):
    """c_gnd: groundhook damping [N·s/m] (default 1500 N·s/m, an example value)."""

    c_gnd: float = 1500.0

    ranges: ClassVar[dict[str, Interval]] = {"c_gnd": Interval(0.0, 1e6, "N·s/m")}


def build(plant, plant_params, params: GroundhookParameters, settings) -> Law:
    """The law on ``plant``: it needs a state named ``zdot_u`` (the wheel velocity)."""
    wheel = {str(s): s for s in plant.states}.get("zdot_u")
    if wheel is None:
        raise ValueError(f"groundhook reads zdot_u; plant {plant.name} has no such state")
    return Law(command=sp.Float(params.c_gnd) * wheel)


groundhook = Controller("groundhook", "Groundhook damping", build, GroundhookParameters,
                        "u = c_gnd·ż_u: an ideal damper from the wheel to the ground")
