"""What the Table 2 fit checks beside the gap: the paper's ordering and ratios, other delays.

* :func:`passive_cells`: Table 3's passive cells, the third term of the paper's ordering;
* :func:`ordering_and_ratios`: whether the paper's ordering of Table 3 (with compensation <
  without < passive, on both roads) and its ratios of compensation's gain (with/without)
  hold at once anywhere in the global stage's samples;
* :func:`delay_readings`: the best point and the stand-ins re-run at shorter delays (what a
  different reading of τ would give; not refitted).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict

import numpy as np

from workbench.controllers.adaptive import AdaptiveParameters
from workbench.paper.fit_problem import (
    CELLS,
    REACH_TOLERANCE,
    ROADS,
    FitBox,
    RunSettings,
    objective,
    paper_value,
)
from workbench.paper.fit_search import GlobalStage
from workbench.paper.published import TABLE3

__all__ = ["DELAYS", "delay_readings", "ordering_and_ratios", "passive_cells"]

#: The delays [s] of :func:`delay_readings`: the paper's τ = 10 ms and three shorter ones.
DELAYS = (0.01, 0.005, 0.002, 0.001)


def passive_cells(runs: RunSettings, say: Callable[[str], None]) -> dict[str, float | None]:
    """Table 3's passive cells: RMS sprung acceleration [m/s²] per road (None: diverged).

    Parameters
    ----------
    runs : RunSettings
    say : callable
        Where a line of progress goes.

    Returns
    -------
    dict
        ``{road: value}``, one run per road.
    """
    say("passive runs; the ordering and ratios in the samples")
    return {road: runs.rms("passive", road, None) for road in ROADS}


def _ratio(cells: dict, road: str) -> float | None:
    """Compensation's gain on ``road``: with/without (None if either diverged)."""
    a, n = cells[f"adaptive/{road}"], cells[f"adaptive-nocomp/{road}"]
    return None if None in (a, n) else a / n


def ordering_and_ratios(sampled: GlobalStage, box: FitBox, passive: dict,
                        best_cells: dict) -> dict:
    """The paper's ordering and its ratios of compensation's gain in the samples.

    A parameter set is a global point under one reading of Eq. 6 (the run without
    compensation, which holds no θ, is shared by the readings). The ordering holds where
    with compensation < without < passive on both roads; the ratios where both
    with/without ratios lie within :data:`REACH_TOLERANCE` of Table 3's.

    Parameters
    ----------
    sampled : GlobalStage
    box : FitBox
        The box the samples are points of.
    passive : dict
        :func:`passive_cells`.
    best_cells : dict
        The best point's four cells (its ratios are reported too).

    Returns
    -------
    dict
        The result's ``ordering_and_ratios``: the paper's and the passive values, the counts
        (parameter sets and global points: without divergence, the ordering holding, both
        ratios within tolerance with it), the sample closest to the paper's ratios, the
        ratios' range per reading, and the best point's ratios.
    """
    budget = len(sampled.unit)
    paper_ratio = {road: TABLE3[road]["adaptive"] / TABLE3[road]["adaptive-nocomp"]
                   for road in ROADS}
    ordering_count = ratio_count = finite_count = 0
    closest = None
    order_any = np.zeros(budget, dtype=bool)
    finite_any = np.zeros(budget, dtype=bool)
    for e, t in sampled.cells.items():
        ok = np.all([np.isfinite(t[c]) for c in CELLS], axis=0)
        finite_count += int(ok.sum())
        order_ok = ok.copy()
        ratio_gap2 = np.zeros(budget)
        within = ok.copy()
        for road in ROADS:
            a, n = t[f"adaptive/{road}"], t[f"adaptive-nocomp/{road}"]
            with np.errstate(invalid="ignore", divide="ignore"):
                order_ok &= (a < n) & (n < passive[road])
                rel = (a / n - paper_ratio[road]) / paper_ratio[road]
            ratio_gap2 += np.where(ok, rel ** 2, np.inf)
            within &= np.abs(np.where(ok, rel, np.inf)) <= REACH_TOLERANCE
        ordering_count += int(order_ok.sum())
        ratio_count += int((within & order_ok).sum())
        order_any |= order_ok
        finite_any |= ok
        if np.isfinite(ratio_gap2).any():
            i = int(np.argmin(ratio_gap2))
            if closest is None or ratio_gap2[i] < closest[0]:
                closest = (float(ratio_gap2[i]), i, e)
    ratios: dict = {"paper": paper_ratio, "passive": passive,
                    "counted": "parameter sets: a global point under one reading of Eq. 6 "
                               "(the run without compensation, which holds no θ, is shared "
                               "by the readings)",
                    "parameter_sets": budget * len(box.e2_theta),
                    "points_without_divergence": finite_count,
                    "ordering_holds": ordering_count, "both_ratios_within_tolerance":
                    ratio_count,
                    "global_points": budget,
                    "global_points_without_divergence": int(finite_any.sum()),
                    "global_points_ordering_holds": int(order_any.sum())}
    if closest is not None:
        _, i, e = closest
        t = sampled.cells[e]
        ratios["closest_to_paper_ratios"] = {
            "parameters": asdict(box.parameters(sampled.unit[i], e)),
            "ratio": {road: float(t[f"adaptive/{road}"][i] / t[f"adaptive-nocomp/{road}"][i])
                      for road in ROADS},
            "table3": {c: float(t[c][i]) for c in CELLS},
            "gaps_percent": {c: 100 * float((t[c][i] - paper_value(c)) / paper_value(c))
                             for c in CELLS}}
    for e, t in sampled.cells.items():
        for road in ROADS:
            with np.errstate(invalid="ignore", divide="ignore"):
                r = t[f"adaptive/{road}"] / t[f"adaptive-nocomp/{road}"]
            r = r[np.isfinite(r)]
            ratios.setdefault("ratio_range", {}).setdefault(e, {})[road] = (
                [float(r.min()), float(r.max())] if r.size else None)
    ratios["best"] = {road: _ratio(best_cells, road) for road in ROADS}
    return ratios


def delay_readings(best: AdaptiveParameters, stand_ins: AdaptiveParameters,
                   runs: RunSettings, say: Callable[[str], None]) -> list[dict]:
    """The best point and the stand-ins on Table 3's four controlled cells at each delay of
    :data:`DELAYS` (another reading of τ; not refitted).

    Parameters
    ----------
    best, stand_ins : AdaptiveParameters
    runs : RunSettings
    say : callable
        Where a line of progress goes.

    Returns
    -------
    list of dict
        The result's ``delay_readings``: per delay and parameters (``"best"``,
        ``"defaults"``) ``tau`` [s], ``table3`` (the cells, m/s²) and ``objective`` (None:
        a cell diverged).
    """
    say(f"the best point and the stand-ins at shorter delays: "
        f"{len(DELAYS) * 2 * len(CELLS)} runs")
    readings = []
    for tau in DELAYS:
        for label, gains in (("best", best), ("defaults", stand_ins)):
            row: dict = {"tau": tau, "parameters": label, "table3": {}}
            for c in CELLS:
                controller, road = c.split("/")
                row["table3"][c] = runs.rms(controller, road, gains, tau=tau)
            j = objective(row["table3"])
            row["objective"] = j if math.isfinite(j) else None
            readings.append(row)
    return readings
