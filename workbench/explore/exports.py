"""Results as files: a run's time series (CSV, NetCDF), a road profile (CSV), frequency
responses (CSV) and Bode figures (PNG, SVG), each written whole by
:func:`workbench.core.output_file.write_file`.

* :func:`write_time_series` — every per-sample signal of a
  :class:`~workbench.sim.simulation.SimulationResult`: ``t``, the plant's states, the road
  ``q`` and ``qdot``, the command ``u`` and the force reaching the plant ``u_applied``, the
  controller's logged signals, the plant's outputs (``sprung_acc``, ``suspension_travel``,
  ``tire_load``, …). ``.csv``: one header row ``name [unit]``, then one row per sample,
  numbers with 17 significant digits (they read back as the same doubles); ``.nc``: an
  xarray Dataset along ``t`` (netCDF3 by scipy, as the sweeps), each variable with its
  ``units`` attribute (CF syntax), the run's parameters and metrics as attributes.
* :func:`write_road_csv` — samples of a road profile, ``t,q,qdot`` (10 significant
  digits).
* :func:`frequency_rows` / :func:`write_frequency_csv` — the long table
  ``controller,model,output,omega,magnitude,phase_deg`` (``model`` ``exact``: e^{−jωτ};
  ``pade``: ``control.pade`` of the order given), the phase unwrapped along ω.
* :func:`bode_figure` / :func:`write_figure` — magnitude and phase rows, one column per
  output, one colour per controller, the colours of Fig. 3 for the built-in ones (exact
  solid, Padé dashed).

Units come from :data:`SIGNAL_UNITS`, the built-in plants' and controllers' signals by
name; a signal it does not know (a plug-in's own) is written with the unit ``?``. The CSV
headers spell them for people (``m/s²``); the NetCDF ``units`` attributes in the
UDUNITS/CF syntax (``m s-2``, :data:`CF_UNITS`), which CF tools parse; a signal of unknown
unit there has no ``units`` attribute, and says so in ``comment``.

**Existing files.** Every file here is a single output file, and follows the project's
rule for those (:mod:`workbench.core.output_file`): it is written whole beside the target
and renamed over it, so an existing *regular* file at the target is **replaced**; a
symlink, FIFO, device or directory there is refused. :func:`check_output_file` makes the
checks a command runs before its work: the suffix, the target, and that the directory to
hold it exists.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from workbench.core.json_output import dumps
from workbench.core.output_file import check_writable_target, write_file

__all__ = ["CF_UNITS", "CONTROLLER_COLOURS", "FREQUENCY_COLUMNS", "METRIC_UNITS",
           "SIGNAL_UNITS", "bode_figure", "check_output_file", "check_suffix", "frequency_rows",
           "time_series_columns", "with_unit", "write_figure", "write_frequency_csv",
           "write_road_csv", "write_time_series"]

#: Units of the per-sample signals of the built-in plants and controllers, by name.
SIGNAL_UNITS = {
    "t": "s", "z_s": "m", "zdot_s": "m/s", "z_u": "m", "zdot_u": "m/s", "f_a": "N",
    "q": "m", "qdot": "m/s", "u": "N", "u_applied": "N",
    "theta_hat": "1/kg", "e1": "m", "e2": "m/s",
    "sprung_acc": "m/s²", "suspension_travel": "m", "tire_load": "N",
    "tire_deflection": "m",
}
#: The same units in the UDUNITS/CF syntax of NetCDF ``units`` attributes, by display unit.
CF_UNITS = {"s": "s", "m": "m", "m/s": "m s-1", "m/s²": "m s-2", "N": "N", "1/kg": "kg-1",
            "m/s^1.75": "m s-1.75", "1": "1", "%": "percent", "Hz": "Hz", "rad/s": "rad s-1"}
#: SI units of the metrics of :func:`workbench.sim.metrics.compute_metrics`, by key (the
#: CSV tables of ``table3`` and ``compare`` name them in their headers).
METRIC_UNITS = {"rms_sprung_acc": "m/s²", "peak_sprung_acc": "m/s²", "settling_time": "s",
                "rms_suspension_travel": "m", "max_suspension_travel": "m",
                "rms_dynamic_tire_load": "N", "max_dynamic_tire_load_ratio": "1",
                "rms_tracking_error": "m", "wk_rms_sprung_acc": "m/s²",
                "vdv_sprung_acc": "m/s^1.75", "mtvv_sprung_acc": "m/s²",
                "crest_factor_sprung_acc": "1", "mtvv_ratio": "1", "vdv_ratio": "1",
                "delay_margin": "s", "paper_rms_sprung_acc": "m/s²",
                "workbench_rms_sprung_acc": "m/s²", "gap_percent": "%"}
#: The colour of each built-in controller in every figure (Fig. 3-5 and the Bode plots of
#: ``freq --plot``; :mod:`workbench.paper.figures` draws with these).
CONTROLLER_COLOURS = {"passive": "0.45", "adaptive-nocomp": "tab:orange",
                      "adaptive": "tab:blue", "skyhook": "tab:green", "lqr": "tab:red",
                      "lqr-predictor": "tab:purple"}
#: Columns of the frequency-response table.
FREQUENCY_COLUMNS = ("controller", "model", "output", "omega", "magnitude", "phase_deg")
#: Response units per metre of road displacement, by output.
_RESPONSE_UNITS = {"sprung_acc": "(m/s²)/m", "suspension_travel": "m/m",
                   "tire_load": "N/m", "tire_deflection": "m/m"}
#: Rows written per chunk of a CSV time series (bounded memory for long runs).
_CHUNK = 20_000


def check_suffix(path: str | Path, name: str, allowed: tuple[str, ...],
                 what: str = "the file") -> str:
    """The suffix of ``path`` (lower case) if it is one of ``allowed``; otherwise
    ``ValueError`` naming the option ``name``: a file is written in the format its name
    says, or not at all (``road --out r.txt`` used to get CSV)."""
    suffix = Path(path).suffix.lower()
    if suffix not in allowed:
        raise ValueError(f"{name}: {what} must end in {' or '.join(allowed)} "
                         f"(got {str(path)!r})")
    if suffix == ".nc":  # NetCDF is written by xarray: checked with the name, before work
        from workbench.core.extras import require
        require("sweep", f"{name}: a NetCDF file")
    return suffix


def _suffix(path: Path, allowed: tuple[str, ...], what: str, name: str = "out") -> str:
    return check_suffix(path, name, allowed, what)


def with_unit(name: str) -> str:
    """A CSV header ``name [unit]`` (:data:`METRIC_UNITS`); ``name`` alone without one."""
    unit = METRIC_UNITS.get(name)
    return f"{name} [{unit}]" if unit else name


def check_output_file(path: str | Path, name: str = "out",
                      suffixes: tuple[str, ...] | None = None, what: str = "the file") -> Path:
    """Check a single output file before the work that fills it; return it as a Path.

    ``ValueError`` naming the option ``name``: a suffix not in ``suffixes``; a target that
    must not be replaced (anything but an absent or a regular file,
    :func:`~workbench.core.output_file.check_writable_target`); a directory to hold it
    that does not exist or cannot be written. An existing regular file passes: it is
    replaced (the module docstring).
    """
    path = Path(path)
    check_writable_target(path, name)  # first: "/dev/null is a character device" says most
    if suffixes is not None:
        _suffix(path, suffixes, what, name)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise ValueError(f"{name}: cannot write {path} (no directory {str(directory)!r})")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise ValueError(f"{name}: cannot write {path} (directory {str(directory)!r} is "
                         "not writable)")
    return path


def time_series_columns(result) -> list[tuple[str, str, np.ndarray]]:
    """``(name, unit, values)`` of every per-sample signal of ``result``, in file order:
    ``t``, states, ``q``, ``qdot``, ``u``, ``u_applied``, the law's signals, the outputs."""
    loop = result.loop
    names = [*loop.plant.state_names, "q", "qdot", "u", "u_applied", *loop.law.signals,
             *loop.plant.output_names]
    arrays = {"q": result.q, "qdot": result.qdot, **result.series}
    return [("t", "s", np.asarray(result.t, dtype=float))] + [
        (name, SIGNAL_UNITS.get(name, "?"), np.asarray(arrays[name], dtype=float))
        for name in names]


def write_time_series(path: str | Path, result, attributes: dict | None = None,
                      name: str = "out") -> Path:
    """Write the time series of ``result`` to ``path`` (``.csv`` or ``.nc``).

    ``attributes`` (the run's parameters, metrics, …) go into the NetCDF file's global
    attributes as JSON text; the CSV holds the samples only. ``ValueError`` naming the
    option ``name`` (``out: …``) for another suffix, a target that must not be replaced
    or a file that cannot be written (a full disk: the target is then as it was).
    """
    path = Path(path)
    suffix = _suffix(path, (".csv", ".nc"), "the time-series file", name)
    check_writable_target(path, name)
    columns = time_series_columns(result)
    if suffix == ".csv":
        def write(handle) -> None:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow([f"{name} [{unit}]" for name, unit, _ in columns])
            matrix = np.column_stack([values for _, _, values in columns])
            for start in range(0, matrix.shape[0], _CHUNK):
                writer.writerows([[repr(float(v)) for v in row]
                                  for row in matrix[start:start + _CHUNK].tolist()])
        return write_file(path, write, name=name)
    import xarray as xr
    t = columns[0][2]
    variables = {name: ("t", values, _cf_attributes(unit)) for name, unit, values in columns[1:]}
    attrs = {key: dumps(value) if not isinstance(value, str) else value
             for key, value in (attributes or {}).items()}
    dataset = xr.Dataset(variables, coords={"t": ("t", t, _cf_attributes("s"))},
                         attrs=attrs)
    payload = dataset.to_netcdf(engine="scipy")
    return write_file(path, lambda handle: handle.write(payload), binary=True, name=name)


def write_road_csv(path: str | Path, road, step: float, count: int, name: str = "out") -> Path:
    """Write ``count`` samples of ``road`` (a :class:`~workbench.roads.profiles.Road`), one
    every ``step`` [s] from t = 0, as CSV ``t,q,qdot`` (``.csv`` only; 10 significant
    digits); errors name the option ``name``."""
    path = Path(path)
    _suffix(path, (".csv",), "the road profile", name)
    q, qdot = road.sample(step, count)

    def write(handle) -> None:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["t", "q", "qdot"])
        for i in range(count):
            writer.writerow([f"{i * step:.10g}", f"{q[i]:.10g}", f"{qdot[i]:.10g}"])
    return write_file(path, write, name=name)


def _cf_attributes(unit: str) -> dict:
    """NetCDF attributes of a variable of display unit ``unit``: ``units`` in the CF
    syntax, or (unknown unit) a ``comment`` instead."""
    if unit in CF_UNITS:
        return {"units": CF_UNITS[unit]}
    return {"comment": f"unit unknown (a plug-in's signal; given as {unit!r})"}


def _unwrapped_degrees(values: np.ndarray) -> np.ndarray:
    return np.degrees(np.unwrap(np.angle(values)))


def frequency_rows(responses: dict, omega) -> list[tuple]:
    """The long table of ``responses`` = ``{controller: {model: {output: complex array}}}``
    at ``omega`` [rad/s]: rows ``(controller, model, output, omega, |H|, phase [deg])``,
    the phase unwrapped along ω (continuous, starting in (−180, 180])."""
    omega = np.asarray(omega, dtype=float)
    rows = []
    for controller, models in responses.items():
        for model, outputs in models.items():
            for output, values in outputs.items():
                values = np.asarray(values, dtype=complex)
                for w, mag, phase in zip(omega, np.abs(values), _unwrapped_degrees(values),
                                         strict=True):
                    rows.append((controller, model, output, float(w), float(mag),
                                 float(phase)))
    return rows


def write_frequency_csv(path: str | Path, responses: dict, omega, name: str = "out") -> Path:
    """Write :func:`frequency_rows` as CSV (``.csv`` only), numbers to 17 digits; errors
    name the option ``name``."""
    path = Path(path)
    _suffix(path, (".csv",), "the frequency-response file", name)

    def write(handle) -> None:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(FREQUENCY_COLUMNS)
        for row in frequency_rows(responses, omega):
            writer.writerow([*row[:3], *(repr(v) for v in row[3:])])
    return write_file(path, write, name=name)


def bode_figure(responses: dict, omega, labels: dict | None = None, title: str = ""):
    """Bode figure of ``responses`` (as :func:`frequency_rows`): magnitude (log) and
    unwrapped phase rows, one column per output; exact solid, Padé dashed."""
    import matplotlib.pyplot as plt
    omega = np.asarray(omega, dtype=float)
    outputs = list(dict.fromkeys(o for models in responses.values()
                                 for per in models.values() for o in per))
    fig, axes = plt.subplots(2, len(outputs), figsize=(4.2 * len(outputs), 6.8),
                             sharex=True, squeeze=False, layout="constrained")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (controller, models) in enumerate(responses.items()):
        # The controllers' colours of Fig. 3 (passive grey, …); the cycle for the others.
        colour = CONTROLLER_COLOURS.get(controller) or colours[i % len(colours)]
        name = (labels or {}).get(controller, controller)
        for model, per in models.items():
            style = "-" if model == "exact" else "--"
            for j, output in enumerate(outputs):
                if output not in per:
                    continue
                values = np.asarray(per[output], dtype=complex)
                label = f"{name} ({model})" if j == 0 else None
                axes[0, j].loglog(omega, np.abs(values), style, color=colour, lw=1.1,
                                  label=label)
                axes[1, j].semilogx(omega, _unwrapped_degrees(values), style,
                                    color=colour, lw=1.1)
    for j, output in enumerate(outputs):
        axes[0, j].set_title(output.replace("_", " "), fontsize=10)
        axes[0, j].set_ylabel(f"|H| [{_RESPONSE_UNITS.get(output, '?')}]")
        axes[1, j].set_ylabel("phase [deg]")
        axes[1, j].set_xlabel("ω [rad/s]")
        for ax in axes[:, j]:
            ax.grid(True, which="both", lw=0.3, alpha=0.6)
    # Below the panels: inside one it would hide the curves it names.
    fig.legend(loc="outside lower center", ncols=min(3, max(1, len(responses))),
               fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def write_figure(path: str | Path, fig, name: str = "plot") -> Path:
    """Save ``fig`` to ``path`` (``.png`` or ``.svg``, by the suffix) whole; closes it.
    Errors name the option ``name`` (``freq --plot``'s by default)."""
    import matplotlib.pyplot as plt
    path = Path(path)
    try:
        suffix = _suffix(path, (".png", ".svg"), "the figure file", name)
        return write_file(path, lambda handle: fig.savefig(handle, format=suffix[1:],
                                                           dpi=110), binary=True, name=name)
    finally:
        plt.close(fig)

