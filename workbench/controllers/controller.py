"""The controller interface: a sampled-data law, declared without sympy.

A :class:`Controller` declares its name, its parameters (a validated dataclass) and how it
makes its law (:class:`workbench.controllers.law.Law`, sympy data: the command, the memory
update, the logged signals) for a plant. Two forms:

* **structure and numbers** (the built-in controllers): ``structure(plant, params,
  settings)`` returns the law's expressions with its numbers as symbols (the same for
  every parameter set of one structure: sympy, derived once and cached), and
  ``numbers(plant, plant_params, params, settings)`` returns a :class:`LawNumbers` —
  the number of each symbol by name, the initial memory, what to report, warnings —
  in plain Python (a new parameter set costs microseconds, no sympy). A law designed on
  the plant (LQR) reads the plant's Jacobians at rest there
  (:meth:`workbench.models.plant.Plant.linearization`, generated code);
* **build** (the simplest plug-in): ``build(plant, plant_params, params, settings)``
  returns the whole law with its numbers, every time (sympy at every new parameter set).

Everything a law may read, and the symbols ``u``, ``I``, ``x1r``…, ``T_c``, are in
:mod:`workbench.controllers.law` (also importable from here, for plug-ins written
against this module).

Examples
--------
>>> from workbench.controllers.registry import get_controller
>>> get_controller("skyhook").parameter_names()
('c_sky',)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING

from workbench.core.params import Parameters, SimulationSettings

if TYPE_CHECKING:  # imported lazily by __getattr__ below (sympy)
    from workbench.controllers.law import REFERENCE, I, Law, T_c, u, x1r, x1r_ddot, x1r_dot

__all__ = ["REFERENCE", "Controller", "I", "Law", "LawNumbers", "NoParameters", "T_c", "u",
           "x1r", "x1r_ddot", "x1r_dot"]

#: Names re-exported lazily from :mod:`workbench.controllers.law` (sympy).
_LAW_NAMES = ("REFERENCE", "I", "Law", "T_c", "u", "x1r", "x1r_ddot", "x1r_dot")


def __getattr__(name: str):
    if name in _LAW_NAMES:
        from workbench.controllers import law
        return getattr(law, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class NoParameters(Parameters):
    """The parameters of a controller that has none."""


@dataclass(frozen=True)
class LawNumbers:
    """The numbers of one law at one parameter set (plain Python).

    Attributes
    ----------
    values : Mapping[str, float]
        The number of each of the law's own parameter symbols, by the symbol's name.
    initial : tuple of float
        The initial memory ``m_0``.
    reported : Mapping[str, object]
        Numbers computed for this parameter set (an LQR gain), for the JSON.
    warnings : tuple of str
        What makes this law doubtful on this plant, one sentence each.
    """

    values: Mapping[str, float] = field(default_factory=dict)
    initial: tuple[float, ...] = ()
    reported: Mapping[str, object] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        values = {str(k): float(v) for k, v in self.values.items()}
        initial = tuple(float(v) for v in self.initial)
        bad = [f"{k} = {v!r}" for k, v in values.items() if not math.isfinite(v)]
        bad += [f"initial memory {v!r}" for v in initial if not math.isfinite(v)]
        if bad:
            raise ValueError(f"law: numbers must be finite (got {', '.join(bad)})")
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "initial", initial)
        object.__setattr__(self, "reported", dict(self.reported))
        object.__setattr__(self, "warnings", tuple(self.warnings))


@dataclass(frozen=True, eq=False)
class Controller:
    """A controller: its name, its parameters and how it makes its law for a plant.

    ``Controller(name, label, build, parameters, description)`` — or, instead of
    ``build``, ``structure=`` and ``numbers=`` (see the module docstring).

    Attributes
    ----------
    name, label : str
        Command-line name (``--controller``) and human-readable name.
    build : callable or None
        ``build(plant, plant_params, params, settings) -> Law``.
    parameters : type
        Its :class:`workbench.core.params.Parameters` dataclass (default
        :class:`NoParameters`).
    description : str
        One sentence for ``--help`` and the docs.
    structure : callable or None
        ``structure(plant, params, settings) -> Law`` with the law's own numbers as the
        symbols of its ``parameters``; it may read only what :attr:`structure_key`
        gives of ``params`` and ``settings`` (the choices that change its expressions).
    numbers : callable or None
        ``numbers(plant, plant_params, params, settings) -> LawNumbers``, no sympy.
    structure_key : callable or None
        ``structure_key(params, settings) -> tuple``: what of the parameters and
        settings changes the expressions (default: the values of the parameters'
        choice fields, e.g. ``e2_theta``).
    source_key : tuple or None
        What identifies a controller of the workbench's own sources (the built-in ones):
        its loops' derived forms are then cached on disk and read without sympy.
    """

    name: str
    label: str
    build: Callable | None = None
    parameters: type = NoParameters
    description: str = ""
    structure: Callable | None = None
    numbers: Callable | None = None
    structure_key: Callable | None = None
    source_key: tuple | None = None

    @property
    def own_source_key(self) -> tuple | None:
        """:attr:`source_key` if this controller is the workbench's own code, with the
        names of its functions (:func:`workbench.core.source_digest.own_source_key`); else
        None (its loops are then keyed by their expressions)."""
        from workbench.core.source_digest import own_source_key
        return own_source_key(self.source_key, (self.build, self.structure, self.numbers,
                                                self.structure_key))

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError("controller: name must be a non-empty string")
        if not (isinstance(self.parameters, type) and issubclass(self.parameters, Parameters)):
            raise ValueError(f"controller {self.name}: parameters must be a Parameters "
                             "dataclass (workbench.core.params.Parameters)")
        split = (self.structure is not None, self.numbers is not None)
        if self.build is not None and any(split):
            raise ValueError(f"controller {self.name}: give build, or structure and "
                             "numbers, not both")
        if self.build is None and not all(split):
            raise ValueError(f"controller {self.name}: give build, or both structure and "
                             "numbers")

    @property
    def split(self) -> bool:
        """Whether it is declared by ``structure`` and ``numbers``."""
        return self.build is None

    def parameter_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in fields(self.parameters))

    def default_parameters(self) -> Parameters:
        """Its parameters at their defaults (``ValueError`` if the dataclass is unusable:
        a field without a default or a range)."""
        try:
            return self.parameters()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"controller {self.name}: its parameters "
                             f"{self.parameters.__name__} cannot be built with their "
                             f"defaults ({exc})") from exc

    def key_of(self, params: Parameters, settings: SimulationSettings) -> tuple:
        """What of ``params`` and ``settings`` changes the law's expressions."""
        if self.structure_key is not None:
            return tuple(self.structure_key(params, settings))
        return tuple((name, getattr(params, name)) for name in type(params).choices)

    def _defaults(self, plant, plant_params, params, settings):
        plant_params = plant_params if plant_params is not None else plant.parameters()
        params = params if params is not None else self.default_parameters()
        settings = settings if settings is not None else SimulationSettings()
        if not isinstance(params, self.parameters):
            raise ValueError(f"controller {self.name}: parameters must be a "
                             f"{self.parameters.__name__} (got {type(params).__name__})")
        return plant_params, params, settings

    def _call(self, what: str, function, *args):
        """``function(*args)``, its failures one ValueError naming the controller."""
        try:
            return function(*args)
        except ValueError as exc:
            message = str(exc)
            raise ValueError(message if self.name in message else
                             f"controller {self.name}: {message}") from exc
        except Exception as exc:  # a plug-in's own bug: say whose, in one line
            first = (str(exc).splitlines() or [""])[0]
            raise ValueError(f"controller {self.name}: {what} raised "
                             f"{type(exc).__name__}: {first}") from exc

    def law_numbers(self, plant, plant_params: Parameters | None = None,
                    params: Parameters | None = None,
                    settings: SimulationSettings | None = None) -> LawNumbers:
        """The :class:`LawNumbers` on ``plant`` (no sympy for a split controller; a
        ``build`` controller builds its law)."""
        plant_params, params, settings = self._defaults(plant, plant_params, params, settings)
        if not self.split:
            law = self.law(plant, plant_params, params, settings)
            return LawNumbers({str(k): v for k, v in law.values.items()}, law.initial,
                              law.reported, law.warnings)
        numbers = self._call("its numbers", self.numbers, plant, plant_params, params,
                             settings)
        if not isinstance(numbers, LawNumbers):
            raise ValueError(f"controller {self.name}: numbers must return a LawNumbers "
                             f"(got {type(numbers).__name__})")
        return numbers

    def law_structure(self, plant, params: Parameters | None = None,
                      settings: SimulationSettings | None = None):
        """The law's expressions with its numbers as symbols (a split controller only),
        checked, once per plant and :meth:`key_of`."""
        if not self.split:
            raise ValueError(f"controller {self.name}: declared by build, it has no "
                             "structure apart from its numbers")
        params = params if params is not None else self.default_parameters()
        settings = settings if settings is not None else SimulationSettings()
        return _structure(self, plant, self.key_of(params, settings), params, settings)

    def law(self, plant, plant_params: Parameters | None = None,
            params: Parameters | None = None,
            settings: SimulationSettings | None = None):
        """The whole law on ``plant`` (defaults for everything not given), checked."""
        from workbench.controllers.law import Law
        plant_params, params, settings = self._defaults(plant, plant_params, params, settings)
        if self.split:
            structure = self.law_structure(plant, params, settings)
            numbers = self.law_numbers(plant, plant_params, params, settings)
            if len(numbers.initial) != len(structure.memory):
                raise ValueError(f"controller {self.name}: {len(numbers.initial)} initial "
                                 f"memory values for {len(structure.memory)} memory symbols")
            return structure.with_numbers(numbers)
        law = self._call("building its law", self.build, plant, plant_params, params,
                         settings)
        if not isinstance(law, Law):
            raise ValueError(f"controller {self.name}: build must return a Law "
                             f"(got {type(law).__name__})")
        law.check(plant, self.name)
        return law


#: Checked law structures by (controller, plant, key of the choices).
_STRUCTURES: dict[tuple, object] = {}


def _structure(controller: Controller, plant, key: tuple, params, settings):
    """The checked law structure of ``controller`` on ``plant`` for ``key`` (``params`` and
    ``settings`` are any parameter set of that key), built once per key."""
    from workbench.controllers.law import Law
    memo = (id(controller), id(plant), key)
    found = _STRUCTURES.get(memo)
    if found is not None and found[0] is controller and found[1] is plant:
        return found[2]
    law = controller._call("its structure", controller.structure, plant, params, settings)
    if not isinstance(law, Law):
        raise ValueError(f"controller {controller.name}: structure must return a Law "
                         f"(got {type(law).__name__})")
    law.check(plant, controller.name)
    if len(_STRUCTURES) >= 1024:
        _STRUCTURES.clear()
    _STRUCTURES[memo] = (controller, plant, law)  # the objects keep their ids unique
    return law
