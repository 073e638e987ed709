"""The plant interface: a suspension model as sympy data.

A :class:`Plant` is what every consumer of a model needs and nothing else: its state
symbols, the actuator input (the command that reaches it, ``u(t − τ)``), the road inputs
``q, q̇``, the right-hand side ``ẋ = f(x, u_d, q, q̇)``, named outputs, and the validated
parameter dataclass whose fields are the numbers of its parameter symbols. The simulator,
the C generator and the linearisation are generated from these expressions; none of them
knows which plant it runs.

Examples
--------
>>> from workbench.models.quarter_car import quarter_car
>>> plant = quarter_car()
>>> plant.state_names
('z_s', 'zdot_s', 'z_u', 'zdot_u')
>>> sorted(plant.outputs)
['sprung_acc', 'suspension_travel', 'tire_deflection', 'tire_load']
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields

import numpy as np
import sympy as sp

from workbench.core.expression import as_expression
from workbench.core.params import Parameters

__all__ = ["REQUIRED_OUTPUTS", "Plant"]

#: Outputs every plant names (metrics, tables, the frequency analysis and the LQR cost use
#: them): z̈_s [m/s²], z_s − z_u [m], the dynamic tyre load [N], the tyre deflection
#: z_u − q [m].
REQUIRED_OUTPUTS = ("sprung_acc", "suspension_travel", "tire_load", "tire_deflection")


@dataclass(frozen=True, eq=False)
class Plant:
    """A plant as sympy data (see the module docstring).

    Attributes
    ----------
    name, label : str
        Command-line name (``--plant``) and human-readable name.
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
    parameters : type
        The :class:`workbench.core.params.Parameters` dataclass of its numbers.
    values : callable
        ``values(p) -> {symbol: float}`` for a parameters instance ``p``: the number of
        every parameter symbol in ``rhs`` and ``outputs`` (derived ones included, e.g.
        ``θ = 1/m_s``).
    bounded : tuple of sympy.Symbol
        States whose magnitude beyond the divergence bound ends a run (the positions);
        every state must stay finite.
    static_load : callable
        ``static_load(p)`` [N]: the static tyre load, the scale of the tyre-load metrics
        and the limit of the tyre-load constraint (Eq. 4a).
    tracked : sympy.Symbol or None
        The state the reference ``x1r`` is for (the sprung-mass position); the tracking
        error of the metrics is this state, sampled, minus the reference.
    travel_limit : callable or None
        ``travel_limit(p)`` [m]: the suspension working space of Eq. 4b.
    """

    name: str
    label: str
    states: tuple[sp.Symbol, ...]
    actuator: sp.Symbol
    road: tuple[sp.Symbol, sp.Symbol]
    rhs: tuple[sp.Expr, ...]
    outputs: Mapping[str, sp.Expr]
    parameters: type
    values: Callable[[Parameters], dict[sp.Symbol, float]]
    bounded: tuple[sp.Symbol, ...]
    static_load: Callable[[Parameters], float]
    tracked: sp.Symbol | None = None
    travel_limit: Callable[[Parameters], float] | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if len(self.rhs) != len(self.states):
            raise ValueError(f"plant {self.name}: {len(self.rhs)} right-hand sides for "
                             f"{len(self.states)} states")
        missing = [o for o in REQUIRED_OUTPUTS if o not in self.outputs]
        if missing:
            raise ValueError(f"plant {self.name}: missing outputs {', '.join(missing)}")
        if not issubclass(self.parameters, Parameters):
            raise ValueError(f"plant {self.name}: parameters must be a Parameters dataclass")
        object.__setattr__(self, "rhs", tuple(as_expression(e, f"plant {self.name}: rhs")
                                              for e in self.rhs))
        object.__setattr__(self, "outputs", {k: as_expression(e, f"plant {self.name}: "
                                                                  f"output {k}")
                                             for k, e in self.outputs.items()})
        known = {*self.states, self.actuator, *self.road}
        for what, exprs in (("rhs", self.rhs), ("outputs", tuple(self.outputs.values()))):
            free = set().union(*(e.free_symbols for e in exprs)) - known
            numbers = set(self.values(self.parameters()))
            if free - numbers:
                raise ValueError(f"plant {self.name}: {what} has symbols without a value: "
                                 f"{sorted(map(str, free - numbers))}")

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(str(s) for s in self.states)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(self.outputs)

    def parameter_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in fields(self.parameters))

    def linearization(self, params: Parameters) -> dict[str, np.ndarray]:
        """Jacobians at rest (x = 0, u_d = 0, q = q̇ = 0) with ``params`` substituted.

        Returns ``a`` (n × n), ``b``, ``e_q``, ``e_qd`` (n) and, for the outputs (rows in
        :attr:`outputs` order), ``c`` (m × n), ``d_u``, ``d_q``, ``d_qd`` (m).
        """
        values = self.values(params)
        rest = {s: 0 for s in (*self.states, self.actuator, *self.road)}
        q, qdot = self.road

        def jacobian(exprs, symbols):
            m = sp.Matrix(list(exprs)).jacobian(sp.Matrix(list(symbols)))
            return np.array(m.xreplace(values).xreplace(rest).evalf(), dtype=float)

        outputs = list(self.outputs.values())
        return {
            "a": jacobian(self.rhs, self.states),
            "b": jacobian(self.rhs, [self.actuator])[:, 0],
            "e_q": jacobian(self.rhs, [q])[:, 0],
            "e_qd": jacobian(self.rhs, [qdot])[:, 0],
            "c": jacobian(outputs, self.states),
            "d_u": jacobian(outputs, [self.actuator])[:, 0],
            "d_q": jacobian(outputs, [q])[:, 0],
            "d_qd": jacobian(outputs, [qdot])[:, 0],
        }
