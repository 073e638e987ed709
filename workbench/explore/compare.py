"""Every controller on the paper's two roads: the comparison every reviewer asks for.

``workbench compare`` runs each controller (the built-ins by default: the paper's three
cases, skyhook, LQR and LQR with a state predictor; plug-ins by ``PATH.py:NAME``) on the
plant of the paper with the paper's delay, on the bump (5 s) and the ISO 8608 class C road
(the Table 3 scenarios, :func:`workbench.explore.scenarios.scenarios`), and reports per
controller and road the RMS and peak sprung acceleration, the RMS and largest suspension
travel, the RMS and largest dynamic tyre load, the constraints of Eq. 4, the ISO 2631-1
ride-comfort metrics and comfort band (:data:`workbench.sim.metrics.COMFORT_KEYS`), and
per controller the delay margin:

* **exact** for the laws the linearisation at rest supports
  (:func:`workbench.lti.margins.delay_margin`; the memory frozen, for the paper's laws
  θ̂ at θ̂0);
* **simulated** for the others (a law whose memory is a dynamic state, the predictor):
  the smallest delay, in whole control periods, at which the bump response no longer
  decays (:func:`simulated_delay_margin`), by bisection — an estimate, labelled as one.

Both are margins of a controller that knows the delay: the exact one varies τ as the
actuator delay *and* the compensation window of Eq. 6, the simulated one rebuilds the law
for each τ (the predictor predicts over it). Neither measures robustness to a delay the
controller was not designed for.

Nothing here branches on a controller's name: every controller is run and measured alike.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field

import numpy as np

from workbench.closed_loop import ClosedLoop
from workbench.controllers.registry import CONTROLLERS, get_controller
from workbench.core.json_output import dumps
from workbench.core.params import MAX_DELAY_STEPS, SimulationSettings
from workbench.explore.scenarios import ROAD_LABELS, scenarios
from workbench.roads.profiles import Bump
from workbench.sim.metrics import COMFORT_KEYS, comfort
from workbench.sim.simulation import simulate

__all__ = ["COMFORT_CHECK_KEYS", "METRICS", "UNIT_SCALE", "Comparison", "compare",
           "simulated_delay_margin"]

#: Columns of the table: metric key -> (header, unit).
METRICS = {"rms_sprung_acc": ("RMS z̈_s", "m/s²"), "peak_sprung_acc": ("peak |z̈_s|", "m/s²"),
           "rms_suspension_travel": ("RMS travel", "mm"),
           "max_suspension_travel": ("max travel", "mm"),
           "rms_dynamic_tire_load": ("RMS tyre load", "N"),
           "max_dynamic_tire_load_ratio": ("max tyre load / static", "1")}
#: What each row keeps of ISO 2631-1's test of the basic method (6.3.3,
#: :func:`workbench.sim.metrics.comfort`): where it is not sufficient the comfort band is
#: withheld.
COMFORT_CHECK_KEYS = ("basic_method_sufficient", "mtvv_ratio", "vdv_ratio")
#: Display unit → factor from the metric's SI value (metres shown in mm).
UNIT_SCALE = {"mm": 1e3}


def _grows(result, window: float) -> bool:
    """Whether a run's motion has not decayed: diverged, or the largest magnitude of the
    plant's bounded states (the positions) over the last ``window`` seconds at least that
    over the ``window`` before (and above rounding)."""
    if result.diverged:
        return True
    z = np.max([np.abs(result.series[str(s)]) for s in result.plant.bounded], axis=0)
    n = round(window / result.settings.dt)
    late, before = float(np.max(z[-n:])), float(np.max(z[-2 * n:-n]))
    return late > 1e-9 and late >= before


def simulated_delay_margin(loop: ClosedLoop, backend: str = "python", duration: float = 8.0,
                           window: float = 2.0, tolerance: float = 0.02,
                           max_tau: float = 1.0) -> dict:
    """The smallest delay at which the bump response of ``loop`` does not decay.

    The delay is varied in whole control periods (the loop's period; the controller is
    rebuilt for each delay: a predictor predicts over it). A run "fails" if it diverges
    or if its largest |z_s| over the last ``window`` seconds of ``duration`` is at least
    that of the ``window`` before. From the loop's own delay (which must not fail), the
    delay is doubled until a run fails (up to ``max_tau``), then bisected to a relative
    ``tolerance``. Returns ``delay_margin`` (the first failing delay found, [s]; ``None``
    if none up to ``max_tau``), ``stable_below`` (the largest passing delay),
    ``method``.
    """
    period = loop.settings.control_period
    start = max(loop.delay_steps, 1)
    cap = min(int(max_tau / period), MAX_DELAY_STEPS)

    def fails(d: int) -> bool:
        settings = SimulationSettings(dt=loop.settings.dt, control_period=period,
                                      tau=d * period, duration=duration)
        return _grows(simulate(loop.replace(settings=settings), Bump(), backend=backend),
                      window)

    method = (f"simulated: bump, {duration:g} s, growth of max|z_s| over the last "
              f"{window:g} s; delays in whole control periods, bisection to "
              f"{100 * tolerance:g} %")
    if fails(start):
        return {"delay_margin": start * period, "stable_below": None, "method": method}
    lo, hi = start, None
    while hi is None:
        trial = min(2 * lo, cap)
        if fails(trial):
            hi = trial
        elif trial >= cap:
            return {"delay_margin": None, "stable_below": trial * period, "method": method}
        else:
            lo = trial
    while hi - lo > max(1, tolerance * lo):
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if fails(mid) else (mid, hi)
    return {"delay_margin": hi * period, "stable_below": lo * period, "method": method}


def _margin(loop: ClosedLoop, backend: str, short: bool) -> dict:
    from workbench.lti.margins import margin_summary
    try:
        m = margin_summary(loop)
    except ValueError as exc:  # not linearisable: a simulated estimate
        out = simulated_delay_margin(loop, backend, duration=4.0 if short else 8.0,
                                     window=1.0 if short else 2.0,
                                     tolerance=0.1 if short else 0.02)
        reason = None if out["delay_margin"] is not None else \
            f"no failure up to {out['stable_below']:g} s"
        return {**out, "crossing_frequency": None, "reason": reason,
                "why_simulated": str(exc)}
    return {"delay_margin": m["delay_margin"], "crossing_frequency": m["crossing_frequency"],
            "reason": m.get("reason"), "method": "exact (linearised at rest)"}


@dataclass
class Comparison:
    """The result of :func:`compare`: rows by (controller, road) and margins by
    controller, with the labels, the plant and the settings used."""

    controllers: list[str]
    labels: dict[str, str]
    roads: list[str]
    rows: dict[tuple[str, str], dict] = field(default_factory=dict)
    margins: dict[str, dict] = field(default_factory=dict)
    plant: str = "quarter-car"
    backend: str = "python"
    tau: float = 0.01
    results: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        return {"plant": self.plant, "backend": self.backend, "tau": self.tau,
                "roads": self.roads,
                "controllers": [{"controller": c, "label": self.labels[c],
                                 "delay_margin": self.margins[c],
                                 "roads": {r: self.rows[(c, r)] for r in self.roads}}
                                for c in self.controllers]}

    def to_json(self) -> str:
        return dumps(self.to_dict(), indent=2)

    def to_csv(self) -> str:
        """One row per (controller, road): every metric, the constraints, the comfort band
        with ISO 2631-1's test of the basic method, and the controller's delay margin.

        Headers ``name [unit]`` in SI units (:data:`workbench.explore.exports.METRIC_UNITS`:
        metres in m, not the table's mm); numbers to 17 significant digits (they read back
        as the same doubles); empty: none."""
        from workbench.explore.exports import with_unit
        keys = list(dict.fromkeys(k for row in self.rows.values() for k in row["metrics"]))
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["controller", "road", *(with_unit(k) for k in keys), "tire_load_ok",
                         "suspension_travel_ok", "comfort",
                         *(with_unit(k) for k in COMFORT_CHECK_KEYS), "diverged",
                         with_unit("delay_margin"), "delay_margin_method"])

        def cell(value):
            if isinstance(value, bool):
                return str(value)
            return "" if value is None else repr(float(value))
        for c in self.controllers:
            margin = self.margins.get(c, {})
            for r in self.roads:
                row = self.rows[(c, r)]
                check = row.get("comfort_check") or {}
                writer.writerow([c, r, *(cell(row["metrics"].get(k)) for k in keys),
                                 row["constraints"]["tire_load"],
                                 row["constraints"]["suspension_travel"],
                                 row.get("comfort") or "",
                                 *(cell(check.get(k)) for k in COMFORT_CHECK_KEYS),
                                 row["diverged"], cell(margin.get("delay_margin")),
                                 margin.get("method", "")])
        return buffer.getvalue()

    def to_markdown(self) -> str:
        def num(value, unit):
            return "diverged" if value is None else f"{value * UNIT_SCALE.get(unit, 1):.4g}"
        head = ["Controller", "Road", *(f"{h} [{u}]" for h, u in METRICS.values()),
                "Eq. 4 tyre / travel"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for c in self.controllers:
            for r in self.roads:
                row = self.rows[(c, r)]
                checks = " / ".join("ok" if row["constraints"][k] else "VIOLATED"
                                    for k in ("tire_load", "suspension_travel"))
                cells = [self.labels[c], ROAD_LABELS.get(r, r),
                         *(num(row["metrics"][k], u) for k, (_, u) in METRICS.items()),
                         checks]
                lines.append("| " + " | ".join(cells) + " |")
        lines += ["", "Ride comfort by ISO 2631-1 (Wk-weighted sprung-mass acceleration):", "",
                  "| Controller | Road | " + " | ".join(f"{h} [{u}]" for h, u in
                                                      COMFORT_KEYS.values())
                  + " | comfort (Annex C) |", "|" + "---|" * (len(COMFORT_KEYS) + 3)]
        for c in self.controllers:
            for r in self.roads:
                row = self.rows[(c, r)]
                cells = [self.labels[c], ROAD_LABELS.get(r, r),
                         *(num(row["metrics"].get(k), u) if row["metrics"].get(k) is not None
                           else "n/a" for k, (_, u) in COMFORT_KEYS.items()),
                         row.get("comfort") or "n/a"]
                lines.append("| " + " | ".join(cells) + " |")
        lines += ["", f"Delay margins (τ = {self.tau:g} s in the runs above):", "",
                  "| Controller | delay margin [s] | method |", "|---|---|---|"]
        for c in self.controllers:
            m = self.margins[c]
            value = ("none" + (f" ({m['reason']})" if m.get("reason") else "")
                     if m["delay_margin"] is None else f"{m['delay_margin']:.4g}")
            lines.append(f"| {self.labels[c]} | {value} | {m['method']} |")
        lines += ["", "(Margins of a controller that knows the delay: the law is designed for "
                  "each τ — the compensation window of Eq. 6, the predictor's horizon.)"]
        return "\n".join(lines) + "\n"

    def findings(self) -> list[str]:
        """One sentence per road ranking the controllers by RMS sprung acceleration, and
        one per controller run beyond its delay margin."""
        out = []
        for r in self.roads:
            acc = {c: self.rows[(c, r)]["metrics"]["rms_sprung_acc"] for c in self.controllers}
            ranked = sorted((v, c) for c, v in acc.items() if v is not None)
            if ranked:
                out.append(f"{ROAD_LABELS.get(r, r)}: lowest RMS sprung acceleration "
                           f"{ranked[0][0]:.4g} m/s² ({self.labels[ranked[0][1]]}); "
                           + ", ".join(f"{self.labels[c]} {v:.4g}" for v, c in ranked[1:]))
        for c in self.controllers:
            bound = self.margins[c]["delay_margin"]
            if bound is not None and self.tau >= bound:
                out.append(f"{self.labels[c]}: tau = {self.tau:g} s is beyond its delay "
                           f"margin {bound:.4g} s")
        return out

    def figure(self):
        """RMS sprung acceleration, RMS travel and largest tyre load per controller and
        road, and the delay margins (hatched: simulated estimates)."""
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(2, 2, figsize=(10.0, 6.4), layout="constrained")
        x = np.arange(len(self.controllers))
        width = 0.8 / len(self.roads)
        panels = (("rms_sprung_acc", "RMS sprung acceleration [m/s²]"),
                  ("rms_suspension_travel", "RMS suspension travel [mm]"),
                  ("max_dynamic_tire_load_ratio", "max dynamic tyre load / static load"))
        for ax, (key, title) in zip(axes.flat, panels, strict=False):
            unit = METRICS[key][1]
            for i, r in enumerate(self.roads):
                values = [self.rows[(c, r)]["metrics"][key] for c in self.controllers]
                heights = [np.nan if v is None else v * UNIT_SCALE.get(unit, 1) for v in values]
                ax.bar(x + (i - (len(self.roads) - 1) / 2) * width, heights, width,
                       label=ROAD_LABELS.get(r, r))
            ax.set_title(title, fontsize=10)
            ax.set_xticks(x, [self.labels[c] for c in self.controllers], rotation=30,
                          ha="right", fontsize=8)
        axes[1, 0].axhline(1.0, color="tab:red", ls="--", lw=0.8, label="Eq. 4a limit")
        # One legend for the roads and the limit, outside the bars.
        handles, labels = axes[1, 0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside upper center", ncols=len(labels),
                   fontsize=8)
        ax = axes[1, 1]
        heights = []
        for i, c in enumerate(self.controllers):
            m = self.margins[c]
            value, below = m["delay_margin"], m.get("stable_below")
            simulated = m["method"].startswith("simulated")
            shown = value if value is not None else below  # none found: the largest tried
            if shown is None:
                # Inside the controller's own slot (the x limits below keep it off the
                # y axis): why there is no bar.
                ax.annotate(f"none: {m.get('reason') or 'no margin'}", (i, 0.5),
                            xycoords=("data", "axes fraction"), ha="center", va="center",
                            fontsize=7, rotation=90, color="0.3", wrap=True)
                continue
            heights.append(shown)
            ax.bar(i, shown, 0.6, color="tab:gray", hatch="//" if simulated else None,
                   edgecolor="black", lw=0.5)
            if value is None:  # on the bar, below its top: never cut by the top spine
                ax.annotate(f"> {below:g} s", (i, shown), xytext=(0, -3),
                            textcoords="offset points", ha="center", va="top", fontsize=7,
                            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none",
                                  "alpha": 0.85})
        ax.set_xlim(-0.5, len(self.controllers) - 0.5)
        ax.set_yscale("log")
        if heights:  # headroom above the tallest bar and below the τ line
            ax.set_ylim(min(min(heights), self.tau) / 2, max(heights) * 2.5)
        ax.axhline(self.tau, color="tab:red", ls="--", lw=0.8, label=f"τ = {self.tau:g} s")
        ax.set_title("delay margin [s] (hatched: simulated)", fontsize=10)
        ax.set_xticks(x, [self.labels[c] for c in self.controllers], rotation=30, ha="right",
                      fontsize=8)
        ax.legend(fontsize=8)
        return fig


def default_backend() -> str:
    """``"c"`` if a C compiler is installed, else ``"python"``."""
    from workbench.codegen.compiler import CompilerNotFoundError, find_compiler
    try:
        find_compiler()
    except CompilerNotFoundError:
        return "python"
    return "c"


def compare(controllers=None, plant: str = "quarter-car", plant_params=None,
            backend: str | None = None, short: bool = False,
            progress: bool = False) -> Comparison:
    """Run every controller on the bump and the C road and measure it (module docstring).

    Parameters
    ----------
    controllers : list of str, optional
        Names or ``PATH.py:NAME`` plug-ins (default: every built-in controller), each with
        its default parameters.
    plant : str
        The plant (default the paper's quarter car).
    plant_params : Parameters, optional
        Its numbers (default: its defaults).
    backend : str, optional
        Simulation backend (default :func:`default_backend`).
    short : bool
        2 s roads and a coarse simulated margin (for tests; not the study's numbers).
    progress : bool
        A progress bar on stderr.
    """
    names = list(controllers) if controllers else list(CONTROLLERS)
    backend = backend or default_backend()
    cases = scenarios(**({"iso_duration": 2.0, "bump_duration": 2.0}
                                    if short else {}))
    comparison = Comparison(controllers=names,
                            labels={n: get_controller(n).label for n in names},
                            roads=list(cases), plant=plant, backend=backend)
    work = [(n, r) for n in names for r in cases]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(work) + len(names), desc="compare", unit="run")
    try:
        for name, road in work:
            road_obj, settings = cases[road]
            loop = ClosedLoop.build(name, plant, plant_params, settings=settings)
            comparison.tau = settings.tau
            result = simulate(loop, road_obj, backend=backend)
            comparison.results[(name, road)] = result
            metrics = result.metrics()
            band = comfort(metrics, settings.duration)
            comparison.rows[(name, road)] = {
                "metrics": {k: metrics[k] for k in (*METRICS, *COMFORT_KEYS)},
                "comfort": None if band is None else band["label"],
                "comfort_check": None if band is None else
                {k: band[k] for k in COMFORT_CHECK_KEYS},
                "constraints": result.constraints(), "diverged": result.diverged,
                "diverged_at": result.diverged_at, "parameters": loop.parameters()}
            if bar:
                bar.set_postfix_str(f"{name} on {road}")
                bar.update()
        for name in names:
            loop = ClosedLoop.build(name, plant, plant_params)
            comparison.margins[name] = _margin(loop, backend, short)
            if bar:
                bar.set_postfix_str(f"{name}: delay margin")
                bar.update()
    finally:
        if bar:
            bar.close()
    for m in comparison.margins.values():  # JSON-safe: finite floats or None
        for k, v in m.items():
            if isinstance(v, float) and not math.isfinite(v):
                m[k] = None
    return comparison
