"""Frequency domain: the closed loops linearised at rest, with Padé or exact delays (Fig. 3).

Linearisation (from the symbolic model, Jacobians at rest): the plant of Eq. 2 at x = 0,
the control law of Eq. 12 at x = 0, ∫u = 0, **θ̂ frozen at θ̂(0) and the adaptation off**
(the adaptive law is a product of small signals, so it has no first-order term), x1r = 0.
The cubic spring has no first-order term either. The result is

    ẋ = A x + b·u(t − τ) + e_q·q + e_q̇·q̇,      u = K x + k_I·∫_{t−τ}^{t} u ds

(k_I = 0 without compensation, u = 0 for the passive car). In the Laplace domain the
window integral is the operator ``G_I(s) = (1 − e^{−sτ})/s``, analytic at s = 0 with
G_I(0) = τ. Outputs, per metre of road displacement q (with q̇ = s·q): sprung-mass
acceleration z̈_s [m/s²], suspension travel z_s − z_u [m], dynamic tyre load
c_u(ż_u − q̇) + k_u(z_u − q) [N].

Two delay representations:

* **exact** — ``e^{−jωτ}`` evaluated at each frequency (:meth:`LinearLoop.response`);
  python-control FRD objects by :meth:`LinearLoop.frd`;
* **Padé** — ``control.pade(τ, n)`` for ``e^{−sτ}``; the window integral is then realised
  as the proper transfer function ``(den − num)/(s·den)``, the factor ``s`` divided out
  exactly (``den(0) = num(0)``). Realising it instead as ``İ = u(t) − u(t−τ)`` would add an
  integrator whose pole at s = 0 the true operator does not have, and every stability or
  margin computation would see a spurious marginal root (a test shows it).
  :meth:`LinearLoop.statespace` builds the python-control ``StateSpace`` with named signals.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import sympy as sp

from workbench import model
from workbench.controllers import CONTROLLERS, Controller, get_controller
from workbench.lowering import parameter_values
from workbench.params import ControllerGains, Vehicle

__all__ = ["MAX_PADE_ORDER", "OUTPUTS", "LinearLoop", "linearize", "pade_delay",
           "pade_window_integral"]

#: Highest Padé order accepted: at 15 the responses here are already exact to 1e-12, and
#: beyond ~20 the coefficients span more decades than double precision resolves
#: (``control.pade`` itself fails with a division by zero from order ~90).
MAX_PADE_ORDER = 20

#: Output names, units and labels.
OUTPUTS = {"sprung_acc": ("m/s²", "Sprung-mass acceleration"),
           "suspension_travel": ("m", "Suspension travel"),
           "tire_load": ("N", "Dynamic tyre load")}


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


@dataclass(frozen=True)
class LinearLoop:
    """One closed loop linearised at rest (see the module docstring).

    Attributes
    ----------
    controller : Controller
    tau : float
        Delay τ [s] (of the actuator and of the compensation window).
    a, b, e_q, e_qd : numpy.ndarray
        Plant matrices (4 × 4 and 4-vectors).
    k, k_i : numpy.ndarray, float
        Control law ``u = K x + k_I·∫u`` (zeros for the passive car).
    c, d_u, d_q, d_qd : numpy.ndarray
        Outputs ``y = C x + d_u·u(t−τ) + d_q·q + d_q̇·q̇`` (rows: :data:`OUTPUTS`).
    """

    controller: Controller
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

    # --- frequency responses -----------------------------------------------------------

    def _solve(self, s: np.ndarray, delay: np.ndarray, window: np.ndarray) -> np.ndarray:
        """Outputs per metre of q at Laplace points ``s``, given e^{−sτ} and G_I there."""
        s = np.asarray(s, dtype=complex)
        # u = K x / (1 − k_I G_I); u(t−τ) = delay·u.
        gain = delay / (1.0 - self.k_i * window)  # u_d = gain · K x
        m = (s[:, None, None] * np.eye(4) - self.a
             - gain[:, None, None] * np.outer(self.b, self.k)[None])
        rhs = self.e_q[None, :] + s[:, None] * self.e_qd[None, :]
        x = np.linalg.solve(m, rhs[..., None])[..., 0]
        u_d = gain * (x @ self.k)
        y = (x @ self.c.T + u_d[:, None] * self.d_u[None, :] + self.d_q[None, :]
             + s[:, None] * self.d_qd[None, :])
        return y

    def response(self, omega, pade_order: int | None = None) -> dict[str, np.ndarray]:
        """Complex responses per metre of road displacement at ``omega`` [rad/s].

        ``pade_order=None`` is the exact delay; an integer uses ``control.pade``.
        """
        omega = np.asarray(omega, dtype=float)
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
        return {name: y[:, i] for i, name in enumerate(OUTPUTS)}

    def frd(self, omega):
        """python-control FRD objects of the exact responses, by output name."""
        import control
        return {name: control.frd(values, omega, name=f"{self.controller.name}:{name}")
                for name, values in self.response(omega).items()}

    # --- state space with Padé ----------------------------------------------------------

    def statespace(self, pade_order: int):
        """The loop with Padé delays as a python-control ``StateSpace``.

        Inputs ``q`` [m] and ``qdot`` [m/s] (per metre of displacement: add ``jω`` times the
        second column); outputs :data:`OUTPUTS`. States: the plant's four and the ``n`` of
        the delay line, shared by e^{−sτ} and the window integral (no integrator: see the
        module docstring).
        """
        import control
        plant = control.ss(self.a, np.column_stack([self.b, self.e_q, self.e_qd]),
                           np.vstack([self.c, self.k]),
                           np.vstack([np.column_stack([self.d_u, self.d_q, self.d_qd]),
                                      np.zeros((1, 3))]),
                           inputs=["u_delayed", "q", "qdot"],
                           outputs=[*OUTPUTS, "Kx"], name="plant")
        num, den = pade_delay(self.tau, pade_order)
        wnum, _ = pade_window_integral(self.tau, pade_order)
        a, b, cs, ds = _common_denominator_realisation(den, [num, wnum])
        # One state vector for both: e^{−sτ} and (1 − e^{−sτ})/s share the denominator, so
        # the delay line needs n states, not 2n, and no integrator.
        delay = control.ss(a, b, np.vstack(cs), np.array(ds)[:, None], inputs="u",
                           outputs=["u_delayed", "I"], name="delay_line")
        law = control.ss([], [], [], [[1.0, self.k_i]], inputs=["Kx", "I"], outputs="u",
                         name="law")
        return control.interconnect([plant, delay, law], inplist=["q", "qdot"],
                                    outlist=list(OUTPUTS), inputs=["q", "qdot"],
                                    outputs=list(OUTPUTS), name=self.controller.name)

    def poles(self, pade_order: int) -> np.ndarray:
        """Closed-loop poles with Padé delays of ``pade_order``."""
        return np.linalg.eigvals(self.statespace(pade_order).A)

    # --- the exact characteristic function ----------------------------------------------

    def open_loop(self, s) -> np.ndarray:
        """``G(s) = K (sI − A)⁻¹ b`` (the loop without delay or window)."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        m = s[:, None, None] * np.eye(4) - self.a
        return np.linalg.solve(m, np.broadcast_to(self.b, (s.size, 4))[..., None])[..., 0] \
            @ self.k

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


@lru_cache(maxsize=32)
def linearize(controller: str | Controller, vehicle: Vehicle | None = None,
              gains: ControllerGains | None = None, tau: float = 0.01,
              e2_theta: str = "estimate") -> LinearLoop:
    """Linearise one closed loop at rest from the symbolic model (module docstring)."""
    controller = get_controller(controller)
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau must be > 0 s (got {tau!r})")
    vehicle, gains = vehicle or Vehicle(), gains or ControllerGains()
    values = parameter_values(vehicle, gains)
    rest = {**dict.fromkeys(model.STATES, 0), model.u_delayed: 0, model.q: 0, model.qdot: 0,
            model.I: 0, model.x1r: 0, model.x1r_dot: 0, model.x1r_ddot: 0,
            model.theta_hat: gains.theta_hat0}

    def jacobian(exprs, symbols):
        m = sp.Matrix(exprs).jacobian(sp.Matrix(symbols)).xreplace(values).subs(rest)
        return np.array(m.evalf(), dtype=float)

    rhs = list(model.plant_rhs())
    a = jacobian(rhs, model.STATES)
    b, e_q, e_qd = (jacobian(rhs, [s])[:, 0] for s in (model.u_delayed, model.q, model.qdot))
    outputs = [model.plant_rhs()[1], model.z_s - model.z_u, model.dynamic_tire_force()]
    c = jacobian(outputs, model.STATES)
    d_u, d_q, d_qd = (jacobian(outputs, [s])[:, 0]
                      for s in (model.u_delayed, model.q, model.qdot))
    law = model.control_expressions(controller.active, controller.compensation, e2_theta).u
    k = jacobian([law], model.STATES)[0]
    k_i = float(jacobian([law], [model.I])[0, 0])
    return LinearLoop(controller, float(tau), a, b, e_q, e_qd, k, k_i, c, d_u, d_q, d_qd)


def all_loops(vehicle=None, gains=None, tau: float = 0.01) -> dict[str, LinearLoop]:
    """The three cases of the paper, linearised."""
    return {name: linearize(name, vehicle, gains, tau) for name in CONTROLLERS}
