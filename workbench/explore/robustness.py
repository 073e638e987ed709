"""Robustness studies built on sweeps: load × delay maps and a Monte Carlo over road seeds.

* :func:`robustness_map` — RMS sprung acceleration on the bump over the sprung mass
  (250–450 kg: the θ range the adaptive law assumes, Eq. 3) × the delay τ (0 to beyond the
  margins) for every controller, with the exact delay margin of each (controller, m_s)
  (:func:`workbench.lti.margins.margin_summary`; ``None`` where the linearisation does
  not apply) to overlay, and the diverged cells.
* :func:`monte_carlo` — the C-road cells of Table 3 over many road realisations (seeds):
  per controller the mean, the standard deviation and a 95 % interval of the mean
  (Student t), the paper's single value beside it as the reference it is.
* :func:`load_gap` — each controller's RMS sprung acceleration relative to the passive
  car's, against the load, at the paper's delay (from the map).

Every number comes from :func:`workbench.explore.sweep.run_sweep`; nothing here branches on
a controller's name.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.explore.sweep import Axis, SweepSpec, run_sweep
from workbench.roads.catalog import BUMP_DURATION

__all__ = ["load_gap", "map_figure", "monte_carlo", "monte_carlo_figure", "robustness_map",
           "summarise_monte_carlo"]


def robustness_map(controllers, masses, taus, *, backend: str = "c",
                   duration: float = BUMP_DURATION, workers: int | None = None,
                   progress: bool = False):
    """The bump over ``masses`` [kg] × ``taus`` [s] for each controller: a Dataset (the
    sweep's) with a variable ``delay_margin`` (controller × m_s, NaN where none or not
    linearisable)."""
    from workbench.closed_loop import ClosedLoop
    from workbench.lti.margins import margin_summary
    from workbench.models.quarter_car_declaration import QuarterCarParameters
    spec = SweepSpec(controllers=tuple(controllers), road="bump", backend=backend,
                     axes=(Axis("m_s", tuple(float(m) for m in masses)),
                           Axis("tau", tuple(float(t) for t in taus))),
                     fixed={"duration": duration})
    ds = run_sweep(spec, workers=workers, progress=progress)
    margins = np.full((len(controllers), len(masses)), np.nan)
    for i, c in enumerate(controllers):
        for j, m in enumerate(masses):
            try:
                value = margin_summary(ClosedLoop.build(c,
                                                        plant_params=QuarterCarParameters(m_s=float(m))))
            except ValueError:  # a law the linearisation does not support
                continue
            if value["delay_margin"] is not None:
                margins[i, j] = value["delay_margin"]
    ds["delay_margin"] = (("controller", "m_s"), margins)
    return ds


def load_gap(ds, tau: float = 0.01, reference: str = "passive"):
    """RMS sprung acceleration of each controller over the reference's, against m_s, at
    the delay of the map nearest ``tau``."""
    acc = ds["rms_sprung_acc"].sel(tau=tau, method="nearest")
    return acc / acc.sel(controller=reference)


def monte_carlo(controllers, seeds, *, road: str = "iso-c", duration: float | None = None,
                backend: str = "c", workers: int | None = None, progress: bool = False):
    """Each controller on ``road`` for every seed of ``seeds``: the sweep's Dataset
    (dimensions controller × seed)."""
    fixed = {} if duration is None else {"duration": duration}
    spec = SweepSpec(controllers=tuple(controllers), road=road, backend=backend,
                     seeds=tuple(seeds), fixed=fixed)
    return run_sweep(spec, workers=workers, progress=progress)


def summarise_monte_carlo(ds, metric: str = "rms_sprung_acc") -> dict[str, dict]:
    """Per controller: ``mean``, ``std``, ``ci95`` (the 95 % interval of the mean, Student
    t) and ``n`` of ``metric`` over the seeds that did not diverge."""
    from scipy import stats
    out = {}
    for c in ds["controller"].values:
        values = ds[metric].sel(controller=c).values
        values = values[np.isfinite(values)]
        n = values.size
        mean = float(np.mean(values)) if n else math.nan
        std = float(np.std(values, ddof=1)) if n > 1 else math.nan
        half = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else math.nan
        out[str(c)] = {"mean": mean, "std": std, "ci95": (mean - half, mean + half), "n": n}
    return out


def map_figure(ds, labels: dict | None = None):
    """One panel per controller: log RMS sprung acceleration over m_s × τ, diverged cells
    hatched, the exact delay-margin curve overlaid."""
    import matplotlib.pyplot as plt
    controllers = [str(c) for c in ds["controller"].values]
    cols = min(3, len(controllers))
    rows = math.ceil(len(controllers) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False,
                             layout="constrained", sharex=True, sharey=True)
    masses, taus = ds["m_s"].values, ds["tau"].values
    acc = ds["rms_sprung_acc"].values
    finite = acc[np.isfinite(acc)]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.1, 1.0)
    vmin, vmax = max(vmin, 1e-4), min(vmax, 20.0)  # beyond 20 m/s² the loop is lost anyway
    from matplotlib.colors import LogNorm
    mesh = None
    for k, c in enumerate(controllers):
        ax = axes.flat[k]
        values = acc[k].T  # tau × m_s
        mesh = ax.pcolormesh(masses, taus * 1e3, np.ma.masked_invalid(values), shading="nearest",
                             norm=LogNorm(vmin=vmin, vmax=vmax), cmap="viridis")
        diverged = ds["diverged"].values[k].T
        if diverged.any():
            ax.contourf(masses, taus * 1e3, diverged.astype(float), levels=[0.5, 1.5],
                        colors="none", hatches=["xx"])
        margin = ds["delay_margin"].values[k]
        if np.isfinite(margin).any():
            ax.plot(masses, margin * 1e3, color="white", lw=1.5, label="delay margin (exact)")
            ax.legend(fontsize=7, loc="upper right")
        ax.set_title((labels or {}).get(c, c), fontsize=9)
        ax.set_ylim(taus[0] * 1e3, taus[-1] * 1e3)
    for ax in axes[-1]:
        ax.set_xlabel("m_s [kg]")
    for ax in axes[:, 0]:
        ax.set_ylabel("τ [ms]")
    for ax in list(axes.flat)[len(controllers):]:
        ax.set_visible(False)
    if mesh is not None:
        fig.colorbar(mesh, ax=axes, extend="both",
                     label="RMS z̈_s on the bump [m/s²] (hatched: diverged)")
    return fig


def monte_carlo_figure(ds, summary: dict, paper: dict | None = None,
                       labels: dict | None = None):
    """The distribution of the RMS sprung acceleration over the seeds per controller, the
    mean ± 95 % interval, the paper's single value (a reference) as a red mark."""
    import matplotlib.pyplot as plt
    controllers = [str(c) for c in ds["controller"].values]
    fig, ax = plt.subplots(figsize=(7.0, 3.4), layout="constrained")
    data = [ds["rms_sprung_acc"].sel(controller=c).values for c in controllers]
    ax.boxplot([d[np.isfinite(d)] for d in data], showfliers=True)
    for i, c in enumerate(controllers, start=1):
        s = summary[c]
        ax.errorbar(i + 0.25, s["mean"], yerr=[[s["mean"] - s["ci95"][0]],
                                               [s["ci95"][1] - s["mean"]]],
                    fmt="o", color="tab:blue", ms=4, capsize=3)
        if paper and c in paper:
            ax.plot(i, paper[c], marker="*", color="tab:red", ms=10,
                    label="paper (Table 3)" if i == 1 else None)
    ax.set_xticks(range(1, len(controllers) + 1),
                  [(labels or {}).get(c, c) for c in controllers], fontsize=8, rotation=15)
    ax.set_ylabel("RMS z̈_s, C road [m/s²]")
    ax.set_title(f"{ds.sizes['seed']} road seeds: boxes, mean ± 95 % interval (blue)",
                 fontsize=9)
    if paper:
        ax.legend(fontsize=8)
    return fig
