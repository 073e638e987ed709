"""The Table 2 fit's answer and findings, generated from its numbers.

Every sentence is a search result: "not found in N parameter sets", never "not reachable";
the floor found is an upper bound of the box's true floor. :func:`answer` says whether a
point reproduces Table 3's controlled cells (and, if not, how the cells trade against each
other); :func:`findings` lists what else the numbers show, in a fixed order: the floor, the
paper's ordering and ratios, the delay mismatch, the delay margins, Eq. 4, the box's bounds,
the readings of Eq. 6, other delays, the sensitivities.

Examples
--------
>>> format_number(None), format_number(0.12345), format_gap(-0.456)
('diverged', '0.1235', '-46 %')
"""

from __future__ import annotations

import math
from dataclasses import asdict

from workbench.paper.fit_points import BestPoint, FloorPoint
from workbench.paper.fit_problem import (
    CELLS,
    NAMES,
    REACH_TOLERANCE,
    ROADS,
    FitBox,
    paper_value,
    relative_gaps,
    reproduces_table3,
)
from workbench.paper.fit_search import StandIns

__all__ = ["answer", "findings", "format_gap", "format_number", "ordering_breaks"]

#: How the text names Table 3's roads.
ROAD_NAMES = {"bump": "bump", "iso-c": "C road"}


def format_number(value, fmt: str = ".4f") -> str:
    """``value`` formatted, or "diverged" for None."""
    return "diverged" if value is None else format(value, fmt)


def format_gap(gap) -> str:
    """A relative gap (a fraction) as ``+35 %``, or "diverged"."""
    return "diverged" if gap is None else f"{100 * gap:+.0f} %"


def _tolerance() -> str:
    return f"{100 * REACH_TOLERANCE:g} %"


def ordering_breaks(cells: dict, passive: dict) -> list[str]:
    """The roads on which ``cells`` break Table 3's ordering with compensation < without <
    passive, each as a phrase with the three values (a road with a diverged cell is not
    counted)."""
    broken = []
    for road in ROADS:
        a, n = cells[f"adaptive/{road}"], cells[f"adaptive-nocomp/{road}"]
        if a is not None and n is not None and not a < n < passive[road]:
            broken.append(f"on the {ROAD_NAMES[road]} with compensation {a:.3g}, without "
                          f"{n:.3g}, passive {passive[road]:.3g} m/s²")
    return broken


def answer(best: BestPoint, stand_ins: StandIns, floor: FloorPoint, passive: dict,
           evaluations: int) -> str:
    """Whether a point found reproduces Table 3's four controlled cells within
    :data:`~workbench.paper.fit_problem.REACH_TOLERANCE` (the result's ``answer``).

    Parameters
    ----------
    best : BestPoint
    stand_ins : StandIns
        Their objective is quoted beside the best point's.
    floor : FloorPoint
        If nothing reproduces Table 3: whether the bump with compensation alone does, and
        what the other cells do there.
    passive : dict
        Table 3's passive cells per road (the ordering's third term).
    evaluations : int
        Parameter sets of the search.

    Returns
    -------
    str
    """
    gaps = relative_gaps(best.cells)
    worst = max(CELLS, key=lambda c: abs(gaps[c]) if gaps[c] is not None else math.inf)
    if reproduces_table3(best.cells):
        return (f"Reachable: a point found in {evaluations} parameter sets reproduces all four "
                f"controlled cells of Table 3 within {_tolerance()} (largest gap "
                f"{100 * gaps[worst]:+.1f} % on {worst}).")
    paper_floor = paper_value("adaptive/bump")
    text = (f"Not found in {evaluations} parameter sets: no point within {_tolerance()} of all "
            f"four controlled cells of Table 3 turned up (a search result, not a proof); the "
            f"best misses by up to {100 * gaps[worst]:+.1f} % ({worst}; squared "
            f"relative gap {best.objective:.3g} against {stand_ins.objective:.3g} at the "
            f"stand-ins).")
    floor_gaps = relative_gaps(floor.cells)
    others = {c: g for c, g in floor_gaps.items() if c != "adaptive/bump"}
    far = max(others, key=lambda c: math.inf if others[c] is None else abs(others[c]))
    far_text = ("diverges" if others[far] is None
                else f"misses by {100 * others[far]:+.0f} %")
    if floor.value <= paper_floor:
        text += (f" The four cells trade against each other: the bump with "
                 f"compensation alone is reachable (a point gives {floor.value:.4g} "
                 f"m/s², below the paper's {paper_floor}), but there {far} {far_text}")
    else:
        text += (f" Even the bump with compensation alone was not brought down to the "
                 f"paper's {paper_floor}: the lowest found is {floor.value:.4g} m/s² "
                 f"(an upper bound of the box's floor; at that point {far} "
                 f"{far_text})")
    broken = ordering_breaks(best.cells, passive)
    return text + ("; the best point gives up the paper's ordering (" + "; ".join(broken)
                   + ")." if broken else ".")


def _floor_finding(floor: FloorPoint, evaluations: int) -> str:
    paper_floor = paper_value("adaptive/bump")
    gaps = relative_gaps(floor.cells)
    return (
        f"Floor: the lowest bump-with-compensation RMS found in {evaluations} parameter sets "
        f"is {floor.value:.4g} m/s² (e2_theta = {floor.reading}; an upper bound of the box's "
        f"true floor); the paper's {paper_floor} is "
        f"{100 * abs(paper_floor - floor.value) / floor.value:.1f} % "
        + ("below it: not found in this search (a larger budget may lower the floor)."
           if paper_floor < floor.value else "above it: that cell alone is reachable.")
        + " At the floor point the four cells are " + ", ".join(
            f"{c} diverged" if floor.cells[c] is None
            else f"{c} {floor.cells[c]:.4g} ({format_gap(gaps[c])})" for c in CELLS) + "."
        + (" The floor point violates Eq. 4: " + ", ".join(k for k, v in
           floor.constraints.items() if not v) + "." if not all(floor.constraints.values())
           else ""))


def _ordering_finding(ratios: dict, readings: int) -> str:
    r, paper = ratios, ratios["paper"]
    count = r["both_ratios_within_tolerance"]
    return (
        f"Ordering (with < without < passive on both roads) holds at {r['ordering_holds']} of "
        f"{r['points_without_divergence']} sampled parameter sets without divergence "
        f"({r['global_points']} global points × {readings} readings of Eq. 6, the run without "
        f"compensation shared by the readings; {r['global_points_ordering_holds']} of "
        f"{r['global_points_without_divergence']} global points under at least one reading); "
        f"both of the paper's ratios of compensation's gain ({paper['bump']:.3f} bump, "
        f"{paper['iso-c']:.3f} C road) within {_tolerance()} together with the ordering at "
        f"{count} parameter set{'' if count == 1 else 's'}.")


def _mismatch_finding(best: BestPoint, floor: FloorPoint) -> str | None:
    pieces = []
    for label, c, m in (("the best point", "adaptive/bump", best.mismatch["adaptive/bump"]),
                        ("the best point", "adaptive/iso-c", best.mismatch["adaptive/iso-c"]),
                        ("the floor point", "adaptive/bump", floor.mismatch)):
        # The floor point is left out where it has the best point's parameters.
        if m is None or (label == "the floor point"
                         and asdict(floor.gains) == asdict(best.gains)):
            continue
        offset = ("the rest of z̈_s offsets part of it"
                  if m["rms_sprung_acc"] < m["rms_delay_residual"]
                  else "the rest of z̈_s adds to it")
        pieces.append(f"at {label}, {c}: residual {m['rms_delay_residual']:.3g}, total "
                      f"{m['rms_sprung_acc']:.3g} (paper {paper_value(c)}), rest "
                      f"{m['rms_rest']:.3g}, correlation "
                      f"{format_number(m['correlation'], '+.2f')}: {offset}")
    if not pieces:
        return None
    return ("Delay mismatch: the plant receives u(t − τ), so the delayed cancellation leaves "
            "θ[f(t) − f(t − τ)] in z̈_s (RMS in m/s²) — " + "; ".join(pieces)
            + ". total² = residual² + rest² + 2ρ·residual·rest: a residual above the paper's "
            "value does not by itself put that value out of reach.")


def _margin_findings(margins: dict) -> list[str]:
    out = []
    bad = [c for c, m in margins.items() if m["exceeds_tau"] is False]
    if bad:
        out.append("At the best point the loop linearised at rest has a delay margin "
                   "below τ = 10 ms for " + ", ".join(
                       f"{c} ({margins[c]['delay_margin']:.3g} s)" for c in bad) + ".")
    unknown = [c for c, m in margins.items() if m.get("computed") is False]
    if unknown:
        out.append("At the best point the delay margin could not be computed for "
                   + "; ".join(f"{c} ({margins[c]['reason']})" for c in unknown) + ".")
    return out


def _constraint_finding(best: BestPoint) -> str | None:
    violated = [f"{c}: {k}" for c, checks in best.constraints.items()
                for k, v in checks.items() if not v]
    if not violated:
        return None
    return "At the best point Eq. 4 is violated (" + "; ".join(violated) + ")."


def _edge_finding(best: BestPoint, box: FitBox) -> str | None:
    edge = [n for n, v in zip(NAMES, best.unit, strict=True) if min(v, 1 - v) < 1e-3]
    if not edge or best.source == "defaults":
        return None
    return ("The best point lies on the box's bound in " + ", ".join(
        f"{n} = {float(box.values(best.unit)[n]):.4g}" for n in edge)
        + ": the box, not the objective, stops it there.")


def _ratio_text(row: dict) -> str:
    t = row["table3"]
    return ", ".join(
        f"{ROAD_NAMES[road]} {format_number(t[f'adaptive/{road}'], '.3g')}/"
        f"{format_number(t[f'adaptive-nocomp/{road}'], '.3g')}" for road in ROADS)


def _delay_findings(delay_readings: list[dict], best_objective: float,
                    paper_ratio: dict) -> list[str]:
    out = []
    for label, name in (("best", "The best point"), ("defaults", "The stand-ins")):
        rows = [r for r in delay_readings if r["parameters"] == label]
        out.append(f"{name} at other delays (another reading of τ; not refitted): "
                   "squared relative gap " + ", ".join(
                       f"{format_number(r['objective'], '.3g')} at τ = {1000 * r['tau']:g} ms "
                       f"(with/without: {_ratio_text(r)})" for r in rows) + ".")
    shorter = [r for r in delay_readings if r["tau"] != 0.01 and r["objective"] is not None]
    if shorter and math.isfinite(best_objective):
        top = min(shorter, key=lambda r: r["objective"])
        if top["objective"] < best_objective:
            t = top["table3"]
            who = ("unrefitted stand-ins" if top["parameters"] == "defaults"
                   else "best point, not refitted,")
            gain = {road: (None if None in (t[f"adaptive/{road}"], t[f"adaptive-nocomp/{road}"])
                           else t[f"adaptive/{road}"] / t[f"adaptive-nocomp/{road}"])
                    for road in ROADS}
            out.append(
                f"At τ = {1000 * top['tau']:g} ms the {who} score {top['objective']:.3g}, "
                f"{best_objective / top['objective']:.1f}× better than the fit at τ = 10 ms "
                f"({best_objective:.3g}); their ratios of compensation's gain are "
                + ", ".join(f"{format_number(gain[road], '.2f')} on the {ROAD_NAMES[road]} "
                            f"(paper {paper_ratio[road]:.3f})" for road in ROADS) + ".")
    return out


def _sensitivity_findings(sensitivity: dict) -> list[str]:
    out = []
    first = sensitivity["first_order"]["objective"]["indices"]
    ranked = sorted(((v, k) for k, v in first.items() if v is not None), reverse=True)
    if ranked:
        out.append("First-order sensitivity of log10(objective) over the box: "
                   + ", ".join(f"{k} {v:.2f}" for v, k in ranked) + ".")
    oat = sensitivity["one_at_a_time"]
    diverging = []
    for name in NAMES:
        groups: dict[tuple, list] = {}  # the cells that diverge → the values where they do
        for r in oat.get(name, {}).get("points", []):
            if r.get("diverged_cells"):
                groups.setdefault(tuple(r["diverged_cells"]), []).append(r["value"])
        for cells_out, values in groups.items():
            which = ("all four cells" if len(cells_out) == len(CELLS)
                     else ", ".join(cells_out) + " (not the other cells)")
            diverging.append(f"{name} = " + ", ".join(f"{v:.3g}" for v in values)
                             + f": {which}")
    if diverging:
        out.append("One at a time through the best point, runs diverge at "
                   + "; ".join(diverging) + ".")
    return out


def findings(best: BestPoint, floor: FloorPoint, box: FitBox, passive: dict, ratios: dict,
             sensitivity: dict, delay_readings: list[dict], per_reading: dict,
             evaluations: int) -> list[str]:
    """What the numbers show beside the answer (the result's ``findings``).

    Parameters
    ----------
    best : BestPoint
    floor : FloorPoint
    box : FitBox
        Whose bounds the best point may lie on.
    passive : dict
        Table 3's passive cells per road.
    ratios : dict
        :func:`~workbench.paper.fit_diagnostics.ordering_and_ratios`.
    sensitivity : dict
        The result's ``sensitivity`` (``first_order``, ``one_at_a_time``).
    delay_readings : list of dict
        :func:`~workbench.paper.fit_diagnostics.delay_readings`.
    per_reading : dict
        The best objective per reading of Eq. 6.
    evaluations : int
        Parameter sets of the search.

    Returns
    -------
    list of str
        The floor, the ordering and ratios in the samples, where the best point breaks the
        ordering, the delay mismatch, the delay margins, Eq. 4, the box's bounds, the
        readings of Eq. 6, other delays and the sensitivities (each where it has something
        to say).
    """
    out = [_floor_finding(floor, evaluations), _ordering_finding(ratios, len(box.e2_theta))]
    broken = ordering_breaks(best.cells, passive)
    if broken:
        out.append("The best point breaks the paper's ordering with < without < "
                   "passive: " + "; ".join(broken) + ".")
    out += [f for f in (_mismatch_finding(best, floor),) if f is not None]
    out += _margin_findings(best.margins)
    out += [f for f in (_constraint_finding(best), _edge_finding(best, box)) if f is not None]
    if len(per_reading) > 1:
        out.append("Best squared relative gap per reading of Eq. 6: " + ", ".join(
            f"e2_theta = {e}: {j:.4g}" for e, j in per_reading.items()) + ".")
    out += _delay_findings(delay_readings, best.objective, ratios["paper"])
    out += _sensitivity_findings(sensitivity)
    return out
