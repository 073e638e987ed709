"""The two points the Table 2 fit reports, re-simulated: the best point and the floor point.

Every number reported about them is :func:`~workbench.sim.simulation.simulate`'s, run again
with their parameters (:func:`resimulate_best`, :func:`floor_point`): Table 3's four
controlled cells, Eq. 4's constraints, the delay margins of both laws linearised at rest
(:func:`delay_margins`) and the decomposition of z̈_s into the residual of the delayed
cancellation ``θ[f(t) − f(t − τ)]`` and the rest (:func:`delay_mismatch`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from workbench.controllers.adaptive import AdaptiveParameters
from workbench.paper.fit_problem import CELLS, FitBox, RunSettings, gaps_percent, objective
from workbench.paper.fit_search import Candidate

__all__ = ["BestPoint", "FloorPoint", "delay_margins", "delay_mismatch", "floor_point",
           "resimulate_best"]


def delay_margins(gains: AdaptiveParameters) -> dict:
    """The delay margins of both adaptive laws with ``gains``, linearised at rest
    (:func:`workbench.lti.margins.margin_summary`): per controller ``delay_margin`` [s],
    ``reason`` and ``exceeds_tau`` (the margin above τ = 10 ms).

    A margin that cannot be computed — a law the linearisation refuses there (e.g. θ̂(0)
    on a bound of Eq. 3: its projection moves the memory to first order at rest) or a
    numerical failure — is ``None`` with ``computed: false`` and the reason, never an
    error: the fit's result does not depend on it and is kept.
    """
    from workbench.closed_loop import ClosedLoop
    from workbench.lti.margins import margin_summary
    out = {}
    for c in ("adaptive", "adaptive-nocomp"):
        try:
            m = margin_summary(ClosedLoop.build(c, controller_params=gains))
        except (ValueError, ArithmeticError) as exc:
            reason = (str(exc).splitlines() or [type(exc).__name__])[0]
            out[c] = {"delay_margin": None, "reason": f"not computed: {reason}",
                      "exceeds_tau": None, "computed": False}
            continue
        out[c] = {"delay_margin": m["delay_margin"], "reason": m["reason"],
                  "exceeds_tau": None if m["delay_margin"] is None
                  else m["delay_margin"] > 0.01}
    return out


def delay_mismatch(result) -> dict | None:
    """The RMS decomposition of one run's z̈_s [m/s²]: the residual of the delayed
    cancellation ``θ[f(t) − f(t − τ)]``
    (:func:`workbench.paper.delay_mismatch.delay_mismatch_acceleration`, Eq. 2b under the delay)
    and the rest.

    Parameters
    ----------
    result : SimulationResult

    Returns
    -------
    dict or None
        ``rms_sprung_acc``, ``rms_delay_residual``, ``rms_rest`` and ``correlation`` (ρ of
        the residual and the rest; None if either is constant), or None if the run diverged.
    """
    from workbench.paper.delay_mismatch import delay_mismatch_acceleration
    from workbench.sim.metrics import rms
    if result.diverged:
        return None
    acc = result.series["sprung_acc"]
    residual = delay_mismatch_acceleration(result)
    rest = acc - residual
    corr = (float(np.corrcoef(residual, rest)[0, 1])
            if np.std(residual) > 0 and np.std(rest) > 0 else None)
    return {"rms_sprung_acc": rms(acc), "rms_delay_residual": rms(residual),
            "rms_rest": rms(rest), "correlation": corr}


def _cells(runs: dict) -> dict[str, float | None]:
    return {c: r.metrics()["rms_sprung_acc"] for c, r in runs.items()}


@dataclass(frozen=True, eq=False)
class BestPoint:
    """The best point of the search, re-simulated: every number is simulate's.

    Attributes
    ----------
    gains : AdaptiveParameters
    unit : numpy.ndarray
        Its point of the box's unit cube.
    reading : str
        Its reading of Eq. 6.
    source : str
        ``"global"``, ``"local"`` or ``"defaults"`` (the stand-ins).
    runs : dict
        Table 3's four controlled runs, ``{cell: SimulationResult}``.
    cells : dict
        Their RMS sprung acceleration [m/s²] (None: diverged).
    objective : float
        The squared relative gap to Table 3 (``inf``: a cell diverged).
    constraints : dict
        Eq. 4's checks per cell.
    margins : dict
        :func:`delay_margins`.
    mismatch : dict
        :func:`delay_mismatch` per cell.
    simulations : int
        Runs made.
    """

    gains: AdaptiveParameters
    unit: np.ndarray
    reading: str
    source: str
    runs: dict
    cells: dict
    objective: float
    constraints: dict
    margins: dict
    mismatch: dict
    simulations: int

    def to_dict(self) -> dict:
        """The result's ``best``."""
        return {"parameters": asdict(self.gains), "table3": self.cells,
                # "gaps" (the key) and "gaps_percent": the same, in percent.
                "gaps": gaps_percent(self.cells), "gaps_percent": gaps_percent(self.cells),
                "objective": self.objective if math.isfinite(self.objective) else None,
                "source": self.source, "constraints": self.constraints,
                "delay_margin": self.margins, "delay_mismatch": self.mismatch}


def resimulate_best(best: Candidate, box: FitBox, stand_ins: AdaptiveParameters,
                    runs: RunSettings, say: Callable[[str], None]) -> BestPoint:
    """Run the best candidate again on Table 3's four controlled cells and examine it:
    Eq. 4's constraints, the delay margins, the delay-mismatch decomposition.

    Parameters
    ----------
    best : Candidate
        The winner of :func:`~workbench.paper.fit_search.pick_best`.
    box : FitBox
        Whose unit cube ``best.unit`` is in.
    stand_ins : AdaptiveParameters
        The stand-ins, the best point's parameters if it is theirs.
    runs : RunSettings
    say : callable
        Where a line of progress goes.

    Returns
    -------
    BestPoint
    """
    gains = box.parameters(best.unit, best.reading) if best.source != "defaults" \
        else stand_ins
    results = runs.table3_runs(gains)
    cells = _cells(results)
    say("the best point: delay-mismatch decomposition, Eq. 4, delay margins")
    return BestPoint(gains=gains, unit=best.unit, reading=best.reading, source=best.source,
                     runs=results, cells=cells, objective=objective(cells),
                     constraints={c: r.constraints() for c, r in results.items()},
                     margins=delay_margins(gains),
                     mismatch={c: delay_mismatch(r) for c, r in results.items()},
                     simulations=len(CELLS))


@dataclass(frozen=True, eq=False)
class FloorPoint:
    """The point of the lowest bump-with-compensation RMS found (the floor: an upper bound
    of the box's true floor), re-simulated.

    Attributes
    ----------
    value : float
        The floor [m/s²]: Table 3's bump with compensation at the point.
    unit : numpy.ndarray
    reading : str
        Its reading of Eq. 6.
    gains : AdaptiveParameters
    is_best : bool
        Whether it is the best point itself (then its runs are the best point's).
    cells : dict
        Table 3's four controlled cells there [m/s²] (None: diverged).
    constraints : dict
        Eq. 4's checks on the bump with compensation.
    mismatch : dict or None
        :func:`delay_mismatch` of the bump with compensation.
    margins : dict
        :func:`delay_margins`.
    simulations : int
        Runs made (0 if it is the best point).
    """

    value: float
    unit: np.ndarray
    reading: str
    gains: AdaptiveParameters
    is_best: bool
    cells: dict
    constraints: dict
    mismatch: dict | None
    margins: dict
    simulations: int

    def to_dict(self) -> dict:
        """The result's ``floor_point``."""
        return {"parameters": asdict(self.gains), "table3": self.cells,
                "gaps_percent": gaps_percent(self.cells), "constraints": self.constraints,
                "delay_margin": self.margins,
                "delay_mismatch": {"adaptive/bump": self.mismatch}}


def floor_point(candidates: list[Candidate], best: BestPoint, box: FitBox, runs: RunSettings,
                say: Callable[[str], None]) -> FloorPoint:
    """The floor: the lowest bump-with-compensation RMS among the floor's candidates and the
    best point, re-simulated (unless it is the best point).

    Parameters
    ----------
    candidates : list of Candidate
        :func:`~workbench.paper.fit_search.floor_candidates` (the first of equals wins).
    best : BestPoint
        Competes with its re-simulated bump cell.
    box : FitBox
    runs : RunSettings
    say : callable
        Where a line of progress goes.

    Returns
    -------
    FloorPoint
    """
    everyone = [*candidates, Candidate(best.cells["adaptive/bump"], best.unit, best.reading,
                                       "best")]
    chosen = min((c for c in everyone if c.value is not None), key=lambda c: c.value)
    is_best = chosen.source == "best"
    if is_best:
        gains, results = best.gains, best.runs
    else:
        gains = box.parameters(chosen.unit, chosen.reading)
        say("the floor point: its four cells")
        results = runs.table3_runs(gains)
    bump = results["adaptive/bump"]
    return FloorPoint(value=chosen.value, unit=chosen.unit, reading=chosen.reading,
                      gains=gains, is_best=is_best, cells=_cells(results),
                      constraints=bump.constraints(), mismatch=delay_mismatch(bump),
                      margins=delay_margins(gains),
                      simulations=0 if is_best else len(CELLS))
