"""A closed loop: one plant, one controller, their numbers and the discrete-time contract.

:class:`ClosedLoop` is the one object the consumers take: the simulation backends
(:func:`workbench.sim.simulation.simulate`), the casadi Functions
(:func:`workbench.sim.casadi_loop.casadi_functions`), the embedded C package
(:func:`workbench.codegen.package.write_package`), the linearisation
(:func:`workbench.lti.linear_loop.linearize`, with its exact-delay responses) and the
delay margin (:func:`workbench.lti.margins.delay_margin`). It sits below all of them:
they import it, it imports none of them, so those are functions of a loop rather than
methods of it. Nothing downstream asks which controller or plant it holds.

Examples
--------
>>> loop = ClosedLoop.build("skyhook")
>>> loop.rows[:6]
('z_s', 'zdot_s', 'z_u', 'zdot_u', 'u', 'u_applied')
>>> loop.delay_steps
100
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache

import sympy as sp

from workbench.controllers.controller import Controller, Law, T_c, u
from workbench.controllers.registry import get_controller
from workbench.core.expression import as_expression
from workbench.core.params import Parameters, SimulationSettings, delay_steps
from workbench.models.plant import Plant
from workbench.models.registry import get_plant

__all__ = ["ClosedLoop"]


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """``ClosedLoop(plant, controller, plant_params, params, settings)``.

    The law is built when the loop is (:meth:`Controller.law`), so a bad parameter or a
    plant the controller cannot read fails here, before any backend runs. Two loops of
    the same plant and controller objects with equal numbers are equal (the compiled
    forms are cached by loop).

    Attributes
    ----------
    plant : Plant
    controller : Controller
    plant_params : Parameters
        Numbers of the plant (its ``parameters`` dataclass).
    params : Parameters
        Numbers of the controller (its ``parameters`` dataclass).
    settings : SimulationSettings
        ``dt``, control period, delay ``τ`` (a whole number ``d`` of periods), duration.
    law : Law
        The controller built for this plant (computed).
    """

    plant: Plant
    controller: Controller
    plant_params: Parameters
    params: Parameters
    settings: SimulationSettings = field(default_factory=SimulationSettings)
    law: Law = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.plant_params, self.plant.parameters):
            raise ValueError(f"plant {self.plant.name}: parameters must be a "
                             f"{self.plant.parameters.__name__} "
                             f"(got {type(self.plant_params).__name__})")
        groups = {"plant": _field_names(type(self.plant_params)),
                  "settings": _field_names(type(self.settings)),
                  "controller": _field_names(type(self.params)), "road": ("speed", "seed")}
        seen: dict[str, str] = {}
        for group, names in groups.items():
            for name in names:
                if name in seen:
                    raise ValueError(f"controller {self.controller.name}: parameter {name!r} "
                                     f"of the {group} clashes with the {seen[name]}'s: name "
                                     "it apart (one flag, one JSON key per number)")
                seen[name] = group
        law = _law(self.controller, self.plant, self.plant_params, self.params,
                   _one_step(self.settings))
        clash = sorted(set(law.reported) & set(seen))
        if clash:
            raise ValueError(f"controller {self.controller.name}: reported numbers "
                             f"{', '.join(clash)} clash with parameters of the loop")
        object.__setattr__(self, "law", law)
        names = self.rows
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"controller {self.controller.name}: signal names "
                             f"{', '.join(duplicates)} clash with the plant's states, "
                             "outputs or u/u_applied")

    @classmethod
    def build(cls, controller: str | Controller, plant: str | Plant = "quarter-car",
              plant_params: Parameters | None = None, params: Parameters | None = None,
              settings: SimulationSettings | None = None) -> ClosedLoop:
        """A loop from names (or objects), defaults for everything not given."""
        plant = get_plant(plant)
        controller = get_controller(controller)
        return cls(plant, controller,
                   plant_params if plant_params is not None else plant.parameters(),
                   params if params is not None else controller.default_parameters(),
                   settings if settings is not None else SimulationSettings())

    def replace(self, **changes) -> ClosedLoop:
        """A copy with some of the five inputs changed (the law rebuilt)."""
        inputs = {"plant": self.plant, "controller": self.controller,
                  "plant_params": self.plant_params, "params": self.params,
                  "settings": self.settings}
        inputs.update(changes)
        return ClosedLoop(**inputs)

    # --- identity: equal numbers, same plant and controller objects ----------------------

    def _key(self):
        return (id(self.plant), id(self.controller), self.plant_params, self.params,
                self.settings)

    def __eq__(self, other) -> bool:
        return isinstance(other, ClosedLoop) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    # --- what every backend needs --------------------------------------------------------

    @property
    def core(self) -> ClosedLoop:
        """This loop with a one-step duration: every compiled form depends on ``dt``, the
        control period and the delay but not on the duration, so it is cached by
        ``loop.core`` and shared by runs of any length."""
        core = self.__dict__.get("_core")
        if core is None:
            if self.settings.duration == self.settings.dt:
                core = self
            else:
                # The same loop but its duration: its law (built with one-step settings)
                # and its checks are this loop's, so the copy skips __post_init__ (a sweep
                # asks for a core per point).
                core = object.__new__(ClosedLoop)
                for name, value in self.__dict__.items():
                    if not name.startswith("_"):
                        object.__setattr__(core, name, value)
                object.__setattr__(core, "settings", _one_step(self.settings))
            object.__setattr__(self, "_core", core)
        return core

    @property
    def delay_steps(self) -> int:
        """``d = τ / T_c``."""
        return delay_steps(self.settings)

    @property
    def values(self) -> dict[sp.Symbol, float]:
        """Numbers of every parameter symbol: the plant's, the law's and ``T_c``."""
        return {**self.plant.values(self.plant_params), **self.law.values,
                T_c: self.settings.control_period}

    @property
    def rows(self) -> tuple[str, ...]:
        """Names of the per-sample arrays every backend returns, in order: the states,
        the command ``u``, the force reaching the plant ``u_applied``, the law's signals,
        the plant's outputs."""
        return (*self.plant.state_names, "u", "u_applied", *self.law.signals,
                *self.plant.outputs)

    def substituted(self, expr) -> sp.Expr:
        """``expr`` with the command symbol ``u`` replaced by the law's command (for
        memory updates and signals, which may use the period's command)."""
        return as_expression(expr, "expression").xreplace({u: self.law.command})

    def parameters(self) -> dict:
        """Every number of the plant, the settings and the controller, flat, with the
        plant's name and what the law reports (an LQR gain, …): the ``parameters`` of the
        JSON."""
        return {**self.plant_params.as_dict(), **self.settings.as_dict(),
                **self.params.as_dict(), **self.law.reported}

    @property
    def label(self) -> str:
        return self.controller.label


@lru_cache(maxsize=64)
def _field_names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


def _one_step(settings: SimulationSettings) -> SimulationSettings:
    return settings if settings.duration == settings.dt else SimulationSettings(
        dt=settings.dt, control_period=settings.control_period, tau=settings.tau,
        duration=settings.dt)


@lru_cache(maxsize=256)
def _law(controller: Controller, plant: Plant, plant_params: Parameters, params: Parameters,
         settings: SimulationSettings) -> Law:
    """The law, built once per plant, controller and numbers (laws may depend on ``dt``, the
    control period and the delay, never on the duration: ``settings`` has one step)."""
    return controller.law(plant, plant_params, params, settings)
