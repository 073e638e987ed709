"""Performance metrics and the constraints of Eq. 4 for a simulation result.

All RMS values are over the samples ``t = 0, dt, …, T − dt`` (the discrete-time contract).
They use the plant's named outputs (``sprung_acc``, ``suspension_travel``, ``tire_load``)
and its static load, never a controller's signals: every controller is measured alike.
The ride-comfort metrics of ISO 2631-1 (``wk_rms_sprung_acc``, ``vdv_sprung_acc``,
``mtvv_sprung_acc``, ``crest_factor_sprung_acc``) weight z̈_s by Wk
(:mod:`workbench.sim.comfort`); :func:`comfort` gives the standard's comfort band, or
withholds it where the RMS alone does not rate the run (ISO 2631-1, 6.3.3).

Examples
--------
>>> import numpy as np
>>> rms(np.array([3.0, -3.0, 3.0, -3.0]))
3.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.sim.comfort import (
    MTVV_WINDOW,
    TRANSIENT_LABEL,
    basic_method_check,
    comfort_labels,
    weighting_available,
    wk_filter,
)

__all__ = [
    "COMFORT_KEYS",
    "METRIC_KEYS",
    "SETTLING_FRACTION",
    "Reductions",
    "check_constraints",
    "comfort",
    "compute_metrics",
    "constraints_from_reductions",
    "metrics_from_reductions",
    "mtvv_window_samples",
    "rms",
    "settling_time",
    "weighted_reductions",
]

#: Band of the settling time, as a fraction of the peak |z̈_s|.
SETTLING_FRACTION = 0.05


def rms(signal: np.ndarray) -> float:
    """Root mean square over the samples."""
    signal = np.asarray(signal, dtype=float)
    return float(np.sqrt(np.mean(signal**2)))


def settling_time(t: np.ndarray, signal: np.ndarray, onset: float,
                  fraction: float = SETTLING_FRACTION) -> float | None:
    """Time from ``onset`` until ``|signal|`` stays within ``fraction`` of its peak.

    Defined as ``t_last + dt − onset``, where ``t_last`` is the last sample with
    ``|signal| > fraction·max|signal|``: after it, every sample stays inside the band.
    ``None`` if the signal is still outside the band at the last sample (not settled
    within the horizon) and 0 if it never leaves the band after ``onset``.
    """
    t = np.asarray(t, dtype=float)
    magnitude = np.abs(np.asarray(signal, dtype=float))
    peak = magnitude.max(initial=0.0)
    if peak == 0.0:
        return 0.0
    outside = np.flatnonzero(magnitude > fraction * peak)
    if outside[-1] == magnitude.size - 1:
        return None
    dt = t[1] - t[0] if t.size > 1 else 0.0
    return max(0.0, float(t[outside[-1]] + dt - onset))


@dataclass(frozen=True)
class Reductions:
    """What the metrics and the constraint checks of a run need from its samples.

    One pass over the samples gives them, so a run that keeps no samples (a lane of the
    batched C loop, ``workbench/codegen/c/simulate_lanes.c``) yields the same numbers as
    one that keeps every sample (:meth:`of`): both go through
    :func:`metrics_from_reductions` and :func:`constraints_from_reductions`, the one
    definition of the metrics.

    Attributes
    ----------
    samples : int
        Number of samples ``n``.
    sum_squares, max_abs : dict of str to float
        ``Σ y²`` and ``max |y|`` over the samples of each plant output ``y``.
    settle_index : int
        Last sample ``k`` with ``|z̈_s,k| > fraction·max_{j≤k} |z̈_s,j|`` (−1: none, i.e.
        ``z̈_s ≡ 0``). It is the last sample outside the settling band of the whole run's
        peak ``P``: the sample of the peak qualifies, and after it the running maximum is
        ``P`` (so a single online pass finds it).
    tracking_sum_squares : float or None
        ``Σ e²`` of :meth:`SimulationResult.tracking_error` (None: no tracked state).
    weighted_sum_squares, weighted_sum_fourth, weighted_max_abs : float or None
        ``Σ a_k²``, ``Σ a_k⁴`` and ``max |a_k|`` over the samples of the Wk-weighted
        sprung acceleration ``a_k`` (below). ``None``: not reduced (a ``dt`` too coarse for
        Wk, :func:`workbench.sim.comfort.weighting_available`; or a producer that does not
        compute them): the comfort metrics are then ``None``.
    weighted_window_max : float or None
        ``max_k S_k`` of the 1 s running sum of squares ``S_k`` (below).

    **The comfort reductions, one pass** (k = 0 … n − 1; ``x_k`` the sample of z̈_s):

    1. ``a_k`` = Wk applied to ``x`` by the four second-order sections
       ``[b0, b1, b2, 1, a1, a2]`` of :func:`workbench.sim.comfort.wk_sections` (dt) in row
       order, each in direct form II transposed with its state (w1, w2) = (0, 0) at k = 0,
       exactly ``scipy.signal.sosfilt``::

           v = x_k
           for each section:  y = b0·v + w1;  w1 = b1·v − a1·y + w2;  w2 = b2·v − a2·y;
                              v = y
           a_k = v

    2. ``Σ a_k²``, ``Σ a_k⁴`` (``(a_k²)²``), ``max |a_k|`` (0 for n = 0).
    3. ``c_k = c_{k−1} + a_k²`` (``c_{−1} = 0``: ``numpy.cumsum``) and
       ``S_k = c_k − c_{k−N}`` with ``c_j = 0`` for ``j < 0`` and
       ``N = mtvv_window_samples(dt) = max(1, round(1 s/dt))`` (the samples of 1 s): the
       sum of the last N squares, the run at rest before t = 0 (as the simulation starts).
       ``weighted_window_max = max_k S_k`` (a ring of the last N values of ``c``).
    """

    samples: int
    sum_squares: dict[str, float]
    max_abs: dict[str, float]
    settle_index: int
    tracking_sum_squares: float | None
    weighted_sum_squares: float | None = None
    weighted_sum_fourth: float | None = None
    weighted_max_abs: float | None = None
    weighted_window_max: float | None = None

    @classmethod
    def of(cls, result, fraction: float = SETTLING_FRACTION) -> Reductions:
        """The reductions of a run that kept its samples."""
        outputs = result.plant.output_names
        series = {name: np.asarray(result.series[name], dtype=float) for name in outputs}
        magnitude = np.abs(series["sprung_acc"])
        peak = magnitude.max(initial=0.0)
        outside = np.flatnonzero(magnitude > fraction * peak) if peak > 0 else []
        tracking = result.tracking_error()
        return cls(samples=int(result.t.size),
                   sum_squares={k: float(np.sum(v**2)) for k, v in series.items()},
                   max_abs={k: float(np.max(np.abs(v), initial=0.0))
                            for k, v in series.items()},
                   settle_index=int(outside[-1]) if len(outside) else -1,
                   tracking_sum_squares=None if tracking is None
                   else float(np.sum(tracking**2)),
                   **weighted_reductions(series["sprung_acc"], result.settings.dt))


def mtvv_window_samples(dt: float) -> int:
    """``N``, the samples of the MTVV's 1 s running RMS: ``max(1, round(1 s/dt))``."""
    return max(1, round(MTVV_WINDOW / dt))


def weighted_reductions(signal, dt: float) -> dict[str, float | None]:
    """The comfort fields of :class:`Reductions` for the samples ``signal`` of z̈_s
    [m/s²] every ``dt`` s (the recurrences of the class docstring); all ``None`` when Wk
    does not exist for ``dt``."""
    keys = ("weighted_sum_squares", "weighted_sum_fourth", "weighted_max_abs",
            "weighted_window_max")
    if not weighting_available(dt):
        return dict.fromkeys(keys)
    a = wk_filter(signal, dt)
    squares = a * a
    cumulative = np.cumsum(squares)
    n = mtvv_window_samples(dt)
    window = cumulative.copy()
    window[n:] -= cumulative[:-n]
    return dict(zip(keys, (float(np.sum(squares)), float(np.sum(squares * squares)),
                           float(np.max(np.abs(a), initial=0.0)),
                           float(np.max(window, initial=0.0))), strict=True))


#: The ride-comfort metrics of ISO 2631-1 among a run's metrics (keys of ``simulate
#: --json``'s metrics), with their column headers and units in a table.
COMFORT_KEYS = {"wk_rms_sprung_acc": ("Wk RMS z̈_s", "m/s²"),
                "vdv_sprung_acc": ("VDV", "m/s^1.75"),
                "mtvv_sprung_acc": ("MTVV (1 s)", "m/s²"),
                "crest_factor_sprung_acc": ("crest factor", "1")}

#: The keys of :func:`compute_metrics`, in order.
METRIC_KEYS = ("rms_sprung_acc", "peak_sprung_acc", "settling_time", "rms_suspension_travel",
               "max_suspension_travel", "rms_dynamic_tire_load",
               "max_dynamic_tire_load_ratio", "rms_tracking_error", "wk_rms_sprung_acc",
               "vdv_sprung_acc", "mtvv_sprung_acc", "crest_factor_sprung_acc")


def compute_metrics(result) -> dict[str, float | None]:
    """The metrics of the ``simulate --json`` output.

    Keys
    ----
    rms_sprung_acc, peak_sprung_acc : m/s²
        RMS and max |z̈_s| (Table 3 reports the RMS).
    settling_time : s or None
        :func:`settling_time` of z̈_s from the road's onset, 5 % of the peak; ``None`` for
        a stationary random road (not defined) or if it has not settled.
    rms_suspension_travel, max_suspension_travel : m
        RMS and max |z_s − z_u| (Eq. 4b).
    rms_dynamic_tire_load : N
        RMS of ``c_u(ż_u − q̇) + k_u(z_u − q)``.
    max_dynamic_tire_load_ratio : 1
        max |dynamic tyre load| / static load ``(m_s + m_u)·g``.
    rms_tracking_error : m or None
        RMS of the tracked state (the sprung position z_s) sampled at the control
        instants minus ``x1r`` there (``e1`` of Eq. 5 for the paper's law);
        ``None`` if the plant tracks no state.
    wk_rms_sprung_acc : m/s² or None
        ISO 2631-1 frequency-weighted RMS (Eq. 1 of the standard) of z̈_s, weighting Wk
        (:mod:`workbench.sim.comfort`): ``sqrt(Σ a_w²/n)``. The body (sprung-mass)
        acceleration, not a seat's: no seat transmissibility, one axis (z, k = 1).
    vdv_sprung_acc : m/s^1.75 or None
        Fourth-power vibration dose value (ISO 2631-1, 6.3.2): ``(dt·Σ a_w⁴)^(1/4)``.
    mtvv_sprung_acc : m/s² or None
        Maximum transient vibration value (6.3.1): the largest 1 s running RMS of a_w
        (linear integration, the window ending at each sample, at rest before t = 0).
    crest_factor_sprung_acc : 1 or None
        ``max |a_w| / wk_rms_sprung_acc`` (6.2.1; ``None`` if the weighted RMS is 0).

    The four comfort metrics are ``None`` for ``dt >= 5 ms`` (Wk's 100 Hz edge beyond
    Nyquist: :func:`workbench.sim.comfort.weighting_available`).

    A diverged run has every metric ``None``: numbers over a run that blew up would
    only mislead.
    """
    if result.diverged:
        return dict.fromkeys(METRIC_KEYS, None)
    return metrics_from_reductions(Reductions.of(result), result.loop, result.road)


def metrics_from_reductions(reduced: Reductions, loop, road) -> dict[str, float | None]:
    """:func:`compute_metrics` of a run that did not diverge, from its :class:`Reductions`.

    ``rms = sqrt(Σy²/n)``; the settling time is ``t_k + dt − onset`` for the
    :attr:`Reductions.settle_index` ``k`` (as :func:`settling_time`), ``None`` if ``k``
    is the last sample or the road is not a transient.
    """
    n, dt = reduced.samples, loop.settings.dt
    squares, peaks = reduced.sum_squares, reduced.max_abs
    settle = None
    if road.transient:
        k = reduced.settle_index
        settle = (0.0 if k < 0 else None if k == n - 1
                  else max(0.0, float(k * dt + dt - road.onset)))
    tracking = reduced.tracking_sum_squares
    values = (math.sqrt(squares["sprung_acc"] / n), peaks["sprung_acc"], settle,
              math.sqrt(squares["suspension_travel"] / n), peaks["suspension_travel"],
              math.sqrt(squares["tire_load"] / n),
              peaks["tire_load"] / loop.plant.static_load(loop.plant_params),
              None if tracking is None else math.sqrt(tracking / n),
              *_comfort_metrics(reduced, n, dt))
    return dict(zip(METRIC_KEYS, values, strict=True))


def _comfort_metrics(reduced: Reductions, n: int, dt: float) -> tuple:
    """``(wk_rms, vdv, mtvv, crest factor)`` from the weighted reductions (or ``None``s)."""
    fields = (reduced.weighted_sum_squares, reduced.weighted_sum_fourth,
              reduced.weighted_max_abs, reduced.weighted_window_max)
    if any(v is None for v in fields) or n == 0:
        return (None,) * 4
    squares, fourth, peak, window = fields
    weighted = math.sqrt(squares / n)
    return (weighted, (dt * fourth) ** 0.25,
            math.sqrt(max(window, 0.0) / mtvv_window_samples(dt)),
            peak / weighted if weighted > 0 else None)


def comfort(metrics: dict, duration: float) -> dict | None:
    """The comfort reaction of ISO 2631-1 Annex C.2.3 for ``metrics`` (of
    :func:`compute_metrics`) of a run of ``duration`` [s], or ``None`` without a weighted
    RMS.

    Returns ``{"label", "labels", "rms_bands", "basic_method_sufficient", "mtvv_ratio",
    "vdv_ratio", "reason", "wk_rms_sprung_acc", "basis"}``:

    * ``rms_bands``: every band the weighted RMS falls in (the standard's bands overlap);
    * ``mtvv_ratio`` = MTVV/a_w and ``vdv_ratio`` = VDV/(a_w·T^¼) with ``T = duration``,
      and ``basic_method_sufficient`` by their limits 1.5 and 1.75 (ISO 2631-1, 6.3.3;
      :func:`workbench.sim.comfort.basic_method_check`);
    * ``labels`` = ``rms_bands`` and ``label`` joins them with " / " when the basic method
      is sufficient; otherwise the band is **withheld** — ``labels`` is empty and
      ``label`` is :data:`~workbench.sim.comfort.TRANSIENT_LABEL` (a transient's RMS falls
      with the length of the run, its VDV and MTVV do not: rate it by those), and
      ``reason`` says which ratio exceeds which limit.

    Kept apart from the metrics (a string among them would be NaN in a sweep's Dataset).
    """
    value = metrics.get("wk_rms_sprung_acc")
    if value is None:
        return None
    bands = comfort_labels(value)
    check = basic_method_check(value, metrics["mtvv_sprung_acc"], metrics["vdv_sprung_acc"],
                               duration)
    sufficient = check["basic_method_sufficient"]
    return {"label": " / ".join(bands) if sufficient else TRANSIENT_LABEL,
            "labels": bands if sufficient else [], "rms_bands": bands, **check,
            "wk_rms_sprung_acc": value,
            "basis": "ISO 2631-1:1997 Annex C.2.3 (public transport comfort), applied to "
                     "the Wk-weighted RMS of the sprung-mass acceleration (body, one axis; "
                     "no seat), only where the basic method is sufficient (6.3.3: "
                     "MTVV/a_w <= 1.5 and VDV/(a_w·T^¼) <= 1.75)"}


def check_constraints(result) -> dict[str, bool]:
    """The constraints of Eq. 4 over the whole run.

    * ``tire_load`` (Eq. 4a): |dynamic tyre load| ≤ the plant's static load
      ``(m_s + m_u)·g`` (the wheel keeps contact);
    * ``suspension_travel`` (Eq. 4b): ``|z_s − z_u| <= z_max``, the plant's working space.

    The limits are the plant's, for every controller alike. (Until the controllers became
    plug-ins the tyre limit used the lightest sprung mass the adaptive law allows,
    ``1/θ_max``: a property of one controller, not of the car.) A diverged run
    satisfies neither.
    """
    if result.diverged:
        return {"tire_load": False, "suspension_travel": False}
    return constraints_from_reductions(Reductions.of(result), result.loop)


def constraints_from_reductions(reduced: Reductions, loop) -> dict[str, bool]:
    """:func:`check_constraints` of a run that did not diverge, from its reductions."""
    limit = loop.plant.travel_limit
    vehicle = loop.plant_params
    return {
        "tire_load": bool(reduced.max_abs["tire_load"] <= loop.plant.static_load(vehicle)),
        "suspension_travel": bool(limit is None
                                  or reduced.max_abs["suspension_travel"] <= limit(vehicle)),
    }
