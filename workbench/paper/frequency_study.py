"""The frequency-domain study of Section 3.1: Fig. 3, the Padé study, the band claims, Fig. 5.

* :func:`fig3_data` — magnitudes per metre of road displacement of the three outputs for
  the three cases, Padé (default order) and exact, on a log grid of ω [rad/s];
* :func:`pade_study` — the error of Padé orders 1-12 against the exact response, per
  controller and output, over 1-1000 rad/s; the default order is the lowest within 1 % in
  magnitude there;
* :func:`section31_findings` — the paper's claims of Section 3.1 checked on the exact
  responses, each true or false with the numbers;
* :func:`fig3_responses` — :func:`fig3_data` with the complex responses (their phases) and
  the findings, and :func:`loop_responses` — one loop's, any controller the linearisation
  supports (``workbench freq``); :func:`magnitudes`, :func:`phases_deg` and
  :func:`response_peaks` of such responses;
* :func:`fig5_data` — Welch PSD of z̈_s on the C road from simulation, three cases, beside
  the linear prediction ``|H(jω)|²·G_q(f)``.

All responses are of the loops linearised at rest with θ̂ frozen at θ̂(0) and the
adaptation off (:mod:`workbench.lti.linear_loop`), built by :func:`paper_loops` for the
paper's cases :data:`workbench.paper.published.PAPER_CONTROLLERS` on the paper's quarter car.
"""

from __future__ import annotations

import time

import numpy as np

from workbench.closed_loop import ClosedLoop
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.params import SimulationSettings
from workbench.lti.linear_loop import LinearLoop, linearize
from workbench.models.plant import Plant
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.paper.published import PAPER_CONTROLLERS

__all__ = [
    "BANDS",
    "DEFAULT_OMEGA",
    "FIG3_OUTPUTS",
    "PADE_TOLERANCE",
    "RESOLVED_BINS",
    "WELCH_MIN_AVERAGES",
    "default_pade_order",
    "fig3_data",
    "fig3_responses",
    "fig5_data",
    "gain_dependence",
    "loop_responses",
    "magnitudes",
    "pade_study",
    "paper_loops",
    "phases_deg",
    "response_peaks",
    "section31_findings",
    "similar",
    "welch_segment",
]

#: ω grid of Fig. 3 [rad/s] (the paper's axis is not readable; 1-1000 rad/s covers its bands).
DEFAULT_OMEGA = np.geomspace(1.0, 1000.0, 1000)
#: Largest relative magnitude error of the default Padé order over DEFAULT_OMEGA.
PADE_TOLERANCE = 0.01
#: The paper's bands [rad/s] (Section 3.1).
BANDS = {"low": (1.0, 20.0), "medium": (20.0, 80.0), "high": (80.0, 1000.0)}
#: "Similar to passive": within a factor √2 (±3 dB) — the workbench's reading of the word.
SIMILAR_FACTOR = np.sqrt(2.0)
#: The outputs of Fig. 3 (a-c), by plant output name: unit and label. z̈_s (Eq. 2b), the
#: suspension travel (Eq. 4b) and the dynamic tyre load (Eq. 4a).
FIG3_OUTPUTS = {"sprung_acc": ("m/s²", "Sprung-mass acceleration"),
                "suspension_travel": ("m", "Suspension travel"),
                "tire_load": ("N", "Dynamic tyre load")}


def paper_loops(plant_params: QuarterCarParameters | None = None,
                controller_params: AdaptiveParameters | None = None,
                tau: float = 0.01, *, plant: str | Plant = "quarter-car",
                ) -> dict[str, LinearLoop]:
    """The paper's three cases (:data:`PAPER_CONTROLLERS`), linearised at rest with the
    delay ``tau`` [s], by name.

    ``plant_params`` are the numbers of ``plant`` (default: the paper's quarter car, Eq. 2, with
    :class:`QuarterCarParameters`; e.g. ``"quarter-car-actuator"`` with an
    ``QuarterCarActuatorParameters``).
    """
    return {name: linearize(ClosedLoop.build(name, plant, plant_params=plant_params,
                                             controller_params=controller_params), tau)
            for name in PAPER_CONTROLLERS}


def pade_study(orders=range(1, 13), omega=DEFAULT_OMEGA, plant_params=None, controller_params=None,
               tau: float = 0.01, *, plant: str | Plant = "quarter-car") -> dict:
    """``{controller: {output: [max relative magnitude error per order]}}`` and the orders."""
    errors = {}
    for name, loop in paper_loops(plant_params, controller_params, tau, plant=plant).items():
        if loop.is_passive:  # no delay in the loop: Padé changes nothing
            continue
        exact = loop.response(omega)
        errors[name] = {out: [] for out in FIG3_OUTPUTS}
        for n in orders:
            approx = loop.response(omega, n)
            for out in FIG3_OUTPUTS:
                errors[name][out].append(float(np.max(np.abs(
                    np.abs(approx[out]) / np.abs(exact[out]) - 1))))
    return {"orders": list(orders), "errors": errors}


def default_pade_order(study: dict | None = None) -> int:
    """The lowest order whose worst magnitude error over the study is within 1 %."""
    study = study or pade_study()
    for i, n in enumerate(study["orders"]):
        worst = max(errs[i] for per in study["errors"].values() for errs in per.values())
        if worst <= PADE_TOLERANCE:
            return n
    raise ValueError(f"no Padé order in {study['orders']} is within {PADE_TOLERANCE:.0%}")


def fig3_data(omega=DEFAULT_OMEGA, pade_order: int | None = None, plant_params=None,
              controller_params=None,
              tau: float = 0.01, *, plant: str | Plant = "quarter-car") -> dict:
    """Magnitudes of Fig. 3 (Padé of ``pade_order``, default: :func:`default_pade_order`,
    and exact) of :data:`FIG3_OUTPUTS` for the paper's cases, and the time it took."""
    start = time.perf_counter()
    if pade_order is None:
        pade_order = default_pade_order(pade_study(omega=omega, plant_params=plant_params,
                                                   controller_params=controller_params,
                                                   tau=tau, plant=plant))
    responses, exact = {}, {}
    for name, loop in paper_loops(plant_params, controller_params, tau, plant=plant).items():
        approx, true = loop.response(omega, pade_order), loop.response(omega)
        responses[name] = {k: np.abs(approx[k]) for k in FIG3_OUTPUTS}
        exact[name] = {k: np.abs(true[k]) for k in FIG3_OUTPUTS}
    return {"omega": np.asarray(omega), "pade_order": pade_order, "responses": responses,
            "exact": exact, "seconds": time.perf_counter() - start}


def fig3_responses(omega=DEFAULT_OMEGA, pade_order: int | None = None, plant_params=None,
                   controller_params=None, tau: float = 0.01) -> dict:
    """:func:`fig3_data` of the paper's cases with what ``workbench freq`` reports beside.

    Returns
    -------
    dict
        The keys of :func:`fig3_data` (its ``seconds``: the magnitudes' time), and
        ``findings`` (:func:`section31_findings`), ``complex`` — ``{controller: {"exact":
        {output: complex array}, "pade": {…}}}`` of :data:`FIG3_OUTPUTS` (the phases:
        ``fig3_data`` keeps magnitudes only) — and ``labels`` (each case's label).
    """
    data = fig3_data(omega, pade_order, plant_params, controller_params, tau)
    findings = section31_findings(data)
    linear_loops = paper_loops(plant_params, controller_params, tau)
    complex_responses = {}
    for name, linear in linear_loops.items():
        exact, pade = linear.response(omega), linear.response(omega, data["pade_order"])
        complex_responses[name] = {"exact": {o: exact[o] for o in FIG3_OUTPUTS},
                                   "pade": {o: pade[o] for o in FIG3_OUTPUTS}}
    return {**data, "findings": findings, "complex": complex_responses,
            "labels": {name: linear.label for name, linear in linear_loops.items()}}


def loop_responses(loop: ClosedLoop, omega, tau: float, pade_order: int | None = None
                   ) -> dict:
    """The frequency responses of ``loop`` linearised at rest with the delay ``tau`` [s]:
    any plant and any controller the linearisation supports.

    Returns
    -------
    dict
        ``pade_order`` (default: :func:`default_pade_order` of the paper's cases),
        ``exact`` and ``pade`` — ``{output: complex array}`` per metre of road — of every
        output of the plant.

    Raises
    ------
    ValueError
        For a law :func:`~workbench.lti.linear_loop.linearize` does not support.
    """
    linear = linearize(loop, tau)
    order = pade_order or default_pade_order()
    return {"pade_order": order, "exact": linear.response(omega),
            "pade": linear.response(omega, order)}


def magnitudes(responses: dict) -> dict[str, np.ndarray]:
    """``|H|`` of ``{output: complex array}``."""
    return {output: np.abs(values) for output, values in responses.items()}


def phases_deg(responses: dict) -> dict[str, np.ndarray]:
    """The phases [deg] of ``{output: complex array}``, unwrapped along ω."""
    return {output: np.degrees(np.unwrap(np.angle(values)))
            for output, values in responses.items()}


def response_peaks(responses: dict, omega) -> dict[str, tuple[float, float]]:
    """The peak of each output of ``{output: complex array}`` over ``omega``:
    ``(|H| [per metre of road], ω [rad/s])``."""
    peaks = {}
    for output, values in responses.items():
        k = int(np.argmax(np.abs(values)))
        peaks[output] = (float(abs(values[k])), float(omega[k]))
    return peaks


def similar(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` within a factor :data:`SIMILAR_FACTOR` of ``b`` (elementwise)."""
    ratio = a / b
    return (ratio <= SIMILAR_FACTOR) & (ratio >= 1 / SIMILAR_FACTOR)


def _band(omega, band):
    lo, hi = BANDS[band]
    return (omega >= lo) & (omega < hi) if band != "high" else (omega >= lo) & (omega <= hi)


def section31_findings(data: dict) -> list[dict]:
    """The claims of Section 3.1 on the exact magnitudes of :func:`fig3_data`.

    Each finding: ``{"claim", "controller", "holds": bool, "detail"}``.
    """
    w, ex = data["omega"], data["exact"]
    passive = ex["passive"]
    out = []

    def add(claim, controller, holds, detail):
        out.append({"claim": claim, "controller": controller, "holds": bool(holds),
                    "detail": detail})

    for c in ("adaptive", "adaptive-nocomp"):
        ratio = ex[c]["sprung_acc"] / passive["sprung_acc"]
        below = ratio < 1
        add("sprung-mass acceleration below passive over the full range", c, below.all(),
            f"|H_c|/|H_p| from {ratio.min():.3g} to {ratio.max():.3g}; below passive on "
            f"{100 * below.mean():.0f} % of {w[0]:g}-{w[-1]:g} rad/s"
            + ("" if below.all() else f", first above at {w[~below][0]:.3g} rad/s"))
        for output in ("suspension_travel", "tire_load"):
            r = ex[c][output] / passive[output]
            low = _band(w, "low")
            add(f"low band (< 20 rad/s): {FIG3_OUTPUTS[output][1].lower()} reduced", c,
                (r[low] < 1).all(),
                f"ratio to passive {r[low].min():.3g}-{r[low].max():.3g}, below 1 on "
                f"{100 * (r[low] < 1).mean():.0f} % of the band")
            mid = _band(w, "medium")
            mag = ex[c][output]
            interior = np.flatnonzero(mid)[1:-1]
            peak = any(mag[i] >= mag[i - 1] and mag[i] >= mag[i + 1] for i in interior)
            add(f"medium band (20-80 rad/s): {FIG3_OUTPUTS[output][1].lower()} above passive "
                "with a peak in the band", c, (r[mid] > 1).all() and peak,
                f"ratio to passive {r[mid].min():.3g}-{r[mid].max():.3g}, above 1 on "
                f"{100 * (r[mid] > 1).mean():.0f} % of the band; "
                f"{'a' if peak else 'no'} local maximum of |H| inside the band")
            high = _band(w, "high")
            sim = similar(ex[c][output][high], passive[output][high])
            add(f"high band (> 80 rad/s): {FIG3_OUTPUTS[output][1].lower()} similar to passive "
                "(within ±3 dB)", c, sim.all(),
                f"ratio to passive {r[high].min():.3g}-{r[high].max():.3g}")
    comp = ex["adaptive"]["sprung_acc"] / ex["adaptive-nocomp"]["sprung_acc"]
    add("compensation lowers sprung-mass acceleration", "adaptive", (comp < 1).all(),
        f"|H_comp|/|H_nocomp| from {comp.min():.3g} to {comp.max():.3g}; lower on "
        f"{100 * (comp < 1).mean():.0f} % of the range")
    return out


def gain_dependence(ks=(2.0, 5.0, 10.0, 20.0), omega=DEFAULT_OMEGA, plant_params=None) -> dict:
    """The findings at ``k1 = k2 = k`` for each ``k``: which claims depend on the gains."""
    table = {}
    for k in ks:
        controller_params = AdaptiveParameters(k1=k, k2=k)
        data = fig3_data(omega, pade_order=8, plant_params=plant_params,
                         controller_params=controller_params)
        table[k] = [(f["claim"], f["controller"], f["holds"]) for f in section31_findings(data)]
    return table


#: Welch averages at least (segments of half overlap) in :func:`welch_segment`.
WELCH_MIN_AVERAGES = 8
#: Bins from 0 Hz below which a Welch PSD with a Hann window is not resolved (×Δf).
RESOLVED_BINS = 3


def welch_segment(samples: int) -> int:
    """The longest power-of-two Welch segment (≥ 256) giving at least
    :data:`WELCH_MIN_AVERAGES` half-overlapping segments in ``samples``: the finest
    frequency resolution at a bounded variance (a 100 s run at 10 kHz: 2¹⁷)."""
    n = 256
    # Segments of length 2n at half overlap (step n): (samples − 2n)//n + 1.
    while (samples - 2 * n) // n + 1 >= WELCH_MIN_AVERAGES:
        n *= 2
    return n


def fig5_data(duration: float | None = None, backend: str | None = None, seed: int = 1,
              plant_params: QuarterCarParameters | None = None,
              controller_params: AdaptiveParameters | None = None, *,
              plant: str | Plant = "quarter-car") -> dict:
    """Welch PSD of z̈_s on the C road, three cases, and the linear prediction.

    The c backend (100 s) if a C compiler is present, else the python backend (20 s).
    PSDs are one-sided [(m/s²)²/Hz] at ω = 2πf [rad/s].

    **Resolution.** Welch's segments are :func:`welch_segment` samples long (Hann
    window, half overlap): the longest power of two that still gives at least
    :data:`WELCH_MIN_AVERAGES` averages, so Δf = fs/nperseg is 0.076 Hz for 100 s and
    0.31 Hz for 20 s at dt = 1e-4 s. A bin below ``resolved_hz`` = 3·Δf is not resolved —
    the Hann window's main lobe (±2 bins) reaches 0 Hz and the road's steep low-frequency
    PSD leaks into it (the first bins of a 2¹⁵ segment were 80 times the linear prediction)
    — so Fig. 5 and any comparison start there. Returned besides: ``df_hz``, ``nperseg``.
    """
    from scipy import signal

    from workbench.explore.compare import default_backend
    from workbench.roads.profiles import IsoRoad
    from workbench.sim.simulation import simulate
    backend = backend or default_backend()
    duration = duration or (100.0 if backend == "c" else 20.0)
    road = IsoRoad("C", seed=seed, period=max(100.0, duration))
    settings = SimulationSettings(duration=duration)
    fs = 1.0 / settings.dt
    out = {"backend": backend, "duration": duration, "simulated": {}, "linear": {}}
    for name in PAPER_CONTROLLERS:
        # One loop for both: the simulation and its linearisation share every number.
        loop = ClosedLoop.build(name, plant, plant_params=plant_params,
                                controller_params=controller_params,
                                settings=settings)
        result = simulate(loop, road, backend=backend)
        nperseg = welch_segment(result.sprung_acc.size)
        f, pxx = signal.welch(result.sprung_acc, fs=fs, nperseg=nperseg)
        out.update(nperseg=nperseg, df_hz=fs / nperseg,
                   resolved_hz=RESOLVED_BINS * fs / nperseg)
        keep = (f > 0) & (2 * np.pi * f <= 1000)
        out["omega"] = 2 * np.pi * f[keep]
        out["simulated"][name] = pxx[keep]
        h = linearize(loop).response(2 * np.pi * f[keep])["sprung_acc"]
        out["linear"][name] = np.abs(h) ** 2 * road.temporal_psd(f[keep])
    return out
