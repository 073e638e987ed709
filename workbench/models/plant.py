"""The plant interface: a suspension model, declared without sympy, defined in sympy.

A :class:`Plant` is what every consumer of a model needs and nothing else. It has two
halves:

* its **declaration**, plain Python: the name and label, the validated parameter
  dataclass, ``numbers(params)`` (the number of every parameter symbol, by name, derived
  ones included: θ = 1/m_s), the static tyre load and the working space;
* its **symbolic source**, ``model()`` → :class:`PlantModel` (sympy data: the state
  symbols, the actuator input — the command that reaches it, ``u(t − τ)`` — the road inputs
  ``q, q̇``, the right-hand side ``ẋ = f(x, u_d, q, q̇)``, named outputs), built the first
  time it is asked for.

What follows from the source alone is derived once and cached (:class:`PlantShape`: the
names; :meth:`Plant.linearization`: the Jacobians at rest as generated numeric code of
the parameters), on disk for the built-in plants (keyed by the workbench's sources,
:mod:`workbench.core.source_digest`), so a command that only needs names or Jacobians at
new numbers never imports sympy. The simulator, the C generator and the linearisation are
generated from the expressions; none of them knows which plant it runs.

Examples
--------
>>> from workbench.models.registry import get_plant
>>> plant = get_plant("quarter-car")
>>> plant.state_names
('z_s', 'zdot_s', 'z_u', 'zdot_u')
>>> sorted(plant.output_names)
['sprung_acc', 'suspension_travel', 'tire_deflection', 'tire_load']
>>> round(float(plant.linearization(plant.parameters())["a"][1, 0]), 4)  # -k_s/m_s
-61.7284
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

from workbench.core.params import Parameters

if TYPE_CHECKING:
    import numpy as np

__all__ = ["REQUIRED_OUTPUTS", "Plant", "PlantModel", "PlantShape"]

#: Outputs every plant names (metrics, tables, the frequency analysis and the LQR cost use
#: them): z̈_s [m/s²], z_s − z_u [m], the dynamic tyre load [N], the tyre deflection
#: z_u − q [m].
REQUIRED_OUTPUTS = ("sprung_acc", "suspension_travel", "tire_load", "tire_deflection")
#: The matrices of :meth:`Plant.linearization`, in the order they are generated.
LINEARIZATION = ("a", "b", "e_q", "e_qd", "c", "d_u", "d_q", "d_qd")


@dataclass(frozen=True, eq=False)
class PlantModel:
    """The symbolic source of a plant (sympy data).

    Attributes
    ----------
    states : tuple of sympy.Symbol
        State vector ``x``.
    actuator : sympy.Symbol
        The command reaching the plant, ``u(t − τ)`` (held over a control period).
    road : tuple of sympy.Symbol
        ``(q, q̇)``: road displacement [m] and velocity [m/s].
    rhs : tuple of sympy.Expr
        ``ẋ = f(x, u_d, q, q̇)``, one entry per state.
    outputs : Mapping[str, sympy.Expr]
        Named outputs in ``x, u_d, q, q̇``; at least :data:`REQUIRED_OUTPUTS`.
    symbols : Mapping[str, sympy.Symbol]
        The parameter symbols, by the names :attr:`Plant.numbers` gives their numbers
        under (a law may use them: the nominal numbers of a model-based law).
    bounded : tuple of sympy.Symbol
        States whose magnitude beyond the divergence bound ends a run (the positions);
        every state must stay finite.
    tracked : sympy.Symbol or None
        The state the reference ``x1r`` is for (the sprung-mass position).
    """

    states: tuple
    actuator: object
    road: tuple
    rhs: tuple
    outputs: Mapping[str, object]
    symbols: Mapping[str, object]
    bounded: tuple = ()
    tracked: object = None


@dataclass(frozen=True)
class PlantShape:
    """The names of a plant, derived from its source once (no sympy needed to read them).

    Attributes
    ----------
    states, outputs, parameters : tuple of str
        State, output and parameter-symbol names, in order.
    actuator : str
        Name of the command reaching the plant.
    bounded : tuple of int
        Indices of the bounded states.
    tracked : int or None
        Index of the tracked state.
    """

    states: tuple[str, ...]
    outputs: tuple[str, ...]
    parameters: tuple[str, ...]
    actuator: str
    bounded: tuple[int, ...]
    tracked: int | None

    def to_json(self) -> bytes:
        return json.dumps({f.name: getattr(self, f.name) for f in fields(self)}).encode()

    @classmethod
    def from_json(cls, data: bytes) -> PlantShape:
        doc = json.loads(data)
        return cls(tuple(doc["states"]), tuple(doc["outputs"]), tuple(doc["parameters"]),
                   str(doc["actuator"]), tuple(int(i) for i in doc["bounded"]),
                   None if doc["tracked"] is None else int(doc["tracked"]))


@dataclass(frozen=True, eq=False)
class Plant:
    """A plant: its declaration and its symbolic source (see the module docstring).

    Attributes
    ----------
    name, label : str
        Command-line name (``--plant``) and human-readable name.
    parameters : type
        The :class:`workbench.core.params.Parameters` dataclass of its numbers.
    numbers : callable
        ``numbers(p) -> {name: float}`` for a parameters instance ``p``: the number of
        every parameter symbol of the source, by the symbol's name (derived ones
        included, e.g. ``theta = 1/m_s``). Plain Python: no sympy.
    model : callable
        ``model() -> PlantModel``: the symbolic source (called once, when first needed).
    static_load : callable
        ``static_load(p)`` [N]: the static tyre load, the scale of the tyre-load metrics
        and the limit of the tyre-load constraint (Eq. 4a).
    travel_limit : callable or None
        ``travel_limit(p)`` [m]: the suspension working space of Eq. 4b.
    actuator_rating : callable or None
        ``actuator_rating(p) -> (u_max [N], u_rate_max [N/s])``: the largest force of the
        actuator either way and its fastest change, the embedded controller's default
        command limits (:func:`workbench.codegen.write_package`). ``None``: the plant
        declares none, and a package of it needs them given.
    description : str
    source_key : tuple or None
        What identifies the source among the workbench's own (the built-in plants): the
        derived forms are then cached on disk under it and the workbench's source digest,
        and read back without sympy. ``None`` (any other plant): they are derived from
        the expressions themselves, keyed by them, in each process.
    """

    name: str
    label: str
    parameters: type
    numbers: Callable[[Parameters], Mapping[str, float]]
    model: Callable[[], PlantModel]
    static_load: Callable[[Parameters], float]
    travel_limit: Callable[[Parameters], float] | None = None
    actuator_rating: Callable[[Parameters], tuple[float, float]] | None = None
    description: str = ""
    source_key: tuple | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.parameters, type) and issubclass(self.parameters, Parameters)):
            raise ValueError(f"plant {self.name}: parameters must be a Parameters dataclass")

    # --- the symbolic source, checked once ------------------------------------------------

    @property
    def symbolic(self) -> PlantModel:
        """The :class:`PlantModel`, built and checked on first use."""
        model = self.__dict__.get("_symbolic")
        if model is None:
            model = _checked(self, self.model())
            object.__setattr__(self, "_symbolic", model)
        return model

    @property
    def states(self) -> tuple:
        return self.symbolic.states

    @property
    def actuator(self):
        return self.symbolic.actuator

    @property
    def road(self) -> tuple:
        return self.symbolic.road

    @property
    def rhs(self) -> tuple:
        return self.symbolic.rhs

    @property
    def outputs(self) -> Mapping:
        return self.symbolic.outputs

    @property
    def bounded(self) -> tuple:
        return self.symbolic.bounded

    @property
    def tracked(self):
        return self.symbolic.tracked

    def values(self, params: Parameters) -> dict:
        """``{symbol: number}`` of every parameter symbol (sympy keys)."""
        numbers = self.numbers(params)
        return {symbol: float(numbers[name]) for name, symbol in self.symbolic.symbols.items()}

    # --- what is derived from the source once ---------------------------------------------

    @property
    def key(self) -> str:
        """The cache key of this plant's derived forms (see :attr:`source_key`)."""
        key = self.__dict__.get("_key")
        if key is None:
            from workbench.core.source_digest import derivation_key
            if self.own_source_key is not None:
                key = "plant-" + derivation_key("plant", self.own_source_key)
            else:
                import sympy as sp
                m = self.symbolic
                key = "plant-" + derivation_key("plant-symbolic", sp.srepr(
                    (m.states, m.actuator, m.road, m.rhs, tuple(m.outputs.items()),
                     tuple(m.symbols.items()), m.bounded, m.tracked)))
            object.__setattr__(self, "_key", key)
        return key

    @property
    def own_source_key(self) -> tuple | None:
        """:attr:`source_key` if this plant is the workbench's own code, with the names of
        its functions (:func:`workbench.core.source_digest.own_source_key`); else None."""
        from workbench.core.source_digest import own_source_key
        return own_source_key(self.source_key, (self.model, self.numbers, self.static_load,
                                                self.travel_limit))

    @property
    def shape(self) -> PlantShape:
        """The :class:`PlantShape` (from the cache for a built-in plant: no sympy)."""
        shape = self.__dict__.get("_shape")
        if shape is None:
            shape = self._derived_shape()
            object.__setattr__(self, "_shape", shape)
        return shape

    def _derived_shape(self) -> PlantShape:
        from workbench.core.cache import Store
        if self.own_source_key is not None:
            store, name = Store("forms"), f"{self.key}.shape.json"
            data = store.load(name)
            if data is not None:
                try:
                    return PlantShape.from_json(data)
                except (ValueError, KeyError, TypeError):
                    pass
        m = self.symbolic
        shape = PlantShape(tuple(map(str, m.states)), tuple(m.outputs),
                           tuple(m.symbols), str(m.actuator),
                           tuple(m.states.index(s) for s in m.bounded),
                           None if m.tracked is None else m.states.index(m.tracked))
        if self.own_source_key is not None:
            store.save(name, shape.to_json())
        return shape

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.shape.states

    @property
    def output_names(self) -> tuple[str, ...]:
        return self.shape.outputs

    def parameter_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in fields(self.parameters))

    def linearization(self, params: Parameters) -> dict[str, np.ndarray]:
        """Jacobians at rest (x = 0, u_d = 0, q = q̇ = 0) at the numbers of ``params``.

        Returns ``a`` (n × n), ``b``, ``e_q``, ``e_qd`` (n) and, for the outputs (rows in
        :attr:`outputs` order), ``c`` (m × n), ``d_u``, ``d_q``, ``d_qd`` (m). Generated
        code of the parameters (derived from the source once): no sympy at new numbers.
        """
        import numpy as np
        jacobians = self.forms()["jacobians"]
        try:
            values = jacobians(self.numbers(params))
        except (ArithmeticError, ValueError, TypeError) as exc:
            raise ValueError(f"plant {self.name}: its Jacobians at rest are not numbers at "
                             f"these parameters ({type(exc).__name__}: {exc})") from None
        n, m = len(self.shape.states), len(self.shape.outputs)
        out = {}
        for name, value in zip(LINEARIZATION, values, strict=True):
            array = np.array(value, dtype=float)
            out[name] = array.reshape((n, n) if name == "a" else (m, n) if name == "c"
                                      else (-1,))
        return out

    def forms(self) -> dict[str, Callable]:
        """The generated numeric functions of this plant (``jacobians(v)``)."""
        from workbench.core.cache import Store
        from workbench.core.numeric_code import load_functions
        if self.own_source_key is None:  # derived per process, like the key
            return self._memory_forms()
        return load_functions(Store("forms"), f"{self.key}.py", self._forms_source)

    def _memory_forms(self) -> dict[str, Callable]:
        from workbench.core.numeric_code import load_source
        forms = self.__dict__.get("_forms")
        if forms is None:
            forms = load_source(self._forms_source())
            object.__setattr__(self, "_forms", forms)
        return forms

    def _forms_source(self) -> str:
        import sympy as sp

        from workbench.core.numeric_code import Function, python_source
        m = self.symbolic
        rest = {s: 0 for s in (*m.states, m.actuator, *m.road)}
        q, qdot = m.road
        outputs = list(m.outputs.values())

        def jacobian(exprs, symbols):
            matrix = sp.Matrix(list(exprs)).jacobian(sp.Matrix(list(symbols))).xreplace(rest)
            return [[matrix[i, j] for j in range(matrix.cols)] for i in range(matrix.rows)]

        def column(exprs, symbol):
            return [row[0] for row in jacobian(exprs, [symbol])]

        blocks = [jacobian(m.rhs, m.states), column(m.rhs, m.actuator), column(m.rhs, q),
                  column(m.rhs, qdot), jacobian(outputs, m.states),
                  column(outputs, m.actuator), column(outputs, q), column(outputs, qdot)]
        return python_source([Function("jacobians", blocks)])


def _checked(plant: Plant, model: PlantModel) -> PlantModel:
    """``model`` with its expressions as sympy objects, or ``ValueError`` naming what is
    wrong with it."""
    from workbench.core.expression import as_expression
    name = plant.name
    if not isinstance(model, PlantModel):
        raise ValueError(f"plant {name}: model() must return a PlantModel "
                         f"(got {type(model).__name__})")
    states, rhs = tuple(model.states), tuple(model.rhs)
    if len(rhs) != len(states):
        raise ValueError(f"plant {name}: {len(rhs)} right-hand sides for {len(states)} "
                         "states")
    missing = [o for o in REQUIRED_OUTPUTS if o not in model.outputs]
    if missing:
        raise ValueError(f"plant {name}: missing outputs {', '.join(missing)}")
    rhs = tuple(as_expression(e, f"plant {name}: rhs") for e in rhs)
    outputs = {k: as_expression(e, f"plant {name}: output {k}")
               for k, e in model.outputs.items()}
    symbols = dict(model.symbols)
    numbers = plant.numbers(plant.parameters())
    unnamed = sorted(set(symbols) - set(numbers))
    if unnamed:
        raise ValueError(f"plant {name}: numbers() gives no value for {', '.join(unnamed)}")
    known = {*states, model.actuator, *model.road}
    for what, exprs in (("rhs", rhs), ("outputs", tuple(outputs.values()))):
        free = set().union(*(e.free_symbols for e in exprs)) - known
        if free - set(symbols.values()):
            raise ValueError(f"plant {name}: {what} has symbols without a value: "
                             f"{sorted(map(str, free - set(symbols.values())))}")
    for what, chosen in (("bounded", tuple(model.bounded)),
                         ("tracked", () if model.tracked is None else (model.tracked,))):
        if any(s not in states for s in chosen):
            raise ValueError(f"plant {name}: its {what} states must be states")
    return PlantModel(states, model.actuator, tuple(model.road), rhs, outputs, symbols,
                      tuple(model.bounded), model.tracked)
