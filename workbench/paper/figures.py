"""Figures: one simulation at a glance, and Fig. 4 of the paper (a-d).

Matplotlib picks its non-interactive Agg backend by itself on a machine without a
display, so figures render headless; the backend is left to the user otherwise.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from workbench.controllers.registry import CONTROLLERS
from workbench.explore.exports import CONTROLLER_COLOURS
from workbench.paper.published import PAPER_CONTROLLERS

__all__ = ["FIG4_PANELS", "controller_colour", "fig3", "fig4_panel", "fig5",
           "pade_study_plot", "plot_result", "response_phases", "roots_plot"]

#: Fig. 4 of the paper: panel -> (road, quantity, title).
FIG4_PANELS = {
    "a": ("bump", "sprung_acc", "a) Sprung-mass acceleration, bump road"),
    "b": ("iso-c", "sprung_acc", "b) Sprung-mass acceleration, C-level road"),
    "c": ("bump", "e1", "c) Tracking error, bump road"),
    "d": ("iso-c", "e1", "d) Tracking error, C-level road"),
}
#: Quantity -> (axis symbol, unit); the panel's title names it.
_UNITS = {"sprung_acc": ("z̈_s", "m/s²"), "e1": ("e1 = z_s − x1r", "m")}
_STYLE = {name: dict(color=colour, lw=1.2 if name == "adaptive" else 1.0)
          for name, colour in CONTROLLER_COLOURS.items()}
_LINESTYLES = {"sprung_acc": "-", "suspension_travel": "--", "tire_load": ":"}


def controller_colour(controller: str):
    """The colour every figure gives a built-in controller (``None``: not a built-in)."""
    return _STYLE.get(controller, {}).get("color")


def _style(controller: str) -> dict:
    """Line style of a controller by name (matplotlib's colour cycle for the others)."""
    return dict(_STYLE.get(controller, {"color": None, "lw": 1.0}))


def _label(controller: str) -> str:
    """Label of a built-in controller by name, else the name itself (a plug-in)."""
    return CONTROLLERS[controller].label if controller in CONTROLLERS else controller


def _zoom_window(t: np.ndarray, signal: np.ndarray, length: float) -> tuple[float, float]:
    """A window of ``length`` [s] centred on the largest |signal|, inside the run."""
    centre = float(t[int(np.argmax(np.abs(signal)))])
    start = min(max(centre - length / 2, float(t[0])), float(t[-1]) - length)
    return max(start, float(t[0])), max(start, float(t[0])) + length


def _clipped(window: tuple[float, float], t: np.ndarray) -> tuple[float, float]:
    """``window`` [s] inside the run ``t[0] … t[-1]`` (the whole run if they do not
    overlap): a 2 s run in a 0.5-3 s window would leave a third of the axes empty."""
    lo, hi = max(window[0], float(t[0])), min(window[1], float(t[-1]))
    return (lo, hi) if hi > lo else (float(t[0]), float(t[-1]))


def fig4_panel(results: dict, panel: str, window: tuple[float, float] | None = None,
               zoom: float | None = None):
    """One panel of Fig. 4 from ``{(road, controller): SimulationResult}``.

    Returns the matplotlib ``Figure``. ``window`` limits the time axis [s], clipped to
    the run (:func:`_clipped`). Each label
    carries the RMS of the plotted signal over the whole run (``t = 0, dt, …, T − dt``,
    as the metrics). The random road's panels (b, d) add a second row, a ``zoom`` [s]
    long window (default: a quarter of the run, at most 2 s) around the largest excursion
    of the first case drawn, shaded in the full trace: 20 s of overlapping traces alone
    show only their envelope.
    """
    from workbench.sim.metrics import rms

    road, quantity, title = FIG4_PANELS[panel]
    name, unit = _UNITS[quantity]
    drawn = [(c, results[(road, c)]) for c in PAPER_CONTROLLERS if (road, c) in results]
    zoomed = road != "bump" and bool(drawn)
    if zoomed:
        fig, (ax, detail) = plt.subplots(2, 1, figsize=(7.0, 5.6), layout="constrained",
                                         height_ratios=(1.0, 1.3))
    else:
        fig, ax = plt.subplots(figsize=(7.0, 3.6), layout="constrained")
    handles, labels = [], []
    for controller, result in drawn:
        signal = getattr(result, quantity)
        (line,) = ax.plot(result.t, signal, label=_label(controller), **_style(controller))
        handles.append(line)
        labels.append(f"{_label(controller)}: RMS {rms(signal):.4g} {unit}")
    if window and drawn:
        ax.set_xlim(*_clipped(window, drawn[0][1].t))
    ax.set(title=title, xlabel="Time [s]", ylabel=f"{name} [{unit}]")
    ax.grid(alpha=0.3)
    if zoomed:
        t, first = drawn[0][1].t, getattr(drawn[0][1], quantity)
        length = zoom or min(2.0, (t[-1] - t[0]) / 4)
        lo, hi = _zoom_window(t, first, length)
        handles.append(ax.axvspan(lo, hi, color="0.85", zorder=0))
        labels.append("window zoomed below")
        for controller, result in drawn:
            keep = (result.t >= lo) & (result.t <= hi)
            detail.plot(result.t[keep], getattr(result, quantity)[keep],
                        **{**_style(controller), "lw": 1.3})
        detail.set(xlim=(lo, hi), xlabel="Time [s]", ylabel=f"{name} [{unit}]",
                   title=f"{hi - lo:.3g} s around the largest excursion ({_label(drawn[0][0])})")
        detail.grid(alpha=0.3)
    # Below the axes: the legend never hides a trace.
    span = f"{drawn[0][1].t[0]:g}-{drawn[0][1].t[-1]:.3g} s" if drawn else ""
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=8,
               frameon=False, title=f"RMS over the whole run ({span})", title_fontsize=8)
    return fig


def plot_result(result, axes=None):
    """Sprung acceleration, tracking error, suspension travel and forces of one run."""
    if axes is None:
        fig, axes = plt.subplots(4, 1, figsize=(7.0, 8.0), sharex=True, layout="constrained")
    else:
        fig = axes[0].figure
    axes[0].plot(result.t, result.sprung_acc)
    axes[0].set_ylabel("z̈_s [m/s²]")
    tracking = result.tracking_error()
    if tracking is not None:
        axes[1].plot(result.t, tracking)
    axes[1].set_ylabel("z_s − x1r [m]")
    axes[2].plot(result.t, result.suspension_travel)
    limit = result.plant.travel_limit
    if limit is not None:
        for sign in (1, -1):
            axes[2].axhline(sign * limit(result.plant_params), color="0.6", ls="--", lw=0.8)
    axes[2].set_ylabel("z_s − z_u [m]")
    axes[3].plot(result.t, result.u, label="u(t)")
    axes[3].plot(result.t, result.u_applied, label="u(t − τ)", ls="--")
    axes[3].set_ylabel("Force [N]")
    axes[3].set_xlabel("Time [s]")
    axes[3].legend(fontsize=8)
    axes[0].set_title(f"{result.controller.label} on {result.road.name}")
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def response_phases(loops: dict, omega) -> dict:
    """Phase row of Fig. 3: ``{controller: {output: phase [deg]}}`` of the exact responses
    of :data:`~workbench.paper.frequency_study.FIG3_OUTPUTS`, unwrapped along ``omega``.

    ``loops`` are linearised loops by controller (e.g.
    :func:`~workbench.paper.frequency_study.paper_loops`, the ones ``fig3_data`` used).
    """
    from workbench.paper.frequency_study import FIG3_OUTPUTS
    out = {}
    for name, loop in loops.items():
        response = loop.response(omega)
        out[name] = {k: np.degrees(np.unwrap(np.angle(response[k]))) for k in FIG3_OUTPUTS}
    return out


def _band_edges(ax, label: bool) -> None:
    """The paper's band edges (Section 3.1) as dotted lines; named on the top row."""
    from workbench.paper.frequency_study import BANDS
    edges = [hi for _, hi in BANDS.values()][:-1]  # 20 and 80 rad/s
    for edge in edges:
        ax.axvline(edge, color="0.55", lw=0.8, ls=":")
        if label:
            ax.annotate(f"{edge:g} rad/s", (edge, 0.02), xycoords=("data", "axes fraction"),
                        xytext=(2, 0), textcoords="offset points", ha="left", va="bottom",
                        fontsize=7, color="0.35", rotation=90)
    if label:
        for band, (lo, hi) in BANDS.items():
            ax.annotate(band, (np.sqrt(lo * hi), 0.97), xycoords=("data", "axes fraction"),
                        ha="center", va="top", fontsize=7, color="0.35")


def fig3(data: dict, phases: dict | None = None):
    """Fig. 3 a-c: magnitude per metre of road displacement of the three cases (exact
    solid, Padé dashed) and, given ``phases`` (:func:`response_phases`) or
    ``data["phase"]``, the exact phase below; the paper's bands (low < 20 < medium < 80 <
    high rad/s) marked and named."""
    from matplotlib.lines import Line2D

    from workbench.paper.frequency_study import FIG3_OUTPUTS
    phases = phases if phases is not None else data.get("phase")
    rows = 2 if phases else 1
    fig, axes = plt.subplots(rows, 3, figsize=(13.0, 3.4 + 2.4 * (rows - 1)),
                             layout="constrained", sharex="col", squeeze=False,
                             height_ratios=(1.4, 1.0)[:rows])
    handles = []
    for column, (output, (unit, label)), letter in zip(range(3), FIG3_OUTPUTS.items(), "abc",
                                                       strict=True):
        ax = axes[0, column]
        for controller in data["exact"]:
            style = _style(controller)
            (line,) = ax.loglog(data["omega"], data["exact"][controller][output],
                                label=_label(controller), **style)
            ax.loglog(data["omega"], data["responses"][controller][output], ls="--",
                      color=line.get_color(), lw=0.8)
            if column == 0:
                handles.append(line)
            if phases:
                axes[1, column].semilogx(data["omega"], phases[controller][output], **style)
        ax.set(title=f"{letter}) {label}", ylabel=f"|H| [{unit}/m]")
        for row in range(rows):
            axes[row, column].grid(alpha=0.3, which="both")
            _band_edges(axes[row, column], label=row == 0)
        axes[-1, column].set_xlabel("ω [rad/s]")
        if phases:
            axes[1, column].set_ylabel("phase [deg] (exact)")
    handles += [Line2D([], [], color="k", lw=1.0, label="solid: exact delay"),
                Line2D([], [], color="k", lw=0.8, ls="--",
                       label=f"dashed: Padé order {data['pade_order']}"),
                Line2D([], [], color="0.55", lw=0.8, ls=":",
                       label="band edges 20, 80 rad/s (Section 3.1)")]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8,
               frameon=False)
    fig.suptitle("Fig. 3: responses per metre of road displacement, loops linearised at rest",
                 fontsize=10)
    return fig


def pade_study_plot(study: dict, default_order: int):
    """Worst relative magnitude error of Padé orders against the exact delay."""
    fig, ax = plt.subplots(figsize=(7.0, 3.4), layout="constrained")
    for controller, per_output in study["errors"].items():
        for output, errors in per_output.items():
            ax.semilogy(study["orders"], errors, marker="o", ms=3,
                        label=f"{controller}: {output}",
                        color=_style(controller)["color"],
                        ls=_LINESTYLES.get(output, "-."))
    ax.axhline(0.01, color="k", lw=0.8, ls="--")
    ax.axvline(default_order, color="0.6", lw=0.8)
    ax.set(xlabel="Padé order n", ylabel="max |(|H_n| − |H|)/|H||, 1-1000 rad/s",
           title=f"Padé accuracy (1 % line; default order {default_order})")
    ax.grid(alpha=0.3, which="both")
    fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", fontsize=7,
               frameon=False)
    return fig


def roots_plot(taus, rightmost: dict, margins: dict):
    """Largest real part of the closed-loop roots against τ, with the delay margins.

    ``rightmost`` maps each controller to its abscissae at ``taus``, ``margins`` to its
    :class:`~workbench.lti.margins.DelayMargin` (a dotted line at the margin).
    """
    fig, ax = plt.subplots(figsize=(7.0, 3.4), layout="constrained")
    for controller, values in rightmost.items():
        (line,) = ax.plot(taus, values, label=_label(controller), **_style(controller))
        margin = margins[controller].delay_margin
        if margin is not None and np.isfinite(margin):
            ax.axvline(margin, color=line.get_color(), ls=":", lw=0.8)
    from matplotlib.lines import Line2D
    ax.axhline(0, color="k", lw=0.8)
    ax.axvline(0.01, color="0.6", lw=0.8, ls="--", label="τ = 0.01 s (paper)")
    ax.set(xlabel="τ [s]", ylabel="max Re(root) [1/s]",
           title="Rightmost closed-loop root against the delay")
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], color="k", ls=":", lw=0.8))
    labels.append("dotted: exact delay margin (same colour)")
    # Below the axes: beside the title it would run into it, inside it would hide curves.
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=7,
               frameon=False)
    return fig


def fig5(data: dict, band: tuple[float, float] | None = None):
    """Fig. 5: one-sided PSD of z̈_s on the C road [(m/s²)²/Hz] against f [Hz], simulation
    (solid) and linear prediction ``|H(j2πf)|²·G_q(f)`` (dashed), over the road's band.

    ``band`` [Hz] (default ``data["band_hz"]``, else the default C road's
    ``[n_min·v, n_max·v]``): outside it the road has no content, so the simulated PSD there
    is the numerical floor, not the car. Below ``data["resolved_hz"]`` (3 Welch bins,
    :func:`~workbench.paper.frequency_study.fig5_data`) the simulated PSD is not drawn and
    the band is shaded: those bins are leakage, not the car either.
    """
    from matplotlib.lines import Line2D

    if band is None:
        band = data.get("band_hz")
    if band is None:
        from workbench.roads.profiles import IsoRoad
        road = IsoRoad("C")
        band = (road.n_min * road.speed, road.n_max * road.speed)
    fig, ax = plt.subplots(figsize=(7.0, 4.2), layout="constrained")
    f = np.asarray(data["omega"]) / (2 * np.pi)
    keep = (f >= band[0]) & (f <= band[1])
    resolved = data.get("resolved_hz")
    # The simulation only where Welch resolves it (3 bins from 0 Hz, fig5_data); the
    # linear prediction, exact at every bin, over the whole band.
    simulated = keep & (f >= resolved) if resolved else keep
    handles = []
    for controller in data["simulated"]:
        (line,) = ax.loglog(f[simulated], data["simulated"][controller][simulated],
                            label=_label(controller), **_style(controller))
        ax.loglog(f[keep], data["linear"][controller][keep], ls="--",
                  color=line.get_color(), lw=0.8)
        handles.append(line)
    handles += [Line2D([], [], color="k", lw=1.0, label="simulated (Welch)"),
                Line2D([], [], color="k", lw=0.8, ls="--", label="linear: |H|²·G_q")]
    if resolved and resolved > band[0]:
        handles.append(ax.axvspan(band[0], resolved, color="0.9", zorder=0,
                                  label=f"f < 3Δf = {resolved:.2g} Hz: not resolved "
                                        f"(Δf = {data['df_hz']:.2g} Hz)"))
    ax.set(xlabel="f [Hz]", ylabel="PSD of z̈_s [(m/s²)²/Hz]", xlim=band,
           title=f"Fig. 5: C road, {data['duration']:g} s ({data['backend']} backend), "
                 f"road band {band[0]:.2g}-{band[1]:.3g} Hz")
    ax.grid(alpha=0.3, which="both")
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=7,
               frameon=False)
    return fig
