"""Frequency domain: any closed loop linearised at rest, with Padé or exact delays (Fig. 3).

Linearisation (:func:`linearize`), from the symbolic data of a
:class:`~workbench.closed_loop.ClosedLoop` only — nothing here asks which plant or
controller it holds — through code generated from them once per structure (the plant's
Jacobians, :meth:`workbench.models.plant.Plant.linearization`, and the law's at rest,
:meth:`workbench.loop_structure.LoopStructure.law_at_rest`): a new parameter set costs
tens of microseconds and no sympy:

* the plant by :meth:`workbench.models.plant.Plant.linearization` (Jacobians at x = 0,
  u_d = 0, q = q̇ = 0; for the paper's car Eq. 2, whose cubic spring has no first-order
  term);
* the law ``u_k = g(x, x1r, ẋ1r, ẍ1r, I, u_{k−d}, m)`` by its Jacobians at x = 0, I = 0,
  reference 0, u_{k−d} = 0 and **the memory frozen at its initial value** — for the
  paper's adaptive laws (Eqs. 5-12) θ̂ frozen at θ̂(0) with the adaptation off: the
  adaptive law (Eq. 11) is a product of small signals, so it has no first-order term.
  Freezing is checked, not assumed: the memory update must be ``m_{k+1} = m_k`` to first
  order at rest (for θ̂ it is); a law whose memory is a dynamic state of the loop (a
  filter, a state predictor) is refused, and so is one whose command reads the arriving command
  ``u_{k−d}`` to first order (it would be a second delay path the model below lacks).

The control period is treated as continuous (the sample-and-hold is not modelled: its
half-period lag is ≈ 0.05 ms at the default T_c = 0.1 ms). The result is, with n plant
states and m outputs (all of the plant's, in its order),

    ẋ = A x + b·u(t − τ) + e_q·q + e_q̇·q̇,      u = K x + k_I·∫_{t−τ}^{t} u ds,
    y = C x + d_u·u(t − τ) + d_q·q + d_q̇·q̇

(k_I = 0 without the compensation of Eq. 6, K = 0 and k_I = 0 for a passive law). In the
Laplace domain the window integral is the operator ``G_I(s) = (1 − e^{−sτ})/s``, analytic
at s = 0 with G_I(0) = τ. Responses are per metre of road displacement q, with q̇ = s·q.

Two delay representations:

* **exact** — ``e^{−jωτ}`` evaluated at each frequency (:meth:`LinearLoop.response`); the
  python-control MIMO FRD of all outputs by :meth:`LinearLoop.frd`;
* **Padé** — ``control.pade(τ, n)`` for ``e^{−sτ}``; the window integral is then realised
  as the proper transfer function ``(den − num)/(s·den)``, the factor ``s`` divided out
  exactly (``den(0) = num(0)``). Both share the denominator, so one realisation of n
  states carries both (the "delay line"). Realising the window instead as
  ``İ = u(t) − u(t−τ)`` would add an integrator whose pole at s = 0 the true operator does
  not have, and every stability or margin computation would see a spurious marginal root
  (a test shows it). :meth:`LinearLoop.statespace` builds the python-control
  ``StateSpace`` with named signals and the single road input q.

Examples
--------
>>> from workbench.closed_loop import ClosedLoop
>>> linear = linearize(ClosedLoop.build("skyhook", "quarter-car-actuator"))
>>> linear.n, linear.outputs
(5, ('sprung_acc', 'suspension_travel', 'tire_load', 'tire_deflection'))
>>> linear.statespace(8).output_labels  # the tyre load has a q̇ term: not in q alone
['sprung_acc', 'suspension_travel', 'tire_deflection']
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from workbench.closed_loop import ClosedLoop

__all__ = ["MAX_PADE_ORDER", "LinearLoop", "linearize", "pade_delay", "pade_window_integral"]

#: Highest Padé order accepted: at 15 the responses here are already exact to 1e-12, and
#: beyond ~20 the coefficients span more decades than double precision resolves
#: (``control.pade`` itself fails with a division by zero from order ~90).
MAX_PADE_ORDER = 20


def pade_delay(tau: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """``control.pade(τ, n)``: numerator and denominator of e^{−sτ} (highest power first)."""
    import control
    if not 1 <= order <= MAX_PADE_ORDER:
        raise ValueError(f"pade_order must be an integer in [1, {MAX_PADE_ORDER}] "
                         f"(got {order!r})")
    num, den = control.pade(tau, order)
    return np.asarray(num, dtype=float), np.asarray(den, dtype=float)


def pade_window_integral(tau: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """``(1 − P(s))/s`` for the Padé approximant ``P = num/den`` of e^{−sτ}, proper.

    ``den − num`` vanishes at s = 0 (both equal ``den(0)``), so ``s`` divides it exactly:
    the returned numerator has degree n − 1 and there is no pole at s = 0.
    """
    num, den = pade_delay(tau, order)
    difference = den - np.pad(num, (den.size - num.size, 0))
    if abs(difference[-1]) > 1e-9 * np.max(np.abs(den)):
        raise ValueError("Padé numerator and denominator differ at s = 0")
    return difference[:-1], den


def _common_denominator_realisation(den, numerators):
    """Controllable canonical form of ``num_i/den`` for several numerators, one state.

    Returns ``(A, B, [C_i], [D_i])`` with ``num_i/den = C_i (sI − A)⁻¹ B + D_i``.
    """
    den = np.asarray(den, dtype=float)
    lead = den[0]
    den = den / lead
    n = den.size - 1
    a = np.zeros((n, n))
    a[0, :] = -den[1:]
    a[1:, :-1] = np.eye(n - 1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    cs, ds = [], []
    for num in numerators:
        num = np.pad(np.asarray(num, dtype=float) / lead, (n + 1 - len(num), 0))
        d = num[0]
        cs.append(num[1:] - d * den[1:])
        ds.append(d)
    return a, b, cs, ds


@dataclass(frozen=True, eq=False)
class LinearLoop:
    """One closed loop linearised at rest (see the module docstring).

    Built by :func:`linearize`; a hand-made one (any n, e.g. for a test) may be built
    directly.

    Attributes
    ----------
    loop : ClosedLoop
        The loop it came from (names and labels; never branched on).
    tau : float
        Delay τ [s] of the responses (of the actuator and of the compensation window).
        The delay margin does not depend on it.
    a, b, e_q, e_qd : numpy.ndarray
        Plant matrices: n × n and n-vectors.
    k, k_i : numpy.ndarray, float
        Control law ``u = K x + k_I·∫u`` (K an n-vector; zeros for a passive law).
    c, d_u, d_q, d_qd : numpy.ndarray
        Outputs ``y = C x + d_u·u(t−τ) + d_q·q + d_q̇·q̇`` (m × n and m-vectors; rows in the
        order of ``outputs``).
    outputs : tuple of str, optional
        The m output names; default: the plant's, in its order.
    """

    loop: ClosedLoop
    tau: float
    a: np.ndarray
    b: np.ndarray
    e_q: np.ndarray
    e_qd: np.ndarray
    k: np.ndarray
    k_i: float
    c: np.ndarray
    d_u: np.ndarray
    d_q: np.ndarray
    d_qd: np.ndarray
    outputs: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        def matrix(name, shape):
            value = np.array(getattr(self, name), dtype=float)  # a copy of its own
            if value.shape != shape:
                raise ValueError(f"LinearLoop: {name} must have shape {shape} "
                                 f"(got {value.shape})")
            value.flags.writeable = False  # linearize caches the loop: shared, so read-only
            object.__setattr__(self, name, value)
        n = np.shape(self.a)[0] if np.ndim(self.a) == 2 else -1
        outputs = self.loop.plant.output_names if self.outputs is None else self.outputs
        object.__setattr__(self, "outputs", tuple(outputs))
        m = len(self.outputs)
        matrix("a", (n, n))
        for name in ("b", "e_q", "e_qd", "k"):
            matrix(name, (n,))
        matrix("c", (m, n))
        for name in ("d_u", "d_q", "d_qd"):
            matrix(name, (m,))
        object.__setattr__(self, "k_i", float(self.k_i))
        object.__setattr__(self, "tau", float(self.tau))

    # --- what it is ---------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of plant states."""
        return self.a.shape[0]

    @property
    def controller(self):
        """The :class:`~workbench.controllers.controller.Controller` of the loop."""
        return self.loop.controller

    @property
    def name(self) -> str:
        return self.loop.controller.name

    @property
    def label(self) -> str:
        return self.loop.controller.label

    @property
    def system_name(self) -> str:
        """The controller's name as python-control accepts it (``.`` of a plug-in's
        ``PATH.py:NAME`` replaced by ``_``: python-control refuses dots in names)."""
        return self.name.replace(".", "_")

    @property
    def is_passive(self) -> bool:
        """No feedback at all to first order (K = 0 and k_I = 0)."""
        return not np.any(self.k) and self.k_i == 0

    @property
    def state_names(self) -> tuple[str, ...]:
        """The plant's state names (``x0``, ``x1``, … for a hand-made loop of other size)."""
        names = self.loop.plant.state_names
        return names if len(names) == self.n else tuple(f"x{i}" for i in range(self.n))

    @property
    def proper_outputs(self) -> tuple[str, ...]:
        """The outputs without a direct q̇ term (``d_q̇ = 0``): those of :meth:`statespace`."""
        return tuple(name for name, d in zip(self.outputs, self.d_qd, strict=True) if d == 0)

    # --- frequency responses -----------------------------------------------------------

    def _solve(self, s: np.ndarray, delay: np.ndarray, window: np.ndarray) -> np.ndarray:
        """Outputs per metre of q at Laplace points ``s``, given e^{−sτ} and G_I there."""
        s = np.asarray(s, dtype=complex)
        # u = K x / (1 − k_I G_I); u(t−τ) = delay·u.
        gain = delay / (1.0 - self.k_i * window)  # u_d = gain · K x
        m = (s[:, None, None] * np.eye(self.n) - self.a
             - gain[:, None, None] * np.outer(self.b, self.k)[None])
        rhs = self.e_q[None, :] + s[:, None] * self.e_qd[None, :]
        x = np.linalg.solve(m, rhs[..., None])[..., 0]
        u_d = gain * (x @ self.k)
        return (x @ self.c.T + u_d[:, None] * self.d_u[None, :] + self.d_q[None, :]
                + s[:, None] * self.d_qd[None, :])

    def response(self, omega, pade_order: int | None = None) -> dict[str, np.ndarray]:
        """Complex responses per metre of road displacement at ``omega`` [rad/s].

        ``pade_order=None`` is the exact delay; an integer uses ``control.pade`` for both
        the actuator delay and the window integral. Keys: :attr:`outputs`, in order.
        """
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        s = 1j * omega
        if pade_order is None:
            delay = np.exp(-s * self.tau)
            with np.errstate(invalid="ignore", divide="ignore"):
                window = np.where(omega == 0, self.tau, (1 - delay) / np.where(s == 0, 1, s))
        else:
            num, den = pade_delay(self.tau, pade_order)
            wnum, wden = pade_window_integral(self.tau, pade_order)
            delay = np.polyval(num, s) / np.polyval(den, s)
            window = np.polyval(wnum, s) / np.polyval(wden, s)
        y = self._solve(s, delay, window)
        return {name: y[:, i] for i, name in enumerate(self.outputs)}

    def frd(self, omega):
        """The exact responses as ONE python-control FRD: every output × the input ``q``.

        Signals are named (``inputs=["q"]``, ``outputs`` = :attr:`outputs`), the system
        by the controller (:attr:`system_name`); the data ``frdata`` has shape
        ``(m, 1, len(omega))``.
        ``omega`` [rad/s] must increase strictly (python-control interpolates in it).
        """
        import control
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        if omega.ndim != 1 or not (np.all(np.isfinite(omega)) and np.all(np.diff(omega) > 0)):
            raise ValueError("omega must be a strictly increasing 1-D array of finite "
                             "frequencies [rad/s]")
        values = self.response(omega)
        data = np.stack([values[name] for name in self.outputs])[:, None, :]
        return control.frd(data, omega, inputs=["q"], outputs=list(self.outputs),
                           name=self.system_name)

    # --- state space with Padé ----------------------------------------------------------

    def _pade_matrices(self, pade_order: int):
        """The closed loop with Padé delays, in the shifted plant state (see statespace).

        Returns ``(A, B, C, D)`` for every output (rows :attr:`outputs`; the improper q̇
        terms are not in them) and the single input q.
        """
        n = self.n
        num, den = pade_delay(self.tau, pade_order)
        wnum, _ = pade_window_integral(self.tau, pade_order)
        # One state vector for both: e^{−sτ} and (1 − e^{−sτ})/s share the denominator, so
        # the delay line needs `pade_order` states, not twice that, and no integrator.
        a_p, b_p, (c_d, c_w), (d_d, d_w) = _common_denominator_realisation(den, [num, wnum])
        p = a_p.shape[0]
        # x̃ = x − e_q̇·q removes q̇ from the plant: ẋ̃ = A x̃ + b u_d + (e_q + A e_q̇) q.
        e_q = self.e_q + self.a @ self.e_qd
        # u = K x + k_I I = K x̃ + K e_q̇ q + k_I (c_w ξ + d_w u), solved for u.
        alpha = 1.0 / (1.0 - self.k_i * d_w)
        u_x, u_xi, u_q = alpha * self.k, alpha * self.k_i * c_w, alpha * (self.k @ self.e_qd)
        # u_d = c_d ξ + d_d u.
        ud_x, ud_xi, ud_q = d_d * u_x, c_d + d_d * u_xi, d_d * u_q
        a = np.zeros((n + p, n + p))
        a[:n, :n] = self.a + np.outer(self.b, ud_x)
        a[:n, n:] = np.outer(self.b, ud_xi)
        a[n:, :n] = np.outer(b_p[:, 0], u_x)
        a[n:, n:] = a_p + np.outer(b_p[:, 0], u_xi)
        b = np.concatenate([e_q + self.b * ud_q, b_p[:, 0] * u_q])[:, None]
        # y = C x̃ + d_u u_d + (d_q + C e_q̇) q  (+ d_q̇ q̇: improper, left out).
        c = np.hstack([self.c + np.outer(self.d_u, ud_x), np.outer(self.d_u, ud_xi)])
        d = (self.d_q + self.c @ self.e_qd + self.d_u * ud_q)[:, None]
        return a, b, c, d

    def statespace(self, pade_order: int):
        """The loop with Padé delays as a python-control ``StateSpace``, input ``q`` only.

        The road enters the plant as ``e_q·q + e_q̇·q̇``; the q̇ term is folded in by the state
        shift ``x̃ = x − e_q̇·q`` (so ``ẋ̃ = A x̃ + b·u_d + (e_q + A e_q̇)·q``, and the law
        ``K x = K x̃ + K e_q̇·q``). States: the plant's n — those that the shift moves are
        named ``<state>_shifted`` — and the ``pade_order`` states ``pade_0``, … of the
        delay line shared by e^{−sτ} and the window integral (no integrator: see the
        module docstring).

        **Outputs with a direct q̇ term are left out** (:attr:`proper_outputs` lists the
        kept ones). Such an output — the dynamic tyre load ``c_u(ż_u − q̇) + k_u(z_u − q)``
        of Eq. 4a whenever c_u > 0 — is ``d_q̇·s·Q(s) + …`` in q: improper (its gain grows
        without bound with frequency), which no ``StateSpace`` (``D`` a constant matrix)
        can represent, and the shift cannot remove it (it only moves q̇ out of the state
        equation). Its response is exact in :meth:`response` and :meth:`frd`; a caller who
        needs it in a simulation drives the plant with both q and q̇. The outputs' shift
        term ``C e_q̇·q`` is included, so every kept output is exactly the original one.
        """
        import control
        a, b, c, d = self._pade_matrices(pade_order)
        keep = [i for i, name in enumerate(self.outputs) if name in self.proper_outputs]
        states = [f"{name}_shifted" if self.e_qd[i] != 0 else name
                  for i, name in enumerate(self.state_names)]
        states += [f"pade_{i}" for i in range(a.shape[0] - self.n)]
        return control.ss(a, b, c[keep], d[keep], inputs=["q"],
                          outputs=[self.outputs[i] for i in keep], states=states,
                          name=self.system_name)

    def poles(self, pade_order: int) -> np.ndarray:
        """Closed-loop poles with Padé delays of ``pade_order`` (n + pade_order of them)."""
        return np.linalg.eigvals(self._pade_matrices(pade_order)[0])

    # --- the exact characteristic function ----------------------------------------------

    def open_loop(self, s) -> np.ndarray:
        """``G(s) = K (sI − A)⁻¹ b`` (the loop without delay or window)."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        m = s[:, None, None] * np.eye(self.n) - self.a
        rhs = np.broadcast_to(self.b, (s.size, self.n))[..., None]
        return np.linalg.solve(m, rhs)[..., 0] @ self.k

    def characteristic(self, s, tau: float | None = None) -> np.ndarray:
        """``1 − e^{−sτ}G(s) − k_I (1 − e^{−sτ})/s``: zero exactly at the closed-loop roots.

        Analytic at s = 0 (the window operator is); never multiplied through by ``s``,
        which would add the spurious root s = 0.
        """
        tau = self.tau if tau is None else tau
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        z = np.exp(-s * tau)
        with np.errstate(invalid="ignore", divide="ignore"):
            window = np.where(s == 0, tau, (1 - z) / np.where(s == 0, 1, s))
        return 1 - z * self.open_loop(s) - self.k_i * window


def linearize(loop: ClosedLoop, tau: float | None = None) -> LinearLoop:
    """Linearise ``loop`` at rest from its symbolic data (see the module docstring).

    Parameters
    ----------
    loop : ClosedLoop
        Any plant and controller; the law's memory is frozen at ``law.initial``.
    tau : float, optional
        Delay τ [s] of the responses, > 0; default ``loop.settings.tau``.

    Returns
    -------
    LinearLoop

    Raises
    ------
    ValueError
        τ not > 0; a law whose memory is a dynamic state (it moves to first order at rest); a
        command that reads ``u_{k−d}`` to first order, that is not zero at rest (rest is
        then no equilibrium) or that has no derivative there.
    """
    tau = loop.settings.tau if tau is None else tau
    try:
        value = float(tau)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"tau must be > 0 s (got {tau!r})")
    return LinearLoop(loop, value, **_at_rest(loop))


def _check_memory_is_constant(loop: ClosedLoop, at_rest: dict) -> None:
    """``ValueError`` unless the law's memory stays at its initial value to first order.

    Freezing the memory is exact for the linearisation when the memory update, with the
    command substituted, is ``m_{k+1} = m_k`` to first order at rest: its Jacobian is the
    identity in the memory and zero in the states, the reference, ``I`` and ``u_{k−d}``
    (the paper's adaptive law: a product of small signals, Eq. 11). A memory that moves
    to first order (a filter, a predictor) is a dynamic state of the loop, which this
    model has no place for: refused, never silently frozen. ``at_rest`` is
    :meth:`~workbench.loop_structure.LoopStructure.law_at_rest` of the loop.
    """
    name, memory = loop.controller.name, loop.structure.memory
    moved, kept = np.array(at_rest["moved"]), np.array(at_rest["kept"])
    if (np.any(moved != 0) or not np.array_equal(kept, np.eye(len(memory)))
            or not np.allclose(at_rest["update"], loop.numbers.initial, rtol=1e-12,
                               atol=1e-15)):
        raise ValueError(f"controller {name}: its memory ({', '.join(memory)}) is a dynamic "
                         "state of the loop (its update moves it to first order at rest), "
                         "which the linearisation at rest (memory frozen) cannot represent")


@lru_cache(maxsize=64)
def _at_rest(loop: ClosedLoop) -> dict:
    """The matrices of ``loop`` at rest (generated code of its structure; τ-independent)."""
    structure, name = loop.structure, loop.controller.name
    values = dict(zip(structure.parameters, loop.parameter_vector.tolist(), strict=True))
    try:
        at_rest = structure.law_at_rest(values, loop.numbers.initial)
    except ValueError as exc:
        what = (f"its memory ({', '.join(structure.memory)}) cannot be linearised at rest"
                if structure.memory else "the command cannot be linearised at rest")
        raise ValueError(f"controller {name}: {what} ({exc})") from None
    if structure.memory:
        _check_memory_is_constant(loop, at_rest)
    if at_rest["command"] != 0:
        raise ValueError(f"controller {name}: its command at rest is "
                         f"{at_rest['command']:g} N, not 0 (rest is no equilibrium of the "
                         "loop: nothing to linearise about)")
    row = np.array(at_rest["command_row"], dtype=float)
    k, k_i, k_ud = row[:-2], float(row[-2]), float(row[-1])
    if not np.all(np.isfinite(row)):
        raise ValueError(f"controller {name}: the command is not differentiable to a number "
                         f"at rest (Jacobian {row.tolist()})")
    if k_ud != 0:
        raise ValueError(f"controller {name}: its command reads the arriving command "
                         f"u_{{k-d}} ({loop.plant.shape.actuator}) at rest (∂u/∂u_d = "
                         f"{k_ud:g}), a feedback the linear model u = K x + k_I·I does not "
                         "have")
    lin = loop.plant.linearization(loop.plant_params)
    return {**{key: lin[key] for key in ("a", "b", "e_q", "e_qd", "c", "d_u", "d_q", "d_qd")},
            "k": k, "k_i": k_i, "outputs": loop.plant.output_names}
