"""Defaults of the baseline controllers (skyhook, LQR) chosen by one stated criterion.

**Criterion.** The best comfort — the smallest RMS sprung acceleration on Table 3's ISO 8608
class C road (:func:`workbench.explore.scenarios.scenarios` ``["iso-c"]``: its default
speed, seed and duration) — among the designs whose RMS suspension travel on the same road
does not exceed the passive car's, simulated on the paper's quarter car with the paper's
delay τ = 0.01 s in the loop. A design whose run diverges is not admissible.

* :func:`skyhook_default` — a 1-D search over ``c_sky``. Comfort improving with ``c_sky``
  until the travel becomes binding is *checked* on the grid (``comfort_monotone``), not
  assumed.
* :func:`lqr_default` — ``w_acc = 1``, ``w_tire`` and ``w_u`` fixed
  (:data:`LQR_FIXED_WEIGHTS`, reasons there), a 1-D search over ``w_travel`` on a log scale.
  The predictor shares the weights; it is evaluated at the chosen ones (and the same
  search can be run for it, ``controller="lqr-predictor"``, to see what it would choose).

The search (:func:`best_admissible`) evaluates a geometric grid, then halves the bracket
around the best admissible point (a bisection where a neighbour is inadmissible) until the
bracket is within ``rtol``. The optimum is then rounded to 3 significant digits: the better
admissible of the two 3-digit neighbours of the optimum, both re-simulated
(``chosen``). A search takes one simulation per point (≈ 2 s each with the Python
backend, ≈ 40 points, ≈ 2.5 min): it is a study, run on request (:func:`baseline_study`),
not in the test suite, which re-checks the criterion at the defaults only.

Findings of the study at the defaults (the numbers are in the docstrings of
:class:`~workbench.controllers.skyhook.SkyhookParameters` and
:class:`~workbench.controllers.lqr.LqrParameters`): skyhook is stopped by the travel
limit (its comfort keeps improving with ``c_sky`` up to the delay's stability limit); the
LQR comfort is not monotone in ``w_travel`` and its best admissible point lies just above
the travel limit; the textbook predictor, at the same weights or at its own best
``w_travel``, is worse for comfort than the LQR that ignores the delay (it does not
predict the road).

Examples
--------
>>> round(tire_weight(), -1)
2470.0
>>> significant_neighbours(15347.2)
(15300.0, 15400.0)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from itertools import pairwise

import numpy as np

from workbench.core.params import SimulationSettings
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.roads.profiles import Road

__all__ = ["CRITERION", "LQR_FIXED_WEIGHTS", "PAPER_TAU", "BaselineDefault", "Evaluation",
           "baseline_margins", "baseline_study", "baseline_table", "best_admissible",
           "criterion_scenario", "evaluate", "lqr_default", "significant_neighbours",
           "skyhook_default", "tire_weight"]

#: The paper's actuator delay [s], present in every run of the criterion.
PAPER_TAU = 0.01
#: The criterion, in one sentence (for reports and the JSON).
CRITERION = ("smallest RMS sprung acceleration on Table 3's ISO 8608 class C road (default "
             "speed, seed and duration) among the designs whose RMS suspension travel there "
             "does not exceed the passive car's, with the paper's delay tau = 0.01 s in the "
             "simulation, on the paper's quarter car")


def tire_weight(plant_params: QuarterCarParameters | None = None) -> float:
    """Bryson's weight on the tyre deflection, ``1/δ²`` [1/m²], with ``δ = (m_s + m_u)·g/k_u``
    the static tyre deflection: the deflection at which the dynamic load equals the
    static load (the wheel would lift off) is weighted as 1 m/s² of body acceleration."""
    plant_params = plant_params or QuarterCarParameters()
    return 1.0 / (plant_params.static_tire_load / plant_params.k_u) ** 2


#: The LQR weights held fixed in :func:`lqr_default`.
#:
#: * ``w_acc = 1`` [1/(m/s²)²] sets the scale of the cost;
#: * ``w_tire = 2.47e3`` [1/m²] is :func:`tire_weight` to 3 digits (Bryson's rule: a tyre
#:   deflection equal to the static one weighs as 1 m/s²): road holding weighed on a
#:   stated scale rather than ignored (the criterion itself does not see the tyre load;
#:   :class:`Evaluation` reports it);
#: * ``w_u = 1e-8`` [1/N²] is 0.1 % of the weight ``w_acc/m_s² ≈ 9.5e-6`` the force
#:   already carries through ``z̈_s = (… + u)/m_s`` (the cross term): the force is
#:   nearly free beyond what it does to comfort (the gain moves by ≤ 0.2 % between
#:   ``w_u = 1e-8`` and 1e-10), so what limits the design is the travel constraint, swept
#:   through ``w_travel``. (On the actuator plant ``R = w_u`` alone: there the same
#:   ``w_u`` gives far larger gains — these defaults are designed on the paper's car.)
LQR_FIXED_WEIGHTS = {"w_acc": 1.0, "w_tire": 2.47e3, "w_u": 1e-8}


@dataclass(frozen=True)
class Evaluation:
    """One simulation of the criterion: a design value and its two RMS numbers.

    Attributes
    ----------
    value : float or None
        The searched parameter (``c_sky`` or ``w_travel``; None for a fixed design).
    rms_sprung_acc, rms_suspension_travel : float
        [m/s²], [m] (``inf`` if the run diverged).
    diverged : bool
    rms_dynamic_tire_load : float
        [N], for information (not part of the criterion; ``inf`` if diverged).
    """

    value: float | None
    rms_sprung_acc: float
    rms_suspension_travel: float
    diverged: bool = False
    rms_dynamic_tire_load: float = math.nan

    def admissible(self, travel_limit: float) -> bool:
        """Not diverged and its RMS travel at most ``travel_limit``."""
        return not self.diverged and self.rms_suspension_travel <= travel_limit


def criterion_scenario(tau: float = PAPER_TAU) -> tuple[Road, SimulationSettings]:
    """Table 3's class C road and its settings, with the delay ``tau`` (the paper's)."""
    from workbench.explore.scenarios import scenarios
    road, settings = scenarios()["iso-c"]
    return road, settings.replace(tau=tau)


def evaluate(controller: str, params=None, road: Road | None = None,
             settings: SimulationSettings | None = None, *, backend: str = "python",
             value: float | None = None, plant: str = "quarter-car") -> Evaluation:
    """Simulate one design and return its :class:`Evaluation` (default road and settings:
    :func:`criterion_scenario`)."""
    from workbench.closed_loop import ClosedLoop
    from workbench.sim.simulation import simulate
    if road is None or settings is None:
        default_road, default_settings = criterion_scenario()
        road = road if road is not None else default_road
        settings = settings if settings is not None else default_settings
    loop = ClosedLoop.build(controller, plant, controller_params=params, settings=settings)
    result = simulate(loop, road, backend=backend)
    metrics = result.metrics()
    acc, travel = metrics["rms_sprung_acc"], metrics["rms_suspension_travel"]
    if result.diverged or acc is None or travel is None:
        return Evaluation(value, math.inf, math.inf, diverged=True,
                          rms_dynamic_tire_load=math.inf)
    load = metrics.get("rms_dynamic_tire_load")
    return Evaluation(value, float(acc), float(travel),
                      rms_dynamic_tire_load=math.nan if load is None else float(load))


def best_admissible(run: Callable[[float], Evaluation], grid, travel_limit: float, *,
                    rtol: float = 1e-3, bounds: tuple[float, float] = (0.0, math.inf),
                    max_runs: int = 200) -> tuple[float, dict[float, Evaluation]]:
    """The value of smallest RMS acceleration among the admissible ones, refined.

    Parameters
    ----------
    run : callable
        ``run(value) -> Evaluation``.
    grid : sequence of float
        Positive starting values (geometric spacing: the refinement halves brackets in
        log scale).
    travel_limit : float
        Admissible: RMS travel at most this [m], not diverged.
    rtol : float
        Stop when both neighbours of the best point are within a factor ``1 + rtol``.
    bounds : (float, float)
        Allowed values: the grid is extended (by its own ratio) past an end where the best
        point lies, within these.
    max_runs : int
        ``RuntimeError`` beyond this many simulations.

    Returns
    -------
    best : float
    points : dict of float to Evaluation
        Every simulation made, by value.
    """
    points = {float(x): run(float(x)) for x in grid}
    ratio = max(b / a for a, b in pairwise(sorted(points)))
    while True:
        xs = sorted(points)
        admissible = [x for x in xs if points[x].admissible(travel_limit)]
        if not admissible:
            raise ValueError(f"no admissible design on the grid {xs[0]:g} … {xs[-1]:g}: "
                             f"every run exceeds the travel limit {travel_limit:g} m or "
                             "diverges")
        best = min(admissible, key=lambda x: points[x].rms_sprung_acc)
        i = xs.index(best)
        new = []
        if i == 0 and best / ratio >= bounds[0] and best / ratio > 0:
            new.append(best / ratio)  # the best is at the low end: look further
        if i == len(xs) - 1 and best * ratio <= bounds[1]:
            new.append(best * ratio)
        for j in (i - 1, i + 1):
            if 0 <= j < len(xs) and max(xs[j], best) / min(xs[j], best) > 1 + rtol:
                new.append(math.sqrt(xs[j] * best))  # halve the bracket (log scale)
        if not new:
            return best, points
        if len(points) + len(new) > max_runs:
            raise RuntimeError(f"search: more than {max_runs} simulations")
        for x in new:
            points[x] = run(x)


def significant_neighbours(x: float, digits: int = 3) -> tuple[float, float]:
    """The two numbers of ``digits`` significant digits around ``x > 0`` (equal if ``x``
    has ``digits`` digits)."""
    unit = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    scaled = x / unit
    if abs(scaled - round(scaled)) <= 1e-9 * scaled:  # already 3 digits (to rounding)
        scaled = round(scaled)
    low, high = math.floor(scaled) * unit, math.ceil(scaled) * unit
    return float(f"{low:.{digits}g}"), float(f"{high:.{digits}g}")


@dataclass(frozen=True)
class BaselineDefault:
    """A default chosen by the criterion, and the numbers behind it.

    Attributes
    ----------
    controller, parameter : str
        The controller and the searched field.
    value : float
        The default: 3 significant digits, admissible when re-simulated.
    optimum : float
        The search's optimum before rounding.
    params : Parameters
        The controller's parameters at ``value``.
    passive : Evaluation
        The passive car on the same road (its travel is the limit).
    chosen : Evaluation
        ``value`` re-simulated.
    points : tuple of Evaluation
        Every simulation of the search, by increasing value.
    comfort_monotone : bool
        Whether the RMS acceleration decreases strictly with the design's aggressiveness
        over the searched points up to the optimum (for skyhook: increasing ``c_sky``;
        for LQR: decreasing ``w_travel``).
    travel_binding : bool
        Whether the next more aggressive point of the search is inadmissible (the
        travel limit, not the comfort itself, stops the search).
    extra : dict
        Other numbers (the predictor at the same weights, the fixed weights).
    """

    controller: str
    parameter: str
    value: float
    optimum: float
    params: object
    passive: Evaluation
    chosen: Evaluation
    points: tuple[Evaluation, ...]
    comfort_monotone: bool
    travel_binding: bool
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain numbers for JSON."""
        out = asdict(self)
        out["params"] = self.params.to_dict()
        return out


def _choose(controller: str, parameter: str, make_params, grid, aggressive_up: bool,
            backend: str, rtol: float, bounds, tau: float) -> BaselineDefault:
    road, settings = criterion_scenario(tau)
    passive = evaluate("passive", road=road, settings=settings, backend=backend)
    limit = passive.rms_suspension_travel

    def run(x: float) -> Evaluation:
        return evaluate(controller, make_params(x), road, settings, backend=backend,
                        value=x)

    optimum, points = best_admissible(run, grid, limit, rtol=rtol, bounds=bounds)
    low, high = significant_neighbours(optimum)
    candidates = [points[x] if x in points else run(x) for x in sorted({low, high})]
    admissible = [e for e in candidates if e.admissible(limit)]
    if not admissible:
        raise RuntimeError(f"{controller}: neither 3-digit neighbour of the optimum "
                           f"{optimum:g} is admissible ({low:g}, {high:g})")
    chosen = min(admissible, key=lambda e: e.rms_sprung_acc)
    for e in candidates:
        points.setdefault(e.value, e)

    # Aggressiveness order: the search's points from the least to the most aggressive.
    ordered = sorted(points.values(), key=lambda e: e.value, reverse=not aggressive_up)
    position = next(i for i, e in enumerate(ordered) if e.value == optimum)
    upto = [e.rms_sprung_acc for e in ordered[:position + 1]]
    monotone = all(b < a for a, b in pairwise(upto))
    after = ordered[position + 1] if position + 1 < len(ordered) else None
    binding = after is not None and not after.admissible(limit)
    return BaselineDefault(controller, parameter, chosen.value, optimum,
                           make_params(chosen.value), passive, chosen,
                           tuple(sorted(points.values(), key=lambda e: e.value)),
                           monotone, binding)


def skyhook_default(*, backend: str = "python", grid=None, rtol: float = 1e-3,
                    tau: float = PAPER_TAU) -> BaselineDefault:
    """``c_sky`` by the criterion of the module docstring.

    Parameters
    ----------
    backend : str
        Simulation backend (``"python"``, ``"c"``, …).
    grid : sequence of float, optional
        Starting values [N·s/m] (default 250 … 64 000, ratio √2).
    rtol : float
        Relative resolution of the search.
    tau : float
        The delay in the runs [s] (the paper's).

    Returns
    -------
    BaselineDefault
    """
    from workbench.controllers.skyhook import SkyhookParameters
    grid = grid if grid is not None else 250.0 * np.sqrt(2.0) ** np.arange(17)
    return _choose("skyhook", "c_sky", lambda c: SkyhookParameters(c_sky=c), grid,
                   aggressive_up=True, backend=backend, rtol=rtol,
                   bounds=(0.0, SkyhookParameters.ranges["c_sky"].high), tau=tau)


def lqr_default(*, controller: str = "lqr", backend: str = "python", grid=None,
                rtol: float = 1e-3, tau: float = PAPER_TAU,
                fixed: dict | None = None) -> BaselineDefault:
    """``w_travel`` (the other weights :data:`LQR_FIXED_WEIGHTS`) by the criterion.

    Parameters
    ----------
    controller : {"lqr", "lqr-predictor"}
        The law the criterion is evaluated on (the defaults are chosen on ``"lqr"``; the
        predictor at the chosen weights is in ``extra["predictor"]``).
    backend, rtol, tau
        As :func:`skyhook_default`.
    grid : sequence of float, optional
        Starting values [1/m²] (default 1 … 1e7, ratio √10).
    fixed : dict, optional
        The fixed weights (default :data:`LQR_FIXED_WEIGHTS`).

    Returns
    -------
    BaselineDefault
    """
    from workbench.controllers.lqr import LqrParameters
    fixed = dict(LQR_FIXED_WEIGHTS if fixed is None else fixed)
    grid = grid if grid is not None else 10.0 ** np.arange(0.0, 7.01, 0.5)
    out = _choose(controller, "w_travel", lambda w: LqrParameters(w_travel=w, **fixed), grid,
                  aggressive_up=False, backend=backend, rtol=rtol,
                  bounds=(1e-6, LqrParameters.ranges["w_travel"].high), tau=tau)
    road, settings = criterion_scenario(tau)
    other = "lqr-predictor" if controller == "lqr" else "lqr"
    out.extra.update(fixed_weights=fixed, **{other.replace("-", "_"): evaluate(
        other, out.params, road, settings, backend=backend, value=out.value)})
    return out


def baseline_table(*, backend: str = "python", tau: float = PAPER_TAU,
                   controllers=("passive", "skyhook", "lqr", "lqr-predictor"),
                   ) -> list[dict]:
    """RMS acceleration and travel of the baselines at their defaults on Table 3's two
    roads (bump and class C), with the delay ``tau``: one row per controller and road."""
    from workbench.explore.scenarios import scenarios
    rows = []
    for road_name, (road, settings) in scenarios().items():
        for controller in controllers:
            e = evaluate(controller, None, road, settings.replace(tau=tau), backend=backend)
            rows.append({"road": road_name, "controller": controller,
                         "rms_sprung_acc": e.rms_sprung_acc,
                         "rms_suspension_travel": e.rms_suspension_travel,
                         "rms_dynamic_tire_load": e.rms_dynamic_tire_load,
                         "diverged": e.diverged})
    return rows


def baseline_margins(controllers=("skyhook", "lqr"), plant: str = "quarter-car") -> dict:
    """The delay margin of each baseline at its defaults, by
    :func:`workbench.lti.margins.margin_summary` (the predictor's memory is a state of
    the loop: the linearisation refuses it, so it is not in the default list)."""
    from workbench.closed_loop import ClosedLoop
    from workbench.lti.margins import margin_summary
    return {c: margin_summary(ClosedLoop.build(c, plant)) for c in controllers}


def baseline_study(*, backend: str = "python") -> dict:
    """The whole study: both searches, the table at the defaults and the margins
    (several minutes). JSON-safe through :func:`workbench.core.json_output.dumps`."""
    return {"criterion": CRITERION, "skyhook": skyhook_default(backend=backend).to_dict(),
            "lqr": lqr_default(backend=backend).to_dict(),
            "table": baseline_table(backend=backend), "margins": baseline_margins()}
