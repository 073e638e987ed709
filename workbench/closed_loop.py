"""A closed loop: one plant, one controller, their numbers and the discrete-time contract.

:class:`ClosedLoop` is the one object the consumers take: the simulation backends
(:func:`workbench.sim.simulation.simulate`), the casadi Functions
(:func:`workbench.codegen.casadi_loop.casadi_functions`), the embedded C package
(:func:`workbench.codegen.package.write_package`), the linearisation
(:func:`workbench.lti.linear_loop.linearize`, with its exact-delay responses) and the
delay margin (:func:`workbench.lti.margins.delay_margin`). It sits below all of them:
they import it, it imports none of them, so those are functions of a loop rather than
methods of it. Nothing downstream asks which controller or plant it holds.

A loop is two things: its **numbers** (:attr:`ClosedLoop.numbers`, the law's numbers at
this parameter set, plain Python for the built-in controllers) and its **structure**
(:attr:`ClosedLoop.structure`, a :class:`~workbench.loop_structure.LoopStructure`: names,
the order of the runtime parameter vector, generated code of the law at rest, derived
once per structure and cached). Building a loop of a built-in plant and controller with
a warm cache imports no sympy; the sympy law (:attr:`ClosedLoop.law`) is made only when a
consumer asks for expressions.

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
from typing import TYPE_CHECKING, Any

from workbench.controllers.controller import Controller, LawNumbers
from workbench.controllers.registry import get_controller
from workbench.core.deprecation import deprecated_name, renamed_keyword
from workbench.core.params import Parameters, SimulationSettings, delay_steps
from workbench.models.plant import Plant
from workbench.models.registry import get_plant

if TYPE_CHECKING:
    import numpy as np

__all__ = ["ClosedLoop"]


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """``ClosedLoop(plant, controller, plant_params, controller_params, settings)``.

    The law's numbers and the loop's structure are made when the loop is, so a bad
    parameter, an LQR design that fails or a plant the controller cannot read fails
    here, before any backend runs. Two loops of the same plant and controller objects
    with equal numbers are equal (the compiled forms are cached by loop).

    Attributes
    ----------
    plant : Plant
    controller : Controller
    plant_params : Parameters
        Numbers of the plant (its ``parameters`` dataclass).
    controller_params : Parameters
        Numbers of the controller (its ``parameters`` dataclass).
    settings : SimulationSettings
        ``dt``, control period, delay ``τ`` (a whole number ``d`` of periods), duration.
    numbers : LawNumbers
        The law's numbers at this parameter set (computed).
    """

    plant: Plant
    controller: Controller
    plant_params: Parameters
    controller_params: Parameters
    settings: SimulationSettings = field(default_factory=SimulationSettings)
    numbers: LawNumbers = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.plant_params, self.plant.parameters):
            raise ValueError(f"plant {self.plant.name}: parameters must be a "
                             f"{self.plant.parameters.__name__} "
                             f"(got {type(self.plant_params).__name__})")
        # (Classes are hashable: mypy reads the dataclasses' __eq__ as unhashing them.)
        seen = _parameter_groups(
            type(self.plant_params), type(self.settings),  # type: ignore[arg-type]
            type(self.controller_params), self.controller.name)  # type: ignore[arg-type]
        settings = _one_step(self.settings)
        if self.controller.split:
            numbers = _numbers(self.controller, self.plant, self.plant_params,
                               self.controller_params,
                               settings)
        else:  # the whole law is built to know its numbers: keep it
            law = _law(self.controller, self.plant, self.plant_params, self.controller_params,
                       settings)
            object.__setattr__(self, "_law", law)
            numbers = LawNumbers({str(k): v for k, v in law.values.items()}, law.initial,
                                 law.reported, law.warnings)
        clash = sorted(set(numbers.reported) & set(seen))
        if clash:
            raise ValueError(f"controller {self.controller.name}: reported numbers "
                             f"{', '.join(clash)} clash with parameters of the loop")
        object.__setattr__(self, "numbers", numbers)
        structure = self.structure  # a structural mistake fails here, not in a backend
        if len(numbers.initial) != len(structure.memory):
            raise ValueError(f"controller {self.controller.name}: {len(numbers.initial)} "
                             f"initial memory values for {len(structure.memory)} memory "
                             "symbols")

    @classmethod
    def build(cls, controller: str | Controller, plant: str | Plant = "quarter-car",
              plant_params: Parameters | None = None,
              controller_params: Parameters | None = None,
              settings: SimulationSettings | None = None, *,
              params: Parameters | None = None) -> ClosedLoop:
        """A loop from names (or objects), defaults for everything not given (``params``:
        the former name of ``controller_params``, deprecated)."""
        controller_params = renamed_keyword("ClosedLoop.build", "params", params,
                                            "controller_params", controller_params)
        plant = get_plant(plant)
        controller = get_controller(controller)
        return cls(plant, controller,
                   plant_params if plant_params is not None else plant.parameters(),
                   controller_params if controller_params is not None
                   else controller.default_parameters(),
                   settings if settings is not None else SimulationSettings())

    def replace(self, **changes) -> ClosedLoop:
        """A copy with some of the five inputs changed (the numbers made again; ``params``:
        the former name of ``controller_params``, deprecated)."""
        if "params" in changes:
            changes["controller_params"] = renamed_keyword(
                "ClosedLoop.replace", "params", changes.pop("params"), "controller_params",
                changes.get("controller_params"))
        inputs: dict[str, Any] = {"plant": self.plant, "controller": self.controller,
                                  "plant_params": self.plant_params,
                                  "controller_params": self.controller_params,
                                  "settings": self.settings}
        inputs.update(changes)
        return ClosedLoop(**inputs)

    @property
    def params(self) -> Parameters:
        """The former name of :attr:`controller_params` (deprecated, removed in 0.3.0)."""
        deprecated_name("ClosedLoop", "params", "controller_params")
        return self.controller_params

    # --- identity: equal numbers, same plant and controller objects ----------------------

    def _key(self):
        return (id(self.plant), id(self.controller), self.plant_params, self.controller_params,
                self.settings)

    def __eq__(self, other) -> bool:
        return isinstance(other, ClosedLoop) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    # --- structure and numbers -----------------------------------------------------------

    @property
    def structure(self):
        """The :class:`~workbench.loop_structure.LoopStructure` (names, parameter order,
        generated code of the law at rest), derived once per structure."""
        found = self.__dict__.get("_loop_structure")
        if found is None:
            from workbench.loop_structure import loop_structure
            found = loop_structure(self)
            object.__setattr__(self, "_loop_structure", found)
        return found

    @property
    def law(self):
        """The law on the plant with its numbers (:class:`~workbench.controllers.law.Law`,
        sympy): made when first asked for."""
        law = self.__dict__.get("_law")
        if law is None:
            structure = self.controller.law_structure(self.plant, self.controller_params,
                                                      _one_step(self.settings))
            law = structure.with_numbers(self.numbers)
            object.__setattr__(self, "_law", law)
        return law

    @property
    def numeric_values(self) -> dict[str, float]:
        """The number of every named parameter, by name: the plant's, the law's, ``T_c``."""
        found = self.__dict__.get("_numeric_values")
        if found is None:
            found = {**self.plant.numbers(self.plant_params), **self.numbers.values,
                     "T_c": self.settings.control_period}
            object.__setattr__(self, "_numeric_values", found)
        return found

    @property
    def values(self) -> dict:
        """Numbers of every parameter symbol (sympy keys): the plant's, the law's, ``T_c``."""
        from workbench.controllers.law import T_c
        return {**self.plant.values(self.plant_params), **self.law.values,
                T_c: self.settings.control_period}

    @property
    def parameter_vector(self) -> np.ndarray:
        """``p`` of the compiled forms: the numbers of :attr:`LoopStructure.parameters`,
        in that order (a ``build`` law's literal numbers last)."""
        found = self.__dict__.get("_parameter_vector")
        if found is None:
            import numpy as np
            values = self.numeric_values
            named = [values[name] for name in self.structure.named_parameters]
            literals: tuple[float, ...] = ()
            if self.structure.literals:
                from workbench.controllers.lifting import lifted_law
                literals = lifted_law(self.law).numbers
            found = np.array([*named, *literals], dtype=float)
            found.flags.writeable = False
            object.__setattr__(self, "_parameter_vector", found)
        return found

    @property
    def is_passive(self) -> bool:
        """The law commands no force whatever its numbers (``u ≡ 0``)."""
        return self.structure.passive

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
                # The same loop but its duration: its numbers, structure and law are this
                # loop's, so the copy skips __post_init__ (a sweep asks for a core per
                # point).
                core = object.__new__(ClosedLoop)
                for name, value in self.__dict__.items():
                    if name != "_core":
                        object.__setattr__(core, name, value)
                object.__setattr__(core, "settings", _one_step(self.settings))
            object.__setattr__(self, "_core", core)
        return core

    @property
    def delay_steps(self) -> int:
        """``d = τ / T_c``."""
        return delay_steps(self.settings)

    @property
    def rows(self) -> tuple[str, ...]:
        """Names of the per-sample arrays every backend returns, in order: the states,
        the command ``u``, the force reaching the plant ``u_applied``, the law's signals,
        the plant's outputs."""
        return self.structure.rows

    def substituted(self, expr):
        """``expr`` with the command symbol ``u`` replaced by the law's command (for
        memory updates and signals, which may use the period's command)."""
        from workbench.controllers.law import u
        from workbench.core.expression import as_expression
        return as_expression(expr, "expression").xreplace({u: self.law.command})

    def parameters(self) -> dict:
        """Every number of the plant, the settings and the controller, flat, with the
        plant's name and what the law reports (an LQR gain, …): the ``parameters`` of the
        JSON."""
        return {**self.plant_params.to_dict(), **self.settings.to_dict(),
                **self.controller_params.to_dict(), **self.numbers.reported}

    @property
    def label(self) -> str:
        return self.controller.label


@lru_cache(maxsize=64)
def _field_names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


@lru_cache(maxsize=64)
def _parameter_groups(plant_cls, settings_cls, params_cls, name: str) -> dict[str, str]:
    """``{parameter name: group}`` of a loop's dataclasses, or ``ValueError`` if two groups
    name one parameter alike (checked once per combination of classes)."""
    groups = {"plant": _field_names(plant_cls), "settings": _field_names(settings_cls),
              "controller": _field_names(params_cls), "road": ("speed", "seed")}
    seen: dict[str, str] = {}
    for group, names in groups.items():
        for field_name in names:
            if field_name in seen:
                raise ValueError(f"controller {name}: parameter {field_name!r} of the "
                                 f"{group} clashes with the {seen[field_name]}'s: name it "
                                 "apart (one flag, one JSON key per number)")
            seen[field_name] = group
    return seen


def _one_step(settings: SimulationSettings) -> SimulationSettings:
    return settings if settings.duration == settings.dt else SimulationSettings(
        dt=settings.dt, control_period=settings.control_period, tau=settings.tau,
        duration=settings.dt)


@lru_cache(maxsize=1024)
def _numbers(controller: Controller, plant: Plant, plant_params: Parameters,
             params: Parameters, settings: SimulationSettings) -> LawNumbers:
    """The law's numbers, once per plant, controller and numbers (``settings`` with one
    step: numbers never depend on the duration)."""
    return controller.law_numbers(plant, plant_params, params, settings)


@lru_cache(maxsize=256)
def _law(controller: Controller, plant: Plant, plant_params: Parameters, params: Parameters,
         settings: SimulationSettings):
    """The law of a ``build`` controller, built once per plant, controller and numbers
    (laws may depend on ``dt``, the control period and the delay, never on the duration:
    ``settings`` has one step)."""
    return controller.law(plant, plant_params, params, settings)
