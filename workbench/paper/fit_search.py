"""The search of the Table 2 fit: a global stage over the box, local refinements, candidates.

The steps of :func:`workbench.paper.gain_fit.fit_gains` that look for the point:

* :func:`global_stage`: scrambled Sobol (or LHS) points of the box's unit cube, every one
  run on both roads of Table 3 with both controllers through
  :func:`workbench.explore.sweep.run_sweep`, the law with compensation once per reading of
  Eq. 6 (without compensation ``e2`` holds no θ, so the reading cannot matter there);
* :class:`Evaluator`: the four cells (or the bump with compensation alone) at one point of
  the cube, each parameter set simulated once and counted;
* :func:`refine_per_reading`: bounded Nelder–Mead (:func:`nelder_mead`) from the best global
  points of each reading of Eq. 6, the candidates for the best point;
* :func:`run_stand_ins` and :func:`pick_best`: the stand-ins compete too, so the fit is never
  worse than them;
* :func:`floor_candidates`: the same two stages on the bump-with-compensation RMS alone
  (the floor: an upper bound on the box's infimum).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from workbench.controllers.adaptive import AdaptiveParameters
from workbench.explore.sweep import RandomAxis, SweepSpec, run_sweep
from workbench.paper.fit_problem import (
    CELLS,
    NAMES,
    ROADS,
    FitBox,
    RunSettings,
    gaps_percent,
    objective,
    paper_value,
    unit_points,
)

__all__ = ["Candidate", "Evaluator", "GlobalStage", "StandIns", "best_per_reading",
           "floor_candidates", "global_stage", "nelder_mead", "pick_best",
           "refine_per_reading", "run_stand_ins"]

#: The objective the optimiser sees for a diverged point (any finite objective is lower:
#: a 10 m/s² cell is a gap of ~1e4).
_DIVERGED = 1e12


@dataclass(frozen=True)
class _BoxSweep(SweepSpec):
    """A sweep whose samples are the box's points (log axes, θ̂(0) inside [θ_min, θ_max]):
    the engine's own samples are independent and uniform, so this spec supplies the table
    it would have drawn (everything else — validation, chunks, dask — is the engine's)."""

    box: FitBox = field(default_factory=FitBox)

    def sample_table(self) -> dict[str, np.ndarray]:
        return self.box.values(unit_points(self.samples, self.sampler, self.sample_seed))


@dataclass(frozen=True, eq=False)
class GlobalStage:
    """The global stage's points and what they gave.

    Attributes
    ----------
    unit : numpy.ndarray
        The points, shape ``(budget, 6)``, in the unit cube (coordinates :data:`NAMES`).
    parameters : dict
        The box's parameters at the points, ``{name: (budget,) array}``.
    cells : dict
        ``{reading: {cell: (budget,) array}}``: Table 3's four controlled RMS sprung
        accelerations [m/s²] per reading of Eq. 6 (NaN: diverged); the cells without
        compensation are the same arrays under every reading.
    objective : dict
        ``{reading: (budget,) array}``: the squared relative gap to Table 3 (``inf``:
        a cell diverged).
    simulations : int
        Runs made.
    """

    unit: np.ndarray
    parameters: dict
    cells: dict
    objective: dict
    simulations: int

    def samples(self) -> dict:
        """Every point as the result's samples (``GainFit.samples``): unit coordinates and
        parameters, per reading its four cells and its objective (None: diverged)."""
        return {"unit": self.unit.tolist(),
                "parameters": {k: v.tolist() for k, v in self.parameters.items()},
                "table3": {e: {c: [None if not math.isfinite(v) else float(v)
                                   for v in table[c]] for c in CELLS}
                           for e, table in self.cells.items()},
                "objective": {e: [None if not math.isfinite(v) else float(v) for v in j]
                              for e, j in self.objective.items()}}


def _objective_array(table: dict, n: int) -> np.ndarray:
    """:func:`~workbench.paper.fit_problem.objective` of ``n`` points at once (``inf``
    where a cell diverged)."""
    total = np.zeros(n)
    for c in CELLS:
        total += ((table[c] - paper_value(c)) / paper_value(c)) ** 2
    return np.where(np.isfinite(total), total, np.inf)


def global_stage(box: FitBox, budget: int, sampler: str, seed: int, runs: RunSettings, *,
                 progress: bool, say: Callable[[str], None]) -> GlobalStage:
    """Run the box's unit-cube points on Table 3's four controlled cells (a sweep).

    One sweep per road and reading of Eq. 6 through the sweep engine; the law without
    compensation runs with the first reading only (its ``e2`` holds no θ, so the reading
    cannot change it) and its cells are shared by the readings.

    Parameters
    ----------
    box : FitBox
        The parameters searched.
    budget : int
        Points of the cube.
    sampler : {"sobol", "lhs"}
    seed : int
        The sampler's seed (scrambling).
    runs : RunSettings
        Backend, durations and threads (the sweep's workers).
    progress : bool
        The sweep engine's progress bars on stderr.
    say : callable
        Where a line of progress goes.

    Returns
    -------
    GlobalStage
    """
    unit = unit_points(budget, sampler, seed)
    params = box.values(unit)
    randoms = tuple(RandomAxis(n, float(params[n].min()), float(params[n].max()))
                    for n in NAMES)
    cells: dict[str, dict[str, np.ndarray]] = {e: {} for e in box.e2_theta}
    simulations = 0
    for road in ROADS:
        for i, reading in enumerate(box.e2_theta):
            # Without compensation e2 holds no θ: one reading decides that cell for all.
            controllers = ("adaptive", "adaptive-nocomp") if i == 0 else ("adaptive",)
            spec = _BoxSweep(controllers=controllers, road=road, backend=runs.backend,
                             random=randoms, samples=budget, sampler=sampler,
                             sample_seed=seed, box=box,
                             fixed={"e2_theta": reading, "duration": runs.durations[road]})
            say(f"global stage, {road}, e2_theta={reading}: {budget * len(controllers)} runs")
            ds = run_sweep(spec, workers=runs.workers, progress=progress)
            simulations += budget * len(controllers)
            for c in controllers:
                cells[reading][f"{c}/{road}"] = ds["rms_sprung_acc"].sel(controller=c).values
    nocomp = {c: cells[box.e2_theta[0]][c] for c in CELLS if "nocomp" in c}
    for reading in box.e2_theta:
        cells[reading].update(nocomp)
    return GlobalStage(unit=unit, parameters=params, cells=cells,
                       objective={e: _objective_array(cells[e], budget) for e in box.e2_theta},
                       simulations=simulations)


def _point_key(x, reading: str, *, only_bump: bool) -> tuple:
    """The cache's key of a point: its coordinates rounded to 15 decimals (points the
    optimiser reaches twice by different arithmetic are one parameter set)."""
    return (tuple(np.round(np.clip(x, 0, 1), 15)), reading, only_bump)


class Evaluator:
    """Table 3's controlled cells at points of the box's unit cube, each parameter set run
    once (the local stage, the floor's refinement and the one-at-a-time sensitivity revisit
    points: a revisit is neither run nor counted again).

    Parameters
    ----------
    box : FitBox
    runs : RunSettings

    Attributes
    ----------
    evaluations : int
        Parameter sets run (one per point and reading, the bump alone counted apart).
    simulations : int
        Runs made.
    """

    def __init__(self, box: FitBox, runs: RunSettings):
        self.box, self.runs = box, runs
        self._cache: dict[tuple, dict] = {}
        self.evaluations = 0
        self.simulations = 0

    def cells(self, x, reading: str) -> dict[str, float | None]:
        """The four controlled cells [m/s²] at unit-cube point ``x`` under ``reading`` of
        Eq. 6 (None: diverged)."""
        gains = self.box.parameters(x, reading)
        key = _point_key(x, reading, only_bump=False)
        if key not in self._cache:
            self._cache[key] = self.runs.table3_cells(gains)
            self.simulations += len(CELLS)
            self.evaluations += 1
        return self._cache[key]

    def bump(self, x, reading: str) -> float | None:
        """Table 3's bump with compensation alone [m/s²] at ``x`` (None: diverged)."""
        gains = self.box.parameters(x, reading)
        key = _point_key(x, reading, only_bump=True)
        if key not in self._cache:
            self._cache[key] = {"adaptive/bump": self.runs.rms("adaptive", "bump", gains)}
            self.simulations += 1
            self.evaluations += 1
        return self._cache[key]["adaptive/bump"]


def _initial_simplex(x0: np.ndarray) -> np.ndarray:
    """Steps of 0.05 of the unit cube, inward at a bound (Nelder–Mead's default 5 % of
    each coordinate collapses for coordinates near 0)."""
    points = [x0]
    for i in range(x0.size):
        x = x0.copy()
        x[i] += 0.05 if x0[i] + 0.05 <= 1 else -0.05
        points.append(x)
    return np.array(points)


def nelder_mead(fun: Callable[[np.ndarray], float], x0: np.ndarray,
                maxfev: int) -> np.ndarray:
    """Bounded Nelder–Mead (:func:`scipy.optimize.minimize`) of ``fun`` in the unit cube.

    Parameters
    ----------
    fun : callable
        The function of a unit-cube point to minimise (finite: a diverged point is a large
        number, not ``inf``).
    x0 : numpy.ndarray
        The start.
    maxfev : int
        Most evaluations of ``fun``; 0: ``x0`` itself.

    Returns
    -------
    numpy.ndarray
        The point found, clipped to the cube.
    """
    from scipy import optimize
    if maxfev <= 0:
        return x0
    res = optimize.minimize(fun, x0, method="Nelder-Mead", bounds=[(0, 1)] * len(NAMES),
                            options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-7,
                                     "initial_simplex": _initial_simplex(x0)})
    return np.clip(res.x, 0, 1)


@dataclass(frozen=True, eq=False)
class Candidate:
    """A point that competes in a minimum: the best point's or the floor's.

    Attributes
    ----------
    value : float or None
        What is minimised at the point: the objective, or the floor's bump-with-compensation
        RMS [m/s²] (None: diverged).
    unit : numpy.ndarray
        The point in the unit cube.
    reading : str
        The reading of Eq. 6 (``e2_theta``).
    source : str
        Where it comes from: ``"global"``, ``"local"``, ``"defaults"`` (the stand-ins) or
        ``"best"`` (the best point, as a floor candidate).
    """

    value: float | None
    unit: np.ndarray
    reading: str
    source: str


def refine_per_reading(sampled: GlobalStage, evaluator: Evaluator, starts: int,
                       local_evaluations: int,
                       tick: Callable[[], None]) -> list[Candidate]:
    """The candidates for the best point, per reading of Eq. 6: its best global points and
    their local refinements of the objective.

    Parameters
    ----------
    sampled : GlobalStage
    evaluator : Evaluator
        Runs the refinements' points.
    starts : int
        Refinements per reading, from its best global points (0: none). The best global
        point of each reading competes whatever ``starts`` is.
    local_evaluations : int
        Objective evaluations per refinement.
    tick : callable
        Called once per objective evaluation (the local stage's progress bar).

    Returns
    -------
    list of Candidate
        Per reading, in the box's order: the global points, then the refined ones.
    """
    candidates = []
    for reading, global_j in sampled.objective.items():
        order = [i for i in np.argsort(global_j, kind="stable")
                 if math.isfinite(global_j[i])][:max(starts, 1)]
        # The best global point of each reading always competes; only the first
        # ``starts`` are refined (starts = 0: the global stage alone).
        for i in order:
            candidates.append(Candidate(float(global_j[i]), sampled.unit[i], reading, "global"))
        for i in order[:starts]:

            def fun(x, reading=reading):
                tick()
                value = objective(evaluator.cells(x, reading))
                return value if math.isfinite(value) else _DIVERGED
            x = nelder_mead(fun, sampled.unit[i].copy(), local_evaluations)
            candidates.append(Candidate(objective(evaluator.cells(x, reading)), x, reading,
                                        "local"))
    return candidates


@dataclass(frozen=True, eq=False)
class StandIns:
    """The workbench's stand-in parameters (:class:`AdaptiveParameters`'s defaults) on
    Table 3's four controlled cells.

    Attributes
    ----------
    gains : AdaptiveParameters
    cells : dict
        RMS sprung acceleration [m/s²] per cell (None: diverged).
    objective : float
        Their squared relative gap to Table 3.
    unit : numpy.ndarray or None
        Their point of the box's unit cube (None: outside the box).
    simulations : int
        Runs made.
    """

    gains: AdaptiveParameters
    cells: dict
    objective: float
    unit: np.ndarray | None
    simulations: int

    def candidates(self) -> list[Candidate]:
        """The stand-ins as a candidate for the best point (none if outside the box)."""
        if self.unit is None:
            return []
        return [Candidate(self.objective, self.unit, self.gains.e2_theta, "defaults")]

    def to_dict(self) -> dict:
        """The result's ``defaults``."""
        gaps = gaps_percent(self.cells)
        return {"parameters": asdict(self.gains), "table3": self.cells, "gaps": gaps,
                "gaps_percent": gaps,
                "objective": self.objective if math.isfinite(self.objective) else None}


def run_stand_ins(box: FitBox, runs: RunSettings) -> StandIns:
    """Run the stand-ins on Table 3's four controlled cells.

    Parameters
    ----------
    box : FitBox
        Whose unit cube they are placed in.
    runs : RunSettings

    Returns
    -------
    StandIns
    """
    gains = AdaptiveParameters()
    cells = runs.table3_cells(gains)
    return StandIns(gains=gains, cells=cells, objective=objective(cells),
                    unit=box.unit(gains), simulations=len(CELLS))


def _finite(candidates: list[Candidate]) -> list[Candidate]:
    return [c for c in candidates if math.isfinite(c.value)]


def pick_best(candidates: list[Candidate]) -> Candidate:
    """The candidate of the lowest objective (the first of equals).

    Raises
    ------
    ValueError
        If every candidate diverged.
    """
    finite = _finite(candidates)
    if not finite:
        raise ValueError("calibrate: every point of the box diverged (no fit): enlarge the "
                         "budget or change the box")
    return min(finite, key=lambda c: c.value)


def best_per_reading(candidates: list[Candidate]) -> dict[str, float]:
    """The lowest finite objective among ``candidates`` per reading of Eq. 6 (the result's
    ``best_per_reading``), in the order the readings first appear."""
    out: dict[str, float] = {}
    for c in _finite(candidates):
        out[c.reading] = min(c.value, out.get(c.reading, math.inf))
    return out


def floor_candidates(sampled: GlobalStage, evaluator: Evaluator, starts: int,
                     local_evaluations: int, tick: Callable[[], None]) -> list[Candidate]:
    """The candidates for the floor: per reading of Eq. 6 the lowest global
    bump-with-compensation RMS (Table 3's first controlled cell) and, with ``starts`` > 0,
    its local refinement of that cell alone.

    Parameters
    ----------
    sampled : GlobalStage
    evaluator : Evaluator
        Runs the refinement's points (the bump alone).
    starts : int
        0: no refinement.
    local_evaluations : int
        Evaluations of the refinement.
    tick : callable
        Called once per evaluation (the local stage's progress bar).

    Returns
    -------
    list of Candidate
        ``value``: the RMS [m/s²]; a refinement that diverged is left out.
    """
    candidates = []
    for reading, table in sampled.cells.items():
        values = table["adaptive/bump"]
        ok = np.where(np.isfinite(values))[0]
        if ok.size == 0:
            continue
        i = ok[np.argmin(values[ok])]
        candidates.append(Candidate(float(values[i]), sampled.unit[i], reading, "global"))

        def bump(x, reading=reading):
            tick()
            value = evaluator.bump(x, reading)
            return _DIVERGED if value is None else value
        if starts > 0:
            x = nelder_mead(bump, sampled.unit[i].copy(), local_evaluations)
            value = evaluator.bump(x, reading)
            if value is not None:
                candidates.append(Candidate(value, x, reading, "local"))
    return candidates
