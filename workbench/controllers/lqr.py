"""LQR state feedback, and the same gain on a state predicted over the delay.

* ``lqr`` — ``u = −K x`` with ``K`` the continuous-time LQR gain of the plant linearised at
  rest (road set to zero) for the cost

      J = ∫ w_acc·z̈_s² + w_travel·(z_s − z_u)² + w_tire·(z_u − q)² + w_u·u² dt.

  ``z̈_s = C_a x + D_a u`` depends on the force, so the cost has the cross term:
  with ``y = C x + D u`` (rows z̈_s, travel, tyre deflection; weights ``W``),
  ``Q = Cᵀ W C``, ``N = Cᵀ W D``, ``R = w_u + Dᵀ W D``, and ``K = R⁻¹(Bᵀ P + Nᵀ)`` with
  ``P`` the stabilising solution of ``AᵀP + PA − (PB + N)R⁻¹(BᵀP + Nᵀ) + Q = 0``
  (:func:`scipy.linalg.solve_continuous_are`; ``ValueError`` unless ``A − BK`` is
  Hurwitz). The delay is ignored in the design.
* ``lqr-predictor`` — the same ``K`` on the state predicted ``d`` periods ahead, the
  textbook compensation of a known input delay:

      x̂_{k+d} = A_d^d x_k + Σ_{i=0}^{d−1} A_d^{d−1−i} B_d u_{k−d+i},

  ``A_d = e^{A T_c}``, ``B_d = ∫_0^{T_c} e^{A s} ds B`` (the exact zero-order-hold
  discretisation over the control period). The sum is the law's memory ``S_k`` (n
  values, 0 at the start: the commands before t = 0 are 0), updated with the command
  reaching the plant: ``S_{k+1} = A_d S_k − A_d^d B_d u_{k−d} + B_d u_k`` — the sum at
  every k, with n memory values instead of a buffer of d commands. The recursion only
  realises the finite sum; its rounding errors are propagated by ``A_d``, whose
  eigenvalues lie inside the unit circle because the passive car is damped, so they do
  not accumulate. With ``d = 0`` it is ``lqr``.

Both are declared by structure and numbers (:mod:`workbench.controllers.controller`): the
gain (and the predictor's ``K·A_d^d``, ``A_d``, ``A_d^d B_d``, ``B_d``) are symbols, so the
expressions are the same for every parameter set (derived once per plant, one compiled
library for all), and a new parameter set costs one Riccati solve from the plant's
generated Jacobians (scipy, imported then), no sympy.

  The prediction is exact for the linear plant with no road. The road is not predicted
  (the law cannot read it): over the horizon the model sees ``q = 0``, so a wheel at
  height ``z_u`` resting on a road at the same height is predicted to spring back
  towards 0 (by ≈ ``(k_u/m_u)·τ²/2 ≈ 20 %`` of ``z_u`` in τ = 10 ms on the paper's car),
  and the large gains on ``z_u`` turn that error into force. On the paper's car and
  τ = 10 ms the predictor is therefore *worse* for comfort than ``lqr`` ignoring the
  delay, on both roads of Table 3 (:mod:`workbench.explore.baselines`): a finding about
  the textbook predictor on a road-driven plant, not a bug.

Examples
--------
>>> from workbench.models.registry import get_plant
>>> numbers = LQR.law_numbers(get_plant("quarter-car"))
>>> len(numbers.reported["gain"])
4
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from workbench.controllers.controller import Controller, LawNumbers
from workbench.core.params import Interval, Parameters, delay_steps

if TYPE_CHECKING:
    import numpy as np

__all__ = ["LQR", "LQR_PREDICTOR", "LqrParameters", "lqr_gain", "zoh"]

#: Outputs of the cost, in the order of the weights w_acc, w_travel, w_tire.
COST_OUTPUTS = ("sprung_acc", "suspension_travel", "tire_deflection")


@dataclass(frozen=True)
class LqrParameters(Parameters):
    """Weights of the LQR cost (see the module docstring).

    Attributes
    ----------
    w_acc : float
        Weight on z̈_s² [1/(m/s²)²].
    w_travel : float
        Weight on (z_s − z_u)² [1/m²].
    w_tire : float
        Weight on the tyre deflection (z_u − q)² [1/m²].
    w_u : float
        Weight on u² [1/N²], > 0.

    Defaults, by the criterion of :mod:`workbench.explore.baselines`
    (:func:`~workbench.explore.baselines.lqr_default`): the best comfort (smallest RMS sprung
    acceleration on Table 3's ISO 8608 class C road, τ = 0.01 s in the loop, the ``lqr``
    law on the paper's car) among the weights whose RMS suspension travel does not exceed
    the passive car's. ``w_acc = 1`` sets the scale; ``w_tire = 2470`` is Bryson's
    ``1/δ²`` with δ = 20.1 mm the static tyre deflection (a deflection at which the wheel
    would lift off weighs as 1 m/s²); ``w_u = 1e-8`` is 0.1 % of the weight
    ``w_acc/m_s²`` the force already carries through ``z̈_s``, so the force is nearly free
    and the travel is what limits the design. ``w_travel`` is then searched on a log
    scale (1 … 1e7): the comfort is *not* monotone in it (better, down to 0.552 m/s²,
    below ≈ 200, where the travel exceeds the limit); it has a flat minimum at ≈ 8900
    (0.567 m/s² against the passive 1.065) just above the value where the travel reaches
    the limit (≈ 8700), and ``w_travel = 8910`` (3 digits) keeps the travel at 12.265 mm
    against 12.280 mm. The delay margin of ``lqr`` there is 0.104 s. The predictor shares
    these weights (0.700 m/s², 10.0 mm there; its own best, w_travel ≈ 11 600, is no
    better: 0.698 m/s²). Designed on the paper's car: on the actuator plant ``R = w_u``
    alone, the same weights give gains ≈ 30 times larger and a delay margin of 0.9 ms,
    below the paper's τ — that plant needs its own weights.
    """

    w_acc: float = 1.0
    w_travel: float = 8910.0
    w_tire: float = 2470.0
    w_u: float = 1e-8

    ranges: ClassVar[dict[str, Interval]] = {
        "w_acc": Interval(0.0, 1e12, "1/(m/s²)²"), "w_travel": Interval(0.0, 1e12, "1/m²"),
        "w_tire": Interval(0.0, 1e12, "1/m²"),
        "w_u": Interval(0.0, 1e6, "1/N²", open_low=True)}


def lqr_gain(plant, plant_params, params: LqrParameters) -> np.ndarray:
    """``K`` (n) of ``u = −K x`` for the plant linearised at rest (module docstring)."""
    return _gain(plant, plant.linearization(plant_params), params)


def _gain(plant, lin: dict, params: LqrParameters) -> np.ndarray:
    """:func:`lqr_gain` from the plant's linearisation ``lin`` (computed once per law)."""
    import numpy as np
    from scipy import linalg  # the Riccati solver: only when a gain is designed
    a, b = lin["a"], lin["b"][:, None]
    rows = [list(plant.output_names).index(name) for name in COST_OUTPUTS]
    c, d = lin["c"][rows], lin["d_u"][rows][:, None]
    w = np.diag([params.w_acc, params.w_travel, params.w_tire])
    q, n = c.T @ w @ c, c.T @ w @ d
    r = np.array([[params.w_u]]) + d.T @ w @ d
    try:
        p = linalg.solve_continuous_are(a, b, q, r, s=n)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"lqr: no stabilising Riccati solution for these weights ({exc})"
                         ) from exc
    k = np.linalg.solve(r, b.T @ p + n.T)[0]
    if not np.all(np.isfinite(k)):
        raise ValueError("lqr: the gain is not finite for these weights")
    # The solver can return a non-stabilising solution of an ill-conditioned problem
    # without complaint: the gain is only an LQR gain if the loop it closes is stable.
    if np.max(np.linalg.eigvals(a - b @ k[None, :]).real) >= 0:
        raise ValueError("lqr: the Riccati solution does not stabilise the plant for these "
                         "weights")
    return k


def zoh(a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation ``(A_d, B_d)`` over ``period`` (one matrix
    exponential of the augmented ``[[A, B], [0, 0]]``)."""
    import numpy as np
    from scipy import linalg
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n], m[:n, n] = a, b
    e = linalg.expm(m * period)
    return e[:n, :n], e[:n, n]


def _gain_names(n: int) -> tuple[str, ...]:
    return tuple(f"lqr_gain_{i}" for i in range(n))


def _lqr_structure(plant, params, settings):
    import sympy as sp

    from workbench.controllers.law import Law
    # The gain as symbols (lqr_gain_0, …): the expressions are the same for every weight
    # and plant number, so one compiled library serves them all.
    gain = [sp.Symbol(name, real=True) for name in _gain_names(len(plant.states))]
    command = -sum((g * x for g, x in zip(gain, plant.states, strict=True)), sp.Integer(0))
    return Law(command=command, parameters=tuple(gain))


def _lqr_numbers(plant, plant_params, params, settings) -> LawNumbers:
    k = lqr_gain(plant, plant_params, params)
    return LawNumbers(values=dict(zip(_gain_names(k.size), map(float, k), strict=True)),
                      reported={"gain": [float(v) for v in k]})


def _predictor_names(n: int) -> dict[str, tuple[str, ...]]:
    """The names of the predictor's numbers for ``n`` states ("predictor_" apart from a
    plant's symbols): K, K·A_d^d (the gain on the sampled state), A_d (row by row),
    A_d^d B_d (the weight of the command leaving), B_d."""
    def row(name):
        return tuple(f"predictor_{name}_{i}" for i in range(n))
    return {"gain": row("K"), "ahead": row("KA"),
            "a_d": sum((row(f"A_d_{i}") for i in range(n)), ()), "leaving": row("AB"),
            "b_d": row("B_d")}


def _predictor_structure(plant, params, settings):
    import sympy as sp

    from workbench.controllers.law import Law, u
    if delay_steps(settings) == 0:  # nothing to predict
        return _lqr_structure(plant, params, settings)
    n = len(plant.states)
    names = _predictor_names(n)
    symbol = {k: [sp.Symbol(name, real=True) for name in v] for k, v in names.items()}
    memory = tuple(sp.Symbol(f"prediction_{i}", real=True) for i in range(n))
    s = sp.Matrix(memory)
    # u = −K x̂_{k+d} = −(K A_d^d) x_k − K S_k.
    command = -(sp.Matrix([symbol["ahead"]]) * sp.Matrix(plant.states)
                + sp.Matrix([symbol["gain"]]) * s)[0]
    # S_{k+1} = A_d S_k − A_d^d B_d u_{k−d} + B_d u_k: the oldest command leaves the
    # window, this period's enters it (u_{k−d} is the plant's actuator symbol).
    a_d = sp.Matrix(n, n, symbol["a_d"])
    update = (a_d * s - sp.Matrix(symbol["leaving"]) * plant.actuator
              + sp.Matrix(symbol["b_d"]) * u)
    return Law(command=command, memory=memory, initial=(0.0,) * n, update=tuple(update),
               parameters=tuple(s for row in symbol.values() for s in row))


def _predictor_numbers(plant, plant_params, params, settings) -> LawNumbers:
    import numpy as np
    d = delay_steps(settings)
    if d == 0:
        return _lqr_numbers(plant, plant_params, params, settings)
    lin = plant.linearization(plant_params)
    k = _gain(plant, lin, params)
    a_d, b_d = zoh(lin["a"], lin["b"], settings.control_period)
    a_dd = np.linalg.matrix_power(a_d, d)
    names = _predictor_names(k.size)
    numbers = {"gain": k, "ahead": k @ a_dd, "a_d": a_d.ravel(), "leaving": a_dd @ b_d,
               "b_d": b_d}
    values = {name: float(v) for key, row in names.items()
              for name, v in zip(row, numbers[key], strict=True)}
    return LawNumbers(values=values, initial=(0.0,) * k.size,
                      reported={"gain": [float(v) for v in k]})


def _predictor_key(params, settings) -> tuple:
    return (delay_steps(settings) == 0,)


LQR = Controller("lqr", "LQR", parameters=LqrParameters,
                 description="u = −K x, K the LQR gain of the plant linearised at rest",
                 structure=_lqr_structure, numbers=_lqr_numbers, source_key=("lqr",))
LQR_PREDICTOR = Controller("lqr-predictor", "LQR with a state predictor",
                           parameters=LqrParameters,
                           description="the LQR gain on the state predicted over the delay "
                           "with the exact discretised model (the textbook predictor)",
                           structure=_predictor_structure, numbers=_predictor_numbers,
                           structure_key=_predictor_key, source_key=("lqr-predictor",))
