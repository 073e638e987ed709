"""Table 3 of the paper recomputed: RMS sprung acceleration, three cases, two roads.

The workbench's values are simulated (:func:`workbench.sim.simulation.simulate`); the paper's
(:data:`workbench.paper.published.TABLE3`) appear only as the reference they are compared with.
Reductions against passive are computed as the paper states them,
``100·(passive − controlled)/passive``, and the paper's claimed ordering
(with compensation < without < passive) is checked per road and reported as a finding.
Each cell also carries the run's ISO 2631-1 ride-comfort metrics (:data:`COMFORT_KEYS`,
:mod:`workbench.sim.comfort`) and the standard's comfort band: the paper reports none.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field

from workbench.controllers.adaptive import AdaptiveParameters
from workbench.controllers.registry import CONTROLLERS
from workbench.core.json_output import dumps
from workbench.explore.scenarios import ROAD_LABELS, scenarios
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.paper.published import TABLE3, TABLE3_REDUCTIONS_PERCENT
from workbench.roads.catalog import BUMP_DURATION, DEFAULT_ISO_DURATION
from workbench.sim.metrics import COMFORT_KEYS, comfort
from workbench.sim.simulation import SimulationResult, simulate

__all__ = ["Table3", "Table3Cell", "compute_table3"]

@dataclass(frozen=True)
class Table3Cell:
    """One cell: a road and a controller, the paper's value and the workbench's."""

    road: str
    controller: str
    paper: float
    workbench: float | None
    comfort: dict | None = None  # COMFORT_KEYS and "comfort" (the band's label)

    @property
    def gap_percent(self) -> float | None:
        """``100·(workbench − paper)/paper``; None if the run diverged."""
        if self.workbench is None:
            return None
        return 100.0 * (self.workbench - self.paper) / self.paper


@dataclass
class Table3:
    """The recomputed table, the reductions, the ordering findings and the runs."""

    cells: list[Table3Cell]
    results: dict[tuple[str, str], SimulationResult] = field(repr=False)

    def cell(self, road: str, controller: str) -> Table3Cell:
        return next(c for c in self.cells if c.road == road and c.controller == controller)

    def reductions(self) -> list[dict]:
        """Reduction against passive [%] of each controller, paper and workbench."""
        rows = []
        for road in ROAD_LABELS:
            passive = self.cell(road, "passive").workbench
            for controller in ("adaptive", "adaptive-nocomp"):
                value = self.cell(road, controller).workbench
                ours = (None if not passive or value is None  # diverged, or no motion
                        else 100.0 * (passive - value) / passive)
                rows.append({"road": road, "controller": controller,
                             "paper_percent": TABLE3_REDUCTIONS_PERCENT[road][controller],
                             "workbench_percent": ours})
        return rows

    def orderings(self) -> dict[str, str]:
        """Per road, the verdict on the paper's ordering (with compensation < without <
        passive): ``holds``, ``fails`` or ``not-established`` (a run diverged)."""
        out = {}
        for road in ROAD_LABELS:
            a, b, p = (self.cell(road, c).workbench
                       for c in ("adaptive", "adaptive-nocomp", "passive"))
            out[road] = ("not-established" if None in (a, b, p)
                         else "holds" if a < b < p else "fails")
        return out

    def findings(self) -> list[str]:
        """The paper's ordering claim per road, checked on the workbench's values (the
        verdicts of :meth:`orderings`, in words)."""
        out = []
        verdicts = self.orderings()
        for road, label in ROAD_LABELS.items():
            a, b, p = (self.cell(road, c).workbench
                       for c in ("adaptive", "adaptive-nocomp", "passive"))
            if verdicts[road] == "not-established":
                out.append(f"{label}: a run diverged; the ordering cannot be checked.")
            elif verdicts[road] == "holds":
                out.append(f"{label}: the paper's ordering holds (with compensation "
                           f"{a:.4f} < without {b:.4f} < passive {p:.4f} m/s²).")
            else:
                broken = []
                if not a < b:
                    broken.append(f"with compensation ({a:.4f}) is not below without ({b:.4f})")
                if not b < p:
                    broken.append(f"without compensation ({b:.4f}) is not below passive "
                                  f"({p:.4f})")
                if not a < p:
                    broken.append(f"with compensation ({a:.4f}) is not below passive ({p:.4f})")
                out.append(f"{label}: the paper's ordering does NOT hold: "
                           + "; ".join(broken) + " m/s².")
        return out

    # --- output formats -------------------------------------------------------------------

    def to_dict(self) -> dict:
        return {
            "cells": [{"road": c.road, "controller": c.controller, "paper": c.paper,
                       "workbench": c.workbench, "gap_percent": c.gap_percent,
                       **(c.comfort or {})}
                      for c in self.cells],
            "reductions": self.reductions(),
            "findings": self.findings(),
            "orderings": self.orderings(),
            "scenarios": {road: {"road": res.road.to_dict(),
                                 "parameters": res.parameters()}
                          for (road, c), res in self.results.items() if c == "passive"},
        }

    def to_json(self) -> str:
        return dumps(self.to_dict(), indent=2)

    def to_csv(self) -> str:
        """One row per cell; headers ``name [unit]``
        (:data:`workbench.explore.exports.METRIC_UNITS`), numbers to 17 significant digits
        (they read back as the same doubles; the paper's as printed), empty: diverged."""
        from workbench.explore.exports import with_unit

        def number(value) -> str:
            return "" if value is None else repr(float(value))
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["road", "controller",
                         *(with_unit(k) for k in ("paper_rms_sprung_acc",
                                                  "workbench_rms_sprung_acc", "gap_percent",
                                                  *COMFORT_KEYS)), "comfort"])
        for c in self.cells:
            comfort = c.comfort or {}
            writer.writerow([c.road, c.controller, number(c.paper), number(c.workbench),
                             number(c.gap_percent),
                             *(number(comfort.get(k)) for k in COMFORT_KEYS),
                             comfort.get("comfort") or ""])
        return buffer.getvalue()

    def to_markdown(self) -> str:
        def num(value, fmt, missing="diverged"):
            return missing if value is None else format(value, fmt)

        lines = ["RMS sprung-mass acceleration [m/s²]: the paper's Table 3 (reference) "
                 "beside the workbench's.", "",
                 "| Controller | Road | Paper | Workbench | Gap |",
                 "|---|---|---:|---:|---:|"]
        for c in self.cells:
            lines.append(f"| {CONTROLLERS[c.controller].label} | {ROAD_LABELS[c.road]} | "
                         f"{c.paper:.4f} | {num(c.workbench, '.4f')} | "
                         f"{num(c.gap_percent, '+.1f')} % |")
        lines += ["", "Reduction against passive, 100·(passive − controlled)/passive:", "",
                  "| Controller | Road | Paper | Workbench |", "|---|---|---:|---:|"]
        for row in self.reductions():
            lines.append(f"| {CONTROLLERS[row['controller']].label} | "
                         f"{ROAD_LABELS[row['road']]} | {row['paper_percent']:.2f} % | "
                         f"{num(row['workbench_percent'], '.2f', 'n/a')} % |")
        lines += ["", "Ride comfort by ISO 2631-1 (Wk-weighted sprung-mass acceleration; the "
                  "paper reports none):", "",
                  "| Controller | Road | " + " | ".join(f"{h} [{u}]" for h, u in
                                                      COMFORT_KEYS.values())
                  + " | comfort (Annex C) |", "|---|---|" + "---:|" * len(COMFORT_KEYS)
                  + "---|"]
        for c in self.cells:
            comfort = c.comfort or {}
            lines.append(f"| {CONTROLLERS[c.controller].label} | {ROAD_LABELS[c.road]} | "
                         + " | ".join(num(comfort.get(k), ".4g", "n/a") for k in COMFORT_KEYS)
                         + f" | {comfort.get('comfort') or 'n/a'} |")
        lines += ["", "Findings:", ""] + [f"- {f}" for f in self.findings()]
        return "\n".join(lines) + "\n"


def compute_table3(plant_params: QuarterCarParameters | None = None,
                   controller_params: AdaptiveParameters | None = None,
                   backend: str = "python", iso_duration: float = DEFAULT_ISO_DURATION,
                   bump_duration: float = BUMP_DURATION, progress: bool = False) -> Table3:
    """Run the six simulations of Table 3 and compare them with the paper.

    Parameters
    ----------
    plant_params, controller_params
        Parameters (defaults: :mod:`workbench.core.params`).
    backend : str
        Simulation backend.
    iso_duration, bump_duration : float
        Durations [s] of the C-road and bump runs (Table 3: defaults).
    progress : bool
        Show a progress bar on stderr.
    """
    cases = scenarios(iso_duration, bump_duration)
    jobs = [(road, c) for road in cases for c in ("passive", "adaptive", "adaptive-nocomp")]
    iterator = jobs
    if progress:
        from tqdm import tqdm
        iterator = tqdm(jobs, desc="Table 3", unit="run", leave=False)
    results, cells = {}, []
    for road_name, controller in iterator:
        road, settings = cases[road_name]
        result = simulate(controller, road, plant_params, controller_params, settings,
                          backend=backend)
        results[(road_name, controller)] = result
        metrics = result.metrics()
        band = comfort(metrics, settings.duration)  # 6.3.3 needs T
        cells.append(Table3Cell(road_name, controller, TABLE3[road_name][controller],
                                metrics["rms_sprung_acc"],
                                {**{k: metrics[k] for k in COMFORT_KEYS},
                                 "comfort": None if band is None else band["label"]}))
    return Table3(cells, results)
