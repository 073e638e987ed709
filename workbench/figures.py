"""Figures: one simulation at a glance, and Fig. 4 of the paper (a-d).

Matplotlib picks its non-interactive Agg backend by itself on a machine without a
display, so figures render headless; the backend is left to the user otherwise.
"""

from __future__ import annotations

import matplotlib.pyplot as plt

from workbench.controllers import CONTROLLERS

__all__ = ["FIG4_PANELS", "fig4_panel", "plot_result"]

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
          "adaptive": dict(color="tab:blue", lw=1.2)}


def fig4_panel(results: dict, panel: str, window: tuple[float, float] | None = None):
    """One panel of Fig. 4 from ``{(road, controller): SimulationResult}``.

    Returns the matplotlib ``Figure``. ``window`` limits the time axis [s].
    """
    road, quantity, title = FIG4_PANELS[panel]
    name, unit = _UNITS[quantity]
    fig, ax = plt.subplots(figsize=(7.0, 3.2), layout="constrained")
    for controller in ("passive", "adaptive-nocomp", "adaptive"):
        result = results.get((road, controller))
        if result is None:
            continue
        ax.plot(result.t, getattr(result, quantity), label=CONTROLLERS[controller].label,
                **_STYLE[controller])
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
    axes[1].plot(result.t, result.e1)
    axes[1].set_ylabel("e1 [m]")
    axes[2].plot(result.t, result.suspension_travel)
    axes[2].axhline(result.vehicle.z_max, color="0.6", ls="--", lw=0.8)
    axes[2].axhline(-result.vehicle.z_max, color="0.6", ls="--", lw=0.8)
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
