"""Figures: one simulation at a glance, and Fig. 4 of the paper (a-d).

Matplotlib picks its non-interactive Agg backend by itself on a machine without a
display, so figures render headless; the backend is left to the user otherwise.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from workbench.controllers.registry import CONTROLLERS
from workbench.study.paper import PAPER_CONTROLLERS

__all__ = ["FIG4_PANELS", "fig3", "fig4_panel", "fig5", "pade_study_plot", "plot_result",
           "roots_plot"]

#: Fig. 4 of the paper: panel -> (road, quantity, title).
FIG4_PANELS = {
    "a": ("bump", "sprung_acc", "a) Sprung-mass acceleration, bump road"),
    "b": ("iso-c", "sprung_acc", "b) Sprung-mass acceleration, C-level road"),
    "c": ("bump", "e1", "c) Tracking error, bump road"),
    "d": ("iso-c", "e1", "d) Tracking error, C-level road"),
}
_UNITS = {"sprung_acc": ("Sprung-mass acceleration", "m/s²"),
          "e1": ("Tracking error e1 = z_s − x1r", "m")}
_STYLE = {"passive": dict(color="0.45", lw=1.0),
          "adaptive-nocomp": dict(color="tab:orange", lw=1.0),
          "adaptive": dict(color="tab:blue", lw=1.2),
          "skyhook": dict(color="tab:green", lw=1.0),
          "lqr": dict(color="tab:red", lw=1.0),
          "lqr-predictor": dict(color="tab:purple", lw=1.0)}
_LINESTYLES = {"sprung_acc": "-", "suspension_travel": "--", "tire_load": ":"}


def _style(controller: str) -> dict:
    """Line style of a controller by name (matplotlib's colour cycle for the others)."""
    return dict(_STYLE.get(controller, {"color": None, "lw": 1.0}))


def _label(controller: str) -> str:
    """Label of a built-in controller by name, else the name itself (a plug-in)."""
    return CONTROLLERS[controller].label if controller in CONTROLLERS else controller


def fig4_panel(results: dict, panel: str, window: tuple[float, float] | None = None):
    """One panel of Fig. 4 from ``{(road, controller): SimulationResult}``.

    Returns the matplotlib ``Figure``. ``window`` limits the time axis [s].
    """
    road, quantity, title = FIG4_PANELS[panel]
    name, unit = _UNITS[quantity]
    fig, ax = plt.subplots(figsize=(7.0, 3.2), layout="constrained")
    for controller in PAPER_CONTROLLERS:
        result = results.get((road, controller))
        if result is None:
            continue
        ax.plot(result.t, getattr(result, quantity), label=_label(controller),
                **_style(controller))
    if window:
        ax.set_xlim(*window)
    ax.set(title=title, xlabel="Time [s]", ylabel=f"{name} [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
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
            axes[2].axhline(sign * limit(result.vehicle), color="0.6", ls="--", lw=0.8)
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


def fig3(data: dict):
    """Fig. 3 a-c: magnitudes per metre of road displacement, three cases (exact solid,
    Padé dashed), with the paper's band edges at 20 and 80 rad/s."""
    from workbench.study.frequency_study import FIG3_OUTPUTS
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 3.8), layout="constrained")
    for ax, (output, (unit, label)), letter in zip(axes, FIG3_OUTPUTS.items(), "abc",
                                                   strict=True):
        for controller in data["exact"]:
            style = _style(controller)
            (line,) = ax.loglog(data["omega"], data["exact"][controller][output],
                                label=_label(controller), **style)
            ax.loglog(data["omega"], data["responses"][controller][output], ls="--",
                      color=line.get_color(), lw=0.8)
        for edge in (20, 80):
            ax.axvline(edge, color="0.7", lw=0.8, ls=":")
        ax.set(title=f"{letter}) {label}", xlabel="ω [rad/s]", ylabel=f"|H| [{unit}/m]")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Fig. 3 (solid: exact delay, dashed: Padé order {data['pade_order']})",
                 fontsize=9)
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
    ax.legend(fontsize=7, ncol=2)
    return fig


def roots_plot(taus, rightmost: dict, margins: dict):
    """Largest real part of the closed-loop roots against τ, with the delay margins."""
    fig, ax = plt.subplots(figsize=(7.0, 3.4), layout="constrained")
    for controller, values in rightmost.items():
        (line,) = ax.plot(taus, values, label=_label(controller), **_style(controller))
        margin = margins[controller]["delay_margin"]
        if margin is not None and np.isfinite(margin):
            ax.axvline(margin, color=line.get_color(), ls=":", lw=0.8)
    ax.axhline(0, color="k", lw=0.8)
    ax.axvline(0.01, color="0.6", lw=0.8, ls="--", label="τ = 0.01 s (paper)")
    ax.set(xlabel="τ [s]", ylabel="max Re(root) [1/s]",
           title="Rightmost closed-loop root against the delay (dotted: exact margins)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def fig5(data: dict):
    """Fig. 5: PSD of z̈_s on the C road, simulation (solid) and linear prediction (dashed)."""
    fig, ax = plt.subplots(figsize=(7.0, 3.6), layout="constrained")
    for controller in data["simulated"]:
        (line,) = ax.loglog(data["omega"], data["simulated"][controller],
                            label=_label(controller), **_style(controller))
        ax.loglog(data["omega"], data["linear"][controller], ls="--", color=line.get_color(),
                  lw=0.8)
    # Above the road's band (n_max·v) the PSD is numerical noise: keep 7 decades.
    top = max(np.max(v) for v in data["simulated"].values())
    ax.set_ylim(top * 1e-7, top * 3)
    ax.set(xlabel="ω [rad/s]", ylabel="PSD of z̈_s [(m/s²)²/Hz]", xlim=(1, 1000),
           title=f"Fig. 5: C road, {data['duration']:g} s ({data['backend']} backend); "
                 "dashed: |H|²·G_q")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return fig
