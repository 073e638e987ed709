"""The sensitivity of the Table 2 fit to each parameter: over the box and through the best point.

* :func:`first_order_sensitivity`: first-order indices ``Var(E[y | x_i]) / Var(y)`` of the
  log objective and of the log bump-with-compensation RMS (Table 3's first controlled
  cell), from the global stage's samples (:func:`first_order_indices`; the reading of
  Eq. 6 as a discrete factor, :func:`factor_index`);
* :func:`one_at_a_time`: the objective along each coordinate of the unit cube through the
  best point, the others held, and the best point under the other reading of Eq. 6.

Examples
--------
>>> import numpy as np
>>> factor_index([np.zeros(10), np.ones(10)])
1.0
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from workbench.paper.fit_problem import CELLS, NAMES, FitBox, objective
from workbench.paper.fit_search import Evaluator, GlobalStage

__all__ = ["factor_index", "first_order_indices", "first_order_sensitivity", "one_at_a_time"]


def first_order_indices(x: np.ndarray, y: np.ndarray, bins: int) -> np.ndarray:
    """First-order sensitivity ``Var(E[y | x_i]) / Var(y)`` of each column of ``x``, from
    given samples: the conditional mean over ``bins`` equal-count bins of ``x_i`` (its
    bias is about bins/n; reported beside n).

    Parameters
    ----------
    x : numpy.ndarray
        Inputs, shape ``(n, d)``.
    y : numpy.ndarray
        Outputs, shape ``(n,)``.
    bins : int

    Returns
    -------
    numpy.ndarray
        One index per column (NaN for all if ``n < 2·bins`` or ``y`` is constant).
    """
    out = np.full(x.shape[1], np.nan)
    if y.size < 2 * bins or np.var(y) == 0:
        return out
    for i in range(x.shape[1]):
        order = np.argsort(x[:, i], kind="stable")
        groups = np.array_split(y[order], bins)
        means = np.array([g.mean() for g in groups])
        sizes = np.array([g.size for g in groups])
        out[i] = float(np.sum(sizes * (means - y.mean()) ** 2) / (y.size * np.var(y)))
    return out


def factor_index(groups: list[np.ndarray]) -> float | None:
    """``Var(E[y | factor])/Var(y)`` for a discrete factor (the reading of Eq. 6), from the
    outputs per level (None with fewer than two levels or a constant ``y``)."""
    y = np.concatenate(groups)
    if y.size < 2 or np.var(y) == 0 or len(groups) < 2:
        return None
    return float(sum(g.size * (g.mean() - y.mean()) ** 2 for g in groups if g.size)
                 / (y.size * np.var(y)))


def first_order_sensitivity(sampled: GlobalStage) -> dict:
    """First-order indices of the log objective and of the log floor cell over the box.

    Parameters
    ----------
    sampled : GlobalStage
        The global stage's samples: every reading of Eq. 6 pooled (its points where the
        value is finite and positive), the reading a factor of its own.

    Returns
    -------
    dict
        The result's ``sensitivity.first_order``: per ``"objective"`` and ``"floor"``,
        ``of``, ``indices`` (per coordinate of :data:`NAMES` and ``e2_theta``; None where
        undefined), ``samples`` and ``bins`` (``budget // 64``, within 2–16).
    """
    bins = max(2, min(16, len(sampled.unit) // 64))
    out = {}
    for label, per_reading in (("objective", sampled.objective),
                               ("floor", {e: t["adaptive/bump"]
                                          for e, t in sampled.cells.items()})):
        xs, ys, groups = [], [], []
        for e in sampled.cells:
            y = np.asarray(per_reading[e], dtype=float)
            ok = np.isfinite(y) & (y > 0)
            xs.append(sampled.unit[ok])
            ys.append(np.log10(y[ok]))
            groups.append(np.log10(y[ok]))
        x_all, y_all = np.concatenate(xs), np.concatenate(ys)
        s = first_order_indices(x_all, y_all, bins)
        entry = {n: (None if not math.isfinite(v) else float(v)) for n, v in zip(NAMES, s,
                                                                               strict=True)}
        entry["e2_theta"] = factor_index(groups)
        out[label] = {"of": f"log10 {label}", "indices": entry, "samples": int(y_all.size),
                      "bins": bins}
    return out


def one_at_a_time(unit: np.ndarray, reading: str, box: FitBox, evaluator: Evaluator,
                  points: int, say: Callable[[str], None]) -> dict:
    """The objective through the best point, one coordinate of the unit cube at a time.

    Parameters
    ----------
    unit : numpy.ndarray
        The best point in the unit cube.
    reading : str
        Its reading of Eq. 6; the other readings of the box are tried at the same point.
    box : FitBox
    evaluator : Evaluator
        Runs the points (a point already run is not run again).
    points : int
        Values per coordinate, evenly over [0, 1] (fewer than 2: nothing).
    say : callable
        Where a line of progress goes.

    Returns
    -------
    dict
        The result's ``sensitivity.one_at_a_time``: per coordinate its ``points`` (unit
        value, parameter value, objective, the cells that diverged), ``objective_min``,
        ``objective_max``, ``diverged`` and ``diverged_cells``; and ``e2_theta``, the
        objective under the other reading.
    """
    out: dict = {}
    if points < 2:
        return out
    say(f"one-at-a-time sensitivity through the best point: {points} values × "
        f"{len(NAMES)} parameters")
    grid = np.linspace(0.0, 1.0, points)
    for i, name in enumerate(NAMES):
        rows = []
        for value in grid:
            x = unit.copy()
            x[i] = value
            point = evaluator.cells(x, reading)
            j = objective(point)
            rows.append({"unit": float(value),
                         "value": float(box.values(x)[name]),
                         "objective": j if math.isfinite(j) else None,
                         "diverged_cells": [c for c in CELLS if point[c] is None]})
        finite_j = [r["objective"] for r in rows if r["objective"] is not None]
        out[name] = {
            "points": rows,
            "objective_min": min(finite_j) if finite_j else None,
            "objective_max": max(finite_j) if finite_j else None,
            "diverged": sum(r["objective"] is None for r in rows),
            "diverged_cells": sorted({c for r in rows for c in r["diverged_cells"]},
                                     key=CELLS.index)}
    for e in (e for e in box.e2_theta if e != reading):
        j = objective(evaluator.cells(unit, e))
        out["e2_theta"] = {"points": [{"value": e, "objective": j if math.isfinite(j) else None}]}
    return out
