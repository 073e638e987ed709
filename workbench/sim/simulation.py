"""Fixed-step simulation of a delayed closed loop (the discrete-time contract).

One period of the contract, for control step ``k`` at ``t_k = k·T_c``, for any
:class:`~workbench.closed_loop.ClosedLoop`:

1. sample the state ``x(t_k)``; the window integral is exactly
   ``I_k = T_c·(u_{k−d} + … + u_{k−1})`` (zero-order hold, commands before ``t = 0`` are 0);
2. the law computes the command ``u_k``, its memory update ``m_{k+1}`` and its logged
   signals from the samples, the reference, ``I_k``, ``u_{k−d}`` and ``m_k`` (for the
   paper's law: ``e1, e2``, Eq. 12 and Eq. 11's rate with θ̂_k, then
   ``θ̂_{k+1} = clip(θ̂_k + T_c·θ̂̇_k, θ_min, θ_max)``);
3. the plant receives ``u_{k−d}`` during the period (``d = τ/T_c``), integrated by classical
   RK4 with step ``dt`` (``T_c/dt`` steps), the road evaluated at the RK4 stage times;
4. the memory becomes ``m_{k+1}`` at the end of the period.

Samples are taken at the start of every RK4 step, ``t = 0, dt, …, T − dt``; the plant's
outputs (sprung acceleration ``z̈_s``, travel, tyre load, …) are evaluated there. A run
that leaves the sane region (a non-finite state, or a bounded state — the positions —
beyond 1 m) stops: ``diverged = True`` with the time.

**A law's outputs are finite real numbers.** At every control instant the command
``u_k``, every memory update ``m_{k+1}`` and every logged signal must be a finite real
number. One that is not — ``inf`` or ``nan`` in IEEE arithmetic: a division by zero, a
logarithm or square root outside its domain, an overflow (``exp(1000)``), a complex number
— is an error of the controller, not a divergence of the loop: the run ends with
``ValueError: controller NAME: its command is not a finite real number at t = T s (got
inf)`` (``its update of M``, ``its signal S``), ``T = k·T_c`` the instant, before the
command is used. Every backend keeps this rule at the same instant: ``python`` (where
``math`` raises instead of giving ``inf``/``nan``, the message gives the IEEE value),
``casadi`` (its chunks' commands, updates and signals are checked) and ``c`` and the
batched lanes (checked in C before the command enters the delay line; a lane stops there
and ``wb_simulate_lanes`` returns ``-(1 + lane)``). A divergence detected earlier (the
state after an earlier step) ends the run first, as always. A law whose expressions hold
a non-real constant (``sympy.I``) is refused before any run. Finite outputs are left as
they are: the rule changes no run that has them.

Backends share this contract; ``"python"`` (reference) loops over lambdified functions
of the loop (:mod:`workbench.codegen.lowering`), with the delay line of
:mod:`workbench.sim.delay_line`. Other backends plug into :data:`BACKENDS`.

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

from workbench.closed_loop import ClosedLoop
from workbench.controllers.controller import Controller
from workbench.core.deprecation import deprecated_name, renamed_keyword
from workbench.core.memory import BYTES_PER_DELAY_PERIOD, BYTES_PER_STEP, require_fits
from workbench.core.params import DIVERGENCE_BOUND, Parameters, SimulationSettings
from workbench.models.plant import Plant
from workbench.roads.profiles import Road, make_road
from workbench.sim.delay_line import DelayLine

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
        parsed by :func:`workbench.core.expression.parse_expression` (a grammar of numbers,
        ``t``, ``pi``, arithmetic and a few functions), never evaluated as Python; a sympy
        expression (from the library, trusted code) is taken as is.
    """

    expression: object = 0  # sympy.Expr or str

    def __post_init__(self) -> None:
        value = self.expression
        if isinstance(value, int | float) and not isinstance(value, bool) and value == 0:
            object.__setattr__(self, "expression", 0)  # the default: no sympy for it
            return
        import sympy as sp

        from workbench.models.quarter_car import t as time_symbol
        if isinstance(value, str):
            from workbench.core.expression import parse_expression
            expr = parse_expression(value, "reference")
            calls = list(sp.preorder_traversal(expr))
            arguments = sum(len(c.args) for c in calls if isinstance(c, sp.Min | sp.Max))
            functions = sum(isinstance(c, sp.Function) for c in calls)
            if arguments > MAX_REFERENCE_MIN_MAX or functions > MAX_REFERENCE_CALLS:
                raise ValueError(f"reference: at most {MAX_REFERENCE_CALLS} function calls "
                                 f"and {MAX_REFERENCE_MIN_MAX} min/max arguments in all "
                                 f"(got {functions} and {arguments}): its two derivatives "
                                 "grow with the square of their number")
        else:
            from workbench.core.expression import as_expression
            expr = as_expression(value, "reference")
        extra = expr.free_symbols - {time_symbol}
        if extra:
            raise ValueError(f"reference may depend on t only (got symbols {extra})")
        object.__setattr__(self, "expression", expr)

    @property
    def is_zero(self) -> bool:
        return isinstance(self.expression, int) or self.expression == 0

    def at_control_instants(self, settings: SimulationSettings) -> np.ndarray:
        """``(x1r, ẋ1r, ẍ1r)`` at the start of every control period of a run with
        ``settings``: a contiguous 3 × periods array, what every backend reads."""
        periods = -(-settings.steps // settings.steps_per_control)
        times = np.arange(periods) * settings.control_period
        return np.ascontiguousarray(np.vstack(self.evaluate(times)))

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x1r, ẋ1r, ẍ1r)`` at the times ``t``; ``ValueError`` where not finite.

        At a kink of ``abs``, ``min`` or ``max`` the derivatives are the one-sided ones
        (``sign`` at 0 is 0) and the Dirac impulses of the second derivative are dropped:
        they have no value on a time grid.
        """
        if self.is_zero:  # the default: no lambdify for three arrays of zeros
            return tuple(np.zeros(np.shape(t)) for _ in range(3))
        import sympy as sp

        from workbench.models.quarter_car import t as time_symbol
        first = sp.diff(self.expression, time_symbol)
        second = sp.diff(first, time_symbol).replace(sp.DiracDelta, lambda *args: sp.S.Zero)
        out = []
        for order, expr in enumerate((self.expression, first, second)):
            fn = sp.lambdify(time_symbol, expr, modules=[_ELEMENTWISE, "numpy"])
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


@dataclass(frozen=True, eq=False)  # arrays: identity, not an ambiguous elementwise ==
class SimulationResult:
    """One simulation: named sample arrays at ``t = 0, dt, …`` and what produced them.

    Every per-sample array of the loop (:attr:`ClosedLoop.rows`: the plant's states, the
    command ``u``, the force reaching the plant ``u_applied``, the law's logged signals,
    the plant's outputs) is in :attr:`series` and is also an attribute:
    ``result.z_s``, ``result.sprung_acc``, ``result.theta_hat`` (for a law that logs it).

    Attributes
    ----------
    loop : ClosedLoop
        Plant, controller, their numbers and the settings.
    road : Road
    backend : str
    t : numpy.ndarray
        Sample times [s].
    series : dict of numpy.ndarray
        The per-sample arrays by name.
    q, qdot : numpy.ndarray
        Road [m, m/s] at the samples.
    final_state : numpy.ndarray
        The state after the last step, at ``t = T`` (or where the run diverged).
    diverged : bool
        Whether the run left the sane region; then the arrays end there.
    diverged_at : float or None
        Time [s] of the first sample outside it.
    reference : numpy.ndarray
        ``x1r`` at the samples (the value of each sample's control instant).
    """

    loop: ClosedLoop
    road: Road
    backend: str
    t: np.ndarray
    series: dict[str, np.ndarray]
    q: np.ndarray
    qdot: np.ndarray
    final_state: np.ndarray
    reference: np.ndarray
    diverged: bool = False
    diverged_at: float | None = None
    wall_seconds: float = field(default=math.nan)

    def __getattr__(self, name: str):
        # Only called when normal lookup fails: the per-sample arrays by name.
        series = self.__dict__.get("series")
        if series is not None and name in series:
            return series[name]
        raise AttributeError(f"{type(self).__name__} has no attribute or series {name!r}")

    @property
    def controller(self):
        return self.loop.controller

    @property
    def plant(self):
        return self.loop.plant

    @property
    def plant_params(self):
        """The plant's parameters (a :class:`QuarterCarParameters` for the quarter cars)."""
        return self.loop.plant_params

    @property
    def controller_params(self):
        """The controller's parameters."""
        return self.loop.controller_params

    @property
    def vehicle(self):
        """The former name of :attr:`plant_params` (deprecated, removed in 0.3.0)."""
        deprecated_name("SimulationResult", "vehicle", "plant_params")
        return self.loop.plant_params

    @property
    def gains(self):
        """The former name of :attr:`controller_params` (deprecated, removed in 0.3.0)."""
        deprecated_name("SimulationResult", "gains", "controller_params")
        return self.loop.controller_params

    @property
    def settings(self) -> SimulationSettings:
        return self.loop.settings

    def tracking_error(self) -> np.ndarray | None:
        """The tracked state (the sprung-mass position), as the controller samples it at
        each control instant, minus ``x1r`` there, held over the period (``e1`` of Eq. 5
        for the paper's law); ``None`` if the plant tracks no state."""
        structure = self.loop.structure
        if structure.tracked is None:
            return None
        per = self.settings.steps_per_control
        sampled = self.series[structure.states[structure.tracked]][
            (np.arange(self.t.size) // per) * per]
        return sampled - self.reference

    def metrics(self) -> dict[str, float | None]:
        """The metrics of :func:`workbench.sim.metrics.compute_metrics`."""
        from workbench.sim.metrics import compute_metrics
        return compute_metrics(self)

    def constraints(self) -> dict[str, bool]:
        """The constraint checks of :func:`workbench.sim.metrics.check_constraints`."""
        from workbench.sim.metrics import check_constraints
        return check_constraints(self)

    def warnings(self) -> list[str]:
        """What makes this run's numbers doubtful, one sentence each (``[]`` if nothing).

        * what the law itself warns of on this plant (e.g. θ = 1/m_s outside the adaptive
          law's bounds, Eq. 3);
        * τ at or beyond the delay margin of the loop linearised at rest
          (:func:`workbench.lti.margins.delay_margin`), or that loop unstable or only
          marginally stable without delay — a run that has not diverged within its
          horizon is then growing, not settled (for laws the linearisation supports);
        * tyre lift-off: the dynamic tyre load above the static load (the model keeps the
          wheel on the road, the real one would leave it; Eq. 4a);
        * a road that repeats itself within the run.
        """
        out = list(self.loop.numbers.warnings)
        if not self.loop.is_passive:
            out.extend(self._margin_warnings())
        static = self.plant.static_load(self.plant_params)
        load = self.series["tire_load"]
        if load.size and float(np.max(load)) > static:
            at = float(self.t[int(np.argmax(load > static))])
            out.append(f"tyre lift-off from t = {at:.4g} s: the dynamic tyre load exceeds the "
                       f"static load {static:.6g} N (Eq. 4a); the model keeps the wheel on "
                       "the road")
        period = getattr(self.road, "period", None)
        if period is not None and period < self.settings.duration:
            out.append(f"the road repeats itself every {period:g} s, within this "
                       f"{self.settings.duration:g} s run")
        return out

    def _margin_warnings(self) -> list[str]:
        from workbench.lti.linear_loop import linearize
        from workbench.lti.margins import delay_margin
        tau = self.settings.tau
        try:
            linear = linearize(self.loop, max(tau, 1e-9))
        except ValueError:  # a law the linearisation does not support: nothing to say
            return []
        margin = delay_margin(linear)
        if (margin.reason or "").startswith("marginally"):
            return ["the loop linearised at rest is only marginally stable without delay "
                    "(undamped modes): disturbances do not decay"]
        if not margin.stable_without_delay:
            return ["the loop linearised at rest is unstable even without delay: expect "
                    "divergence (a run that has not diverged yet is growing)"]
        bound = margin.delay_margin
        if bound is not None and math.isfinite(bound) and tau >= bound:
            return [f"tau = {tau:g} s is at or beyond the delay margin {bound:.6g} s of the "
                    "loop linearised at rest: expect divergence (a run that has not "
                    "diverged yet is growing)"]
        return []

    def parameters(self) -> dict:
        """All parameters of the run, flat (the ``parameters`` object of the JSON): the
        plant's, the settings, the controller's (and what its law reports, e.g. an LQR
        gain), the road's speed and seed."""
        speed = getattr(self.road, "speed", None)
        seed = getattr(self.road, "seed", None)
        return {**self.loop.parameters(), "speed": speed,
                "seed": None if seed is None else int(seed)}


def _prepare_python(loop: ClosedLoop) -> Callable[..., dict]:
    """Reference backend: a plain Python loop over the lambdified loop."""
    from workbench.codegen import lowering
    step = lowering.step_function(loop)
    control = lowering.control_function(loop)

    def run(road, reference):
        return _run_python(loop, step, control, road, reference)
    return run


def _run_python(loop, step, control, road: RoadSamples, reference: np.ndarray) -> dict:
    settings = loop.settings
    n = settings.steps
    per_control = settings.steps_per_control
    dt, period = settings.dt, settings.control_period
    d = loop.delay_steps
    structure = loop.structure
    nx, nm = len(structure.states), len(structure.memory)
    names = loop.rows
    bounded = list(structure.bounded)
    # array('d'): 8 bytes a sample (a list of floats costs 32) and a zero-copy numpy view.
    zeros = bytes(8 * n)
    rec = [array("d", zeros) for _ in names]
    q_s, qd_s = array("d", road.q_start), array("d", road.qdot_start)
    q_m, qd_m = array("d", road.q_mid), array("d", road.qdot_mid)
    q_e, qd_e = array("d", road.q_end), array("d", road.qdot_end)
    r0, r1, r2 = (array("d", a) for a in reference)

    x = [0.0] * nx
    memory = list(loop.numbers.initial)
    line = DelayLine(d)
    held = []  # u, u_applied and the signals of the period
    m_next = memory
    diverged_at = None
    steps_done = n
    k = 0
    bound = DIVERGENCE_BOUND
    isfinite = math.isfinite
    try:
        for k in range(n):
            if k % per_control == 0:
                j = k // per_control
                arguments = (*x, r0[j], r1[j], r2[j], period * line.in_flight,
                             line.oldest(), *memory)
                try:
                    out = control(*arguments)
                    # A finite sum: every output is a finite real (inf and nan propagate,
                    # a complex one makes isfinite raise); else the precise test.
                    finite = isfinite(sum(out)) or all(
                        type(v) is not complex and isfinite(v) for v in out)
                except (ArithmeticError, ValueError, TypeError) as exc:
                    # math raises where IEEE gives inf or nan: the same rule as the other
                    # backends (the module docstring), not a traceback.
                    raise _law_failure(loop, k, arguments, exc) from None
                if not finite:
                    raise _law_failure(loop, k, arguments)
                u_cmd = out[0]
                m_next = out[1:1 + nm]
                u_app = line.exchange(u_cmd)
                held = [u_cmd, u_app, *out[1 + nm:]]
            # One RK4 step (lowering.step_function) and the outputs at its start.
            out = step(*x, u_app, q_s[k], qd_s[k], q_m[k], qd_m[k], q_e[k], qd_e[k])
            for row, value in zip(rec, (*x, *held, *out[nx:]), strict=True):
                row[k] = value
            x = out[:nx]
            if (k + 1) % per_control == 0:
                memory = m_next
            # A finite sum means every state is finite (inf and nan propagate); only
            # otherwise is the precise test needed (finite states whose sum overflows).
            finite = isfinite(sum(x)) or all(isfinite(v) for v in x)
            if not finite or (bounded and max([abs(x[i]) for i in bounded]) > bound):
                diverged_at = (k + 1) * dt
                steps_done = k + 1
                break
    except OverflowError:
        # Python's float ** raises where IEEE arithmetic (the compiled backends) gives inf:
        # the same divergence, reported after the step it happened in.
        diverged_at = (k + 1) * dt
        steps_done = k + 1
        x = [math.nan] * nx
    arrays = {name: np.frombuffer(values, dtype=float)[:steps_done]
              for name, values in zip(names, rec, strict=True)}
    arrays["final_state"] = np.array(x)
    arrays["steps"] = steps_done
    arrays["diverged_at"] = diverged_at
    return arrays


def _law_failure(loop: ClosedLoop, sample: int, arguments: tuple,
                 exc: Exception | None = None) -> ValueError:
    """The error of a law whose outputs at ``arguments`` (the control instant of sample
    ``sample``) are not all finite reals, or whose evaluation raised ``exc``: the first
    such output with its IEEE value (:func:`workbench.sim.law_check.law_failure`)."""
    from workbench.codegen import lowering
    from workbench.sim.law_check import law_failure
    try:
        values = lowering.ieee_law_values(loop, arguments)
    except Exception:  # the law's error stays one line, whatever numpy does with it
        values = []
    for output, value in enumerate(values):
        if isinstance(value, complex) or not math.isfinite(value):
            return law_failure(loop, output, sample, value)
    reason = "" if exc is None else f" ({type(exc).__name__}: {exc})"
    return ValueError(f"controller {loop.controller.name}: its law cannot be evaluated at "
                      f"t = {sample * loop.settings.dt:.12g} s{reason}")


def _check_real_law(loop: ClosedLoop) -> None:
    """``ValueError`` if the law's expressions hold a non-real constant (``sympy.I``): no
    backend can compute it (C has no such number), so it is refused before any run (a
    property of the structure: :attr:`LoopStructure.non_real`)."""
    non_real = loop.structure.non_real
    if non_real:
        raise ValueError(f"controller {loop.controller.name}: {non_real[0]} has a non-real "
                         "constant (I): a law's outputs are real numbers")


def _road_samples(road: Road, settings: SimulationSettings) -> RoadSamples:
    """The road at the stage times, reused by consecutive runs on the same road and grid
    (a sweep: the samples of a 5 s bump cost more than its compiled run). Read-only, so
    that sharing them is safe; unhashable roads and long runs are sampled every time."""
    if settings.steps > _CACHED_ROAD_STEPS:
        return RoadSamples.from_road(road, settings)
    try:
        return _cached_road_samples(road, settings.dt, settings.steps)
    except TypeError:  # a road that cannot be a cache key
        return RoadSamples.from_road(road, settings)


#: Longest run whose road samples are cached (6 rows of 8 bytes: 48 MB).
_CACHED_ROAD_STEPS = 1_000_000


@functools.lru_cache(maxsize=2)
def _cached_road_samples(road: Road, dt: float, steps: int) -> RoadSamples:
    samples = RoadSamples.from_road(road, SimulationSettings(dt=dt, duration=steps * dt))
    samples.matrix.flags.writeable = False
    return samples


#: Backends by name. ``prepare(loop)`` does the start-up work (code generation,
#: compilation) and returns ``run(road_samples, reference) -> dict`` of the sample arrays
#: (by :attr:`ClosedLoop.rows`), ``final_state``, ``steps``, ``diverged_at``. Only ``run``
#: is timed. The compiled backends live in :mod:`workbench.sim.backends`.
BACKENDS: dict[str, Callable[..., Callable[..., dict]]] = {"python": _prepare_python}
#: Backends added on first use from :mod:`workbench.sim.backends`.
COMPILED_BACKENDS = ("casadi", "c")


def bytes_per_step(loop: ClosedLoop) -> int:
    """Memory [B] a run needs per RK4 step: the sample rows (and their copies) and the
    road's six rows, with the margin of :data:`workbench.core.memory.BYTES_PER_STEP`
    (which is this for the paper's 13 rows)."""
    return BYTES_PER_STEP + 16 * (len(loop.rows) - 13)


def run_bytes(loop: ClosedLoop) -> float:
    """Memory [B] of one run: :func:`bytes_per_step` per step and its delay line
    (:data:`workbench.core.memory.BYTES_PER_DELAY_PERIOD` per control period of τ)."""
    return (bytes_per_step(loop) * loop.settings.steps
            + BYTES_PER_DELAY_PERIOD * loop.delay_steps)


def simulate(controller: str | Controller | ClosedLoop, road: str | Road = "bump",
             plant_params: Parameters | None = None,
             controller_params: Parameters | None = None,
             settings: SimulationSettings | None = None,
             *, backend: str = "python", reference: Reference | str | None = None,
             plant: str | Plant = "quarter-car", vehicle: Parameters | None = None,
             gains: Parameters | None = None) -> SimulationResult:
    """Simulate one closed loop on one road.

    Parameters
    ----------
    controller : str, Controller or ClosedLoop
        A controller name (``"passive"``, ``"adaptive"``, ``"adaptive-nocomp"``,
        ``"skyhook"``, ``"lqr"``, ``"lqr-predictor"``, ``"PATH.py:NAME"``), a
        :class:`Controller`, or a whole :class:`ClosedLoop` (then ``plant_params``,
        ``controller_params``, ``settings`` and ``plant`` must not be given).
    road : str or Road
        ``"bump"``, ``"iso-a"`` … ``"iso-h"`` (default speed and seed) or a :class:`Road`.
    plant_params : Parameters, optional
        The plant's parameters (default: the plant's defaults).
    controller_params : Parameters, optional
        The controller's parameters (default: the controller's defaults).
    settings : SimulationSettings, optional
    backend : str
        ``"python"`` (reference loop), ``"casadi"`` (casadi's virtual machine, chunked calls) or
        ``"c"`` (generated C, compiled, one call).
    reference : Reference or str, optional
        ``x1r(t)`` (default 0).
    plant : str or Plant
        ``"quarter-car"`` (default) or ``"quarter-car-actuator"``.
    vehicle, gains : Parameters, optional
        Deprecated names of ``plant_params`` and ``controller_params`` (a
        ``DeprecationWarning``; removed in 0.3.0).

    Returns
    -------
    SimulationResult
    """
    plant_params = renamed_keyword("simulate", "vehicle", vehicle, "plant_params", plant_params)
    controller_params = renamed_keyword("simulate", "gains", gains, "controller_params",
                                        controller_params)
    if isinstance(controller, ClosedLoop):
        if plant_params is not None or controller_params is not None \
                or settings is not None or plant != "quarter-car":
            raise ValueError("simulate: give either a ClosedLoop or its parts, not both")
        loop = controller
    else:
        loop = ClosedLoop.build(controller, plant, plant_params, controller_params, settings)
    settings = loop.settings
    _check_real_law(loop)
    road = make_road(road, duration=settings.duration) if isinstance(road, str) else road
    if BYTES_PER_DELAY_PERIOD * loop.delay_steps < bytes_per_step(loop) * settings.steps:
        require_fits(run_bytes(loop), "duration/dt", f"a run of {settings.steps} RK4 steps")
    else:  # the delay line is what sizes it
        require_fits(run_bytes(loop), "tau/control_period",
                     f"a run with a delay line of {loop.delay_steps} commands")
    if backend in COMPILED_BACKENDS and backend not in BACKENDS:
        from workbench.sim import backends as compiled  # casadi and C: loaded when asked for
        BACKENDS.update(casadi=compiled.prepare_casadi, c=compiled.prepare_c)
    if backend not in BACKENDS:
        allowed = ", ".join(repr(b) for b in ("python", *COMPILED_BACKENDS))
        raise ValueError(f"backend must be one of {allowed} (got {backend!r})")
    if not isinstance(reference, Reference):
        reference = Reference(0 if reference is None else reference)

    samples = _road_samples(road, settings)
    per = settings.steps_per_control
    ref = reference.at_control_instants(settings)  # before the clock
    run = BACKENDS[backend](loop)
    start = time.perf_counter()
    out = run(samples, ref)
    wall = time.perf_counter() - start
    steps = out["steps"]
    return SimulationResult(
        loop=loop, road=road, backend=backend, t=np.arange(steps) * settings.dt,
        series={name: out[name] for name in loop.rows},
        q=samples.q_start[:steps], qdot=samples.qdot_start[:steps],
        final_state=out["final_state"],
        reference=ref[0][np.arange(steps) // per],
        diverged=out["diverged_at"] is not None, diverged_at=out["diverged_at"],
        wall_seconds=wall,
    )
