"""The paper's three cases as named controllers.

* ``passive`` — no actuator (u = 0), case (c);
* ``adaptive`` — adaptive backstepping with the delay compensation of Eq. 6, case (a);
* ``adaptive-nocomp`` — the same without the compensation integral in ``e2``, case (b).

Their expressions come from :func:`workbench.model.control_expressions`.

Examples
--------
>>> get_controller("adaptive").compensation
True
>>> get_controller("pid")
Traceback (most recent call last):
...
ValueError: controller must be one of 'passive', 'adaptive', 'adaptive-nocomp' (got 'pid')
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CONTROLLERS", "Controller", "get_controller"]


@dataclass(frozen=True)
class Controller:
    """One of the paper's cases.

    Attributes
    ----------
    name : str
        Command-line name.
    active : bool
        Whether an actuator force is commanded (Eq. 12) and θ̂ adapted (Eq. 11).
    compensation : bool
        Whether ``e2`` carries the compensation term ``θ·∫_{t−τ}^{t} u ds`` (Eq. 6).
    label : str
        Human-readable name for tables and figures.
    """

    name: str
    active: bool
    compensation: bool
    label: str


CONTROLLERS: dict[str, Controller] = {
    c.name: c for c in (
        Controller("passive", False, False, "Passive"),
        Controller("adaptive", True, True, "Adaptive, with delay compensation"),
        Controller("adaptive-nocomp", True, False, "Adaptive, without delay compensation"),
    )
}


def get_controller(name: str | Controller) -> Controller:
    """The controller called ``name`` (a :class:`Controller` is returned as is)."""
    if isinstance(name, Controller):
        return name
    if name not in CONTROLLERS:
        allowed = ", ".join(repr(n) for n in CONTROLLERS)
        raise ValueError(f"controller must be one of {allowed} (got {name!r})")
    return CONTROLLERS[name]
