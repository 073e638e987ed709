"""Fixed-step simulation of the delayed closed loop (the discrete-time contract, README).

One period of the contract, for control step ``k`` at ``t_k = k·T_c``:

1. sample the state ``x(t_k)``; the compensation integral is exactly
   ``I_k = T_c·(u_{k−d} + … + u_{k−1})`` (zero-order hold, commands before ``t = 0`` are 0);
2. compute ``e1, e2``, the command ``u_k`` (Eq. 12) and the adaptive rate (Eq. 11) with θ̂_k;
3. the plant receives ``u_{k−d}`` during the period (``d = τ/T_c``), integrated by classical
   RK4 with step ``dt`` (``T_c/dt`` steps), the road evaluated at the RK4 stage times;
4. ``θ̂_{k+1} = clip(θ̂_k + T_c·θ̂̇_k, θ_min, θ_max)`` (forward Euler with projection).

Samples are taken at the start of every RK4 step, ``t = 0, dt, …, T − dt``; the reported
sprung acceleration is the plant's ``z̈_s`` there. A run that leaves the sane region
(non-finite state or ``|z_s|`` or ``|z_u|`` > 1 m) stops: ``diverged = True`` with the time.

Backends share this contract; ``"python"`` (reference) loops over lambdified model
functions. Other backends plug into :data:`BACKENDS` with the same signature.

Examples
--------
>>> result = simulate("passive", "bump")
>>> round(result.metrics()["rms_sprung_acc"], 4)
0.7888
"""

from __future__ import annotations

import functools
import math
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from workbench import lowering, model
from workbench.controllers import Controller, get_controller
from workbench.memory import BYTES_PER_STEP, require_fits
from workbench.params import (
    DIVERGENCE_BOUND,
    ControllerGains,
    SimulationSettings,
    Vehicle,
    delay_steps,
)
from workbench.roads import Road, make_road

__all__ = [
    "BACKENDS",
    "DIVERGENCE_BOUND",
    "Reference",
    "RoadSamples",
    "SimulationResult",
    "simulate",
]



@dataclass(frozen=True)
class Reference:
    """The reference ``x1r(t)`` of Eq. 5 and its derivatives.

    Parameters
    ----------
    expression : str or sympy.Expr
        A smooth function of ``t`` [m], e.g. ``"0.01*sin(2*pi*t)"``. Default 0. A string is
        parsed by :func:`workbench.expression.parse_expression` (a grammar of numbers,
        ``t``, ``pi``, arithmetic and a few functions), never evaluated as Python; a sympy
        expression (from the library, trusted code) is taken as is.
    """

    expression: sp.Expr | str = 0

    def __post_init__(self) -> None:
        value = self.expression
        if isinstance(value, str):
            from workbench.expression import parse_expression
            expr = parse_expression(value, "reference")
            calls = list(sp.preorder_traversal(expr))
            arguments = sum(len(c.args) for c in calls if isinstance(c, sp.Min | sp.Max))
            functions = sum(isinstance(c, sp.Function) for c in calls)
            if arguments > MAX_REFERENCE_MIN_MAX or functions > MAX_REFERENCE_CALLS:
                raise ValueError(f"reference: at most {MAX_REFERENCE_CALLS} function calls "
                                 f"and {MAX_REFERENCE_MIN_MAX} min/max arguments in all "
                                 f"(got {functions} and {arguments}): its two derivatives "
                                 "grow with the square of their number")
        elif isinstance(value, sp.Expr) or (isinstance(value, int | float)
                                             and not isinstance(value, bool)):
            expr = value if isinstance(value, sp.Expr) else (
                sp.Integer(value) if isinstance(value, int) else sp.Float(value, 17))
        else:
            raise ValueError(f"reference must be an expression in t (got {value!r})")
        extra = expr.free_symbols - {model.t}
        if extra:
            raise ValueError(f"reference may depend on t only (got symbols {extra})")
        object.__setattr__(self, "expression", expr)

    @property
    def is_zero(self) -> bool:
        return self.expression == 0

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x1r, ẋ1r, ẍ1r)`` at the times ``t``; ``ValueError`` where not finite.

        At a kink of ``abs``, ``min`` or ``max`` the derivatives are the one-sided ones
        (``sign`` at 0 is 0) and the Dirac impulses of the second derivative are dropped:
        they have no value on a time grid.
        """
        first = sp.diff(self.expression, model.t)
        second = sp.diff(first, model.t).replace(sp.DiracDelta, lambda *args: sp.S.Zero)
        out = []
        for order, expr in enumerate((self.expression, first, second)):
            fn = sp.lambdify(model.t, expr, modules=[_ELEMENTWISE, "numpy"])
            with np.errstate(all="ignore"):
                values = np.broadcast_to(np.asarray(fn(t), dtype=complex), t.shape)
            bad = ~(np.isfinite(values) & (values.imag == 0))
            if bad.any():
                what = ("x1r(t)", "its first derivative", "its second derivative")[order]
                raise ValueError(f"reference: {what} is not a finite real number at "
                                 f"t = {float(t[np.argmax(bad)]):g} s")
            out.append(values.real.copy())
        if out[0].size and np.max(np.abs(out[0])) > DIVERGENCE_BOUND:
            at = float(t[int(np.argmax(np.abs(out[0]) > DIVERGENCE_BOUND))])
            raise ValueError(f"reference: |x1r(t)| must stay within {DIVERGENCE_BOUND:g} m "
                             f"(the divergence bound); it leaves it at t = {at:g} s")
        return tuple(out)


#: numpy forms of Min, Max and Heaviside that work elementwise on arrays mixed with
#: scalars (lambdify's defaults reduce over a stacked tuple, which fails for ``min(t, 1)``).
_ELEMENTWISE = {"Min": lambda *a: functools.reduce(np.minimum, a),
                "Max": lambda *a: functools.reduce(np.maximum, a),
                "Heaviside": lambda x, h=0.5: np.heaviside(x, h)}
#: Most ``min``/``max`` arguments and function calls in a reference string: the second
#: derivative of a product or a max of n terms has ~n² terms (a max of 63 took minutes).
MAX_REFERENCE_MIN_MAX = 8
MAX_REFERENCE_CALLS = 16


@dataclass(frozen=True)
class RoadSamples:
    """The road at every RK4 stage time: start (right limit), midpoint, end (left limit).

    Each array has one entry per RK4 step; ``*_end[k]`` is the left limit at ``t_{k+1}``.
    """

    q_start: np.ndarray
    qdot_start: np.ndarray
    q_mid: np.ndarray
    qdot_mid: np.ndarray
    q_end: np.ndarray
    qdot_end: np.ndarray

    @classmethod
    def from_road(cls, road: Road, settings: SimulationSettings) -> RoadSamples:
        n = settings.steps
        q, qdot = road.sample(settings.dt / 2, 2 * n + 1, "right")
        if road.smooth:
            q_left, qdot_left = q, qdot
        else:
            q_left, qdot_left = road.sample(settings.dt / 2, 2 * n + 1, "left")
        # One contiguous 6 × N block (compiled backends take it as is); fields are its rows.
        matrix = np.vstack([q[0:-1:2], qdot[0:-1:2], q[1::2], qdot[1::2],
                            q_left[2::2], qdot_left[2::2]])
        return cls(*matrix)

    @property
    def matrix(self) -> np.ndarray:
        """The six rows as one C-contiguous 6 × N array (no copy when built by from_road)."""
        base = self.q_start.base
        if (base is not None and base.shape == (6, self.q_start.size)
                and base.flags.c_contiguous and self.q_end.base is base):
            return base
        return np.vstack([self.q_start, self.qdot_start, self.q_mid, self.qdot_mid,
                          self.q_end, self.qdot_end])


@dataclass
class SimulationResult:
    """One simulation: named sample arrays at ``t = 0, dt, …`` and what produced them.

    Attributes
    ----------
    t, z_s, zdot_s, z_u, zdot_u : numpy.ndarray
        Time [s] and states [m, m/s] at the start of each RK4 step.
    u, u_applied : numpy.ndarray
        Command ``u(t)`` and the force reaching the plant ``u(t − τ)`` [N].
    theta_hat : numpy.ndarray
        Estimate θ̂ [1/kg] used in the command.
    e1, e2 : numpy.ndarray
        Error coordinates (Eqs. 5-6) [m, m/s].
    q, qdot : numpy.ndarray
        Road [m, m/s].
    sprung_acc : numpy.ndarray
        Plant sprung-mass acceleration ``z̈_s`` [m/s²].
    tire_load : numpy.ndarray
        Dynamic tyre load ``c_u(ż_u − q̇) + k_u(z_u − q)`` [N] (Eq. 4a).
    final_state : numpy.ndarray
        State ``(z_s, ż_s, z_u, ż_u)`` after the last step, at ``t = T`` (or where the run
        diverged).
    diverged : bool
        Whether the run left the sane region; then the arrays end there.
    diverged_at : float or None
        Time [s] of the first sample outside it.
    """

    controller: Controller
    road: Road
    vehicle: Vehicle
    gains: ControllerGains
    settings: SimulationSettings
    e2_theta: str
    backend: str
    t: np.ndarray
    z_s: np.ndarray
    zdot_s: np.ndarray
    z_u: np.ndarray
    zdot_u: np.ndarray
    u: np.ndarray
    u_applied: np.ndarray
    theta_hat: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    sprung_acc: np.ndarray
    tire_load: np.ndarray
    final_state: np.ndarray
    diverged: bool = False
    diverged_at: float | None = None
    wall_seconds: float = field(default=math.nan)

    @property
    def suspension_travel(self) -> np.ndarray:
        """Suspension deflection ``z_s − z_u`` [m] (Eq. 4b)."""
        return self.z_s - self.z_u

    def metrics(self) -> dict[str, float | None]:
        """The metrics of :func:`workbench.metrics.compute_metrics`."""
        from workbench.metrics import compute_metrics
        return compute_metrics(self)

    def constraints(self) -> dict[str, bool]:
        """The constraint checks of :func:`workbench.metrics.check_constraints`."""
        from workbench.metrics import check_constraints
        return check_constraints(self)

    def warnings(self) -> list[str]:
        """What makes this run's numbers doubtful, one sentence each (``[]`` if nothing).

        * θ = 1/m_s outside ``[θ_min, θ_max]`` (Eq. 3 violated: the projection cannot reach
          the true value);
        * τ at or beyond the delay margin of the loop linearised at rest
          (:func:`workbench.margins.delay_margin`), or that loop unstable without delay —
          a run that has not diverged within its horizon is then growing, not settled;
        * tyre lift-off: the dynamic tyre load above the static load (the model keeps the
          wheel on the road, the real one would leave it; Eq. 4a);
        * a road that repeats itself within the run.
        """
        out = []
        theta = self.vehicle.theta
        if self.controller.active and not (self.gains.theta_min <= theta
                                           <= self.gains.theta_max):
            out.append(f"theta = 1/m_s = {theta:.6g} 1/kg lies outside [theta_min, theta_max]"
                       f" = [{self.gains.theta_min:.6g}, {self.gains.theta_max:.6g}] (Eq. 3): "
                       "the estimate cannot reach it")
        if self.controller.active:
            out.extend(self._margin_warnings())
        if self.tire_load.size and float(np.max(self.tire_load)) > self.vehicle.static_tire_load:
            at = float(self.t[int(np.argmax(self.tire_load > self.vehicle.static_tire_load))])
            out.append(f"tyre lift-off from t = {at:.4g} s: the dynamic tyre load exceeds the "
                       f"static load {self.vehicle.static_tire_load:.6g} N (Eq. 4a); the model "
                       "keeps the wheel on the road")
        period = getattr(self.road, "period", None)
        if period is not None and period < self.settings.duration:
            out.append(f"the road repeats itself every {period:g} s, within this "
                       f"{self.settings.duration:g} s run")
        return out

    def _margin_warnings(self) -> list[str]:
        from workbench.frequency import linearize
        from workbench.margins import delay_margin
        tau = self.settings.tau
        loop = linearize(self.controller, self.vehicle, self.gains, max(tau, 1e-9),
                         self.e2_theta)
        margin = delay_margin(loop)
        if (margin.get("reason") or "").startswith("marginally"):
            return ["the loop linearised at rest is only marginally stable without delay "
                    "(undamped modes): disturbances do not decay"]
        if not margin.get("stable_without_delay", True):
            return ["the loop linearised at rest is unstable even without delay: expect "
                    "divergence (a run that has not diverged yet is growing)"]
        bound = margin.get("delay_margin")
        if bound is not None and math.isfinite(bound) and tau >= bound:
            return [f"tau = {tau:g} s is at or beyond the delay margin {bound:.6g} s of the "
                    "loop linearised at rest: expect divergence (a run that has not "
                    "diverged yet is growing)"]
        return []

    def parameters(self) -> dict:
        """All parameters of the run, flat (the ``parameters`` object of the JSON)."""
        speed = getattr(self.road, "speed", None)
        seed = getattr(self.road, "seed", None)
        return {**self.vehicle.as_dict(), **self.settings.as_dict(), **self.gains.as_dict(),
                "e2_theta": self.e2_theta, "speed": speed,
                "seed": None if seed is None else int(seed)}

    def plot(self, axes=None):
        """Sprung acceleration, tracking error, suspension travel and force against time."""
        from workbench.figures import plot_result
        return plot_result(self, axes)


def _prepare_python(controller: Controller, vehicle: Vehicle, gains: ControllerGains,
                    settings: SimulationSettings, e2_theta: str) -> Callable[..., dict]:
    """Reference backend: a plain Python loop over the lambdified model."""
    rhs = lowering.plant_function(vehicle)
    outputs = lowering.output_function(vehicle)
    control = lowering.control_function(controller, vehicle, gains, e2_theta)
    adapt = lowering.adaptive_update_function(gains, settings.control_period)

    def run(road, reference):
        return _run_python(rhs, outputs, control, adapt, gains.theta_hat0, settings, road,
                           reference)
    return run


def _run_python(rhs, outputs, control, adapt, theta_hat0: float,
                settings: SimulationSettings,
                road: RoadSamples, reference: np.ndarray,
                ) -> dict:
    n = settings.steps
    per_control = settings.steps_per_control
    dt, period = settings.dt, settings.control_period
    half = dt / 2
    d = delay_steps(settings)

    names = ("z_s", "zdot_s", "z_u", "zdot_u", "u", "u_applied", "theta_hat", "e1", "e2",
             "sprung_acc", "tire_load")
    # array('d'): 8 bytes a sample (a list of floats costs 32) and a zero-copy numpy view.
    zeros = bytes(8 * n)
    rec = {name: array("d", zeros) for name in names}
    q_s, qd_s = array("d", road.q_start), array("d", road.qdot_start)
    q_m, qd_m = array("d", road.q_mid), array("d", road.qdot_mid)
    q_e, qd_e = array("d", road.q_end), array("d", road.qdot_end)
    r0, r1, r2 = (array("d", a) for a in reference)

    x1 = x2 = x3 = x4 = 0.0
    theta_hat = theta_hat0
    ring = [0.0] * d  # u_{k−d} … u_{k−1}; ring[head] is the oldest
    head = 0
    in_flight = 0.0  # Σ of the ring
    u_cmd = u_app = rate = e1 = e2 = 0.0
    diverged_at = None
    steps_done = n
    k = 0
    try:
        for k in range(n):
            if k % per_control == 0:
                j = k // per_control
                u_cmd, rate, e1, e2 = control(x1, x2, x3, x4, period * in_flight, theta_hat,
                                              r0[j], r1[j], r2[j])
                if d:
                    u_app = ring[head]
                    ring[head] = u_cmd
                    head = head + 1 if head + 1 < d else 0
                    in_flight += u_cmd - u_app
                else:
                    u_app = u_cmd
            acc, tire = outputs(x1, x2, x3, x4, u_app, q_s[k], qd_s[k])
            for name, value in zip(names, (x1, x2, x3, x4, u_cmd, u_app, theta_hat, e1, e2,
                                           acc, tire), strict=True):
                rec[name][k] = value
            # Classical RK4 with the held force u_app.
            a1, a2, a3, a4 = rhs(x1, x2, x3, x4, u_app, q_s[k], qd_s[k])
            b1, b2, b3, b4 = rhs(x1 + half * a1, x2 + half * a2, x3 + half * a3, x4 + half * a4,
                                 u_app, q_m[k], qd_m[k])
            c1, c2, c3, c4 = rhs(x1 + half * b1, x2 + half * b2, x3 + half * b3, x4 + half * b4,
                                 u_app, q_m[k], qd_m[k])
            d1, d2, d3, d4 = rhs(x1 + dt * c1, x2 + dt * c2, x3 + dt * c3, x4 + dt * c4,
                                 u_app, q_e[k], qd_e[k])
            x1 += dt / 6 * (a1 + 2 * b1 + 2 * c1 + d1)
            x2 += dt / 6 * (a2 + 2 * b2 + 2 * c2 + d2)
            x3 += dt / 6 * (a3 + 2 * b3 + 2 * c3 + d3)
            x4 += dt / 6 * (a4 + 2 * b4 + 2 * c4 + d4)
            if (k + 1) % per_control == 0:
                (theta_hat,) = adapt(theta_hat, rate)
            if not (abs(x1) <= DIVERGENCE_BOUND and abs(x3) <= DIVERGENCE_BOUND
                    and math.isfinite(x2) and math.isfinite(x4)):
                diverged_at = (k + 1) * dt
                steps_done = k + 1
                break
    except OverflowError:
        # Python's float ** raises where IEEE arithmetic (the compiled backends) gives inf:
        # the same divergence, reported after the step it happened in.
        diverged_at = (k + 1) * dt
        steps_done = k + 1
        x1 = x2 = x3 = x4 = math.nan
    arrays = {name: np.frombuffer(values, dtype=float)[:steps_done]
              for name, values in rec.items()}
    arrays["final_state"] = np.array([x1, x2, x3, x4])
    arrays["steps"] = steps_done
    arrays["diverged_at"] = diverged_at
    return arrays


#: Backends by name. ``prepare(controller, vehicle, gains, settings, e2_theta)`` does the
#: start-up work (code generation, compilation) and returns ``run(road_samples, reference)
#: -> dict`` of the sample arrays, ``final_state``, ``steps``, ``diverged_at``. Only ``run``
#: is timed. The compiled backends live in :mod:`workbench.backends`.
BACKENDS: dict[str, Callable[..., Callable[..., dict]]] = {"python": _prepare_python}
#: Backends added on first use from :mod:`workbench.backends`.
COMPILED_BACKENDS = ("casadi", "c")


def simulate(controller: str | Controller = "adaptive", road: str | Road = "bump",
             vehicle: Vehicle | None = None, gains: ControllerGains | None = None,
             settings: SimulationSettings | None = None, *, backend: str = "python",
             e2_theta: str = "estimate", reference: Reference | str | None = None,
             ) -> SimulationResult:
    """Simulate one closed loop on one road.

    Parameters
    ----------
    controller : str or Controller
        ``"passive"``, ``"adaptive"`` or ``"adaptive-nocomp"``.
    road : str or Road
        ``"bump"``, ``"iso-a"`` … ``"iso-h"`` (default speed and seed) or a :class:`Road`.
    vehicle, gains, settings
        Parameters (defaults: :mod:`workbench.params`).
    backend : str
        ``"python"`` (reference loop), ``"casadi"`` (casadi's virtual machine, chunked calls) or
        ``"c"`` (generated C, compiled, one call).
    e2_theta : {"estimate", "true"}
        θ in the compensation term of Eq. 6: θ̂ (implementable) or the true θ (oracle).
    reference : Reference or str, optional
        ``x1r(t)`` (default 0).

    Returns
    -------
    SimulationResult
    """
    controller = get_controller(controller)
    vehicle = vehicle or Vehicle()
    gains = gains or ControllerGains()
    settings = settings or SimulationSettings()
    road = make_road(road, duration=settings.duration) if isinstance(road, str) else road
    require_fits(BYTES_PER_STEP * settings.steps, "duration/dt",
                 f"a run of {settings.steps} RK4 steps")
    if backend in COMPILED_BACKENDS and backend not in BACKENDS:
        from workbench import backends as compiled  # casadi and C: loaded when asked for
        BACKENDS.update(casadi=compiled.prepare_casadi, c=compiled.prepare_c)
    if backend not in BACKENDS:
        allowed = ", ".join(repr(b) for b in ("python", *COMPILED_BACKENDS))
        raise ValueError(f"backend must be one of {allowed} (got {backend!r})")
    if e2_theta not in ("estimate", "true"):
        raise ValueError(f"e2_theta must be 'estimate' or 'true' (got {e2_theta!r})")
    if not isinstance(reference, Reference):
        reference = Reference(0 if reference is None else reference)

    samples = RoadSamples.from_road(road, settings)
    control_times = np.arange(-(-settings.steps // settings.steps_per_control)) \
        * settings.control_period
    ref = np.vstack(reference.evaluate(control_times))  # 3 × periods, before the clock
    run = BACKENDS[backend](controller, vehicle, gains, settings, e2_theta)
    start = time.perf_counter()
    out = run(samples, ref)
    wall = time.perf_counter() - start
    steps = out["steps"]
    return SimulationResult(
        controller=controller, road=road, vehicle=vehicle, gains=gains, settings=settings,
        e2_theta=e2_theta, backend=backend, t=np.arange(steps) * settings.dt,
        z_s=out["z_s"], zdot_s=out["zdot_s"], z_u=out["z_u"], zdot_u=out["zdot_u"],
        u=out["u"], u_applied=out["u_applied"], theta_hat=out["theta_hat"],
        e1=out["e1"], e2=out["e2"], q=samples.q_start[:steps], qdot=samples.qdot_start[:steps],
        sprung_acc=out["sprung_acc"], tire_load=out["tire_load"],
        final_state=out["final_state"], diverged=out["diverged_at"] is not None,
        diverged_at=out["diverged_at"],
        wall_seconds=wall,
    )
