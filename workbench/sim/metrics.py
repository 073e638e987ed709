"""Performance metrics and the constraints of Eq. 4 for a simulation result.

All RMS values are over the samples ``t = 0, dt, …, T − dt`` (the discrete-time contract).
They use the plant's named outputs (``sprung_acc``, ``suspension_travel``, ``tire_load``)
and its static load, never a controller's signals: every controller is measured alike.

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

__all__ = [
    "METRIC_KEYS",
    "SETTLING_FRACTION",
    "Reductions",
    "check_constraints",
    "compute_metrics",
    "constraints_from_reductions",
    "delay_mismatch_acceleration",
    "metrics_from_reductions",
    "rms",
    "settling_time",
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
    """

    samples: int
    sum_squares: dict[str, float]
    max_abs: dict[str, float]
    settle_index: int
    tracking_sum_squares: float | None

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
                   else float(np.sum(tracking**2)))


#: The keys of :func:`compute_metrics`, in order.
METRIC_KEYS = ("rms_sprung_acc", "peak_sprung_acc", "settling_time", "rms_suspension_travel",
               "max_suspension_travel", "rms_dynamic_tire_load",
               "max_dynamic_tire_load_ratio", "rms_tracking_error")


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
              None if tracking is None else math.sqrt(tracking / n))
    return dict(zip(METRIC_KEYS, values, strict=True))


def delay_mismatch_acceleration(result) -> np.ndarray:
    """The part of z̈_s that a delayed force cancellation leaves: ``θ·[f(t) − f(t − τ)]``.

    For the paper's law (Eq. 12 makes ``u = −f + W/θ̂``) on the paper's quarter car the
    plant receives ``u(t − τ)``, so by Eq. 2b
    ``z̈_s = θ·[f(t) − f(t − τ)] + θ·W(t − τ)/θ̂(t − τ)`` (under the hold, ``t − τ`` means
    the start of the control period whose command is arriving): the first term is what no
    definition of ``e2`` can reach, since ``f(t)`` is driven by the road through the
    suspension deflection. Zero before ``t = τ`` (no command has arrived) and for a
    passive law. ``f`` is the quarter car's suspension force (below Eq. 2) with the
    run's vehicle numbers.
    """
    if result.loop.law.is_passive:
        return np.zeros_like(result.t)
    import sympy as sp

    from workbench.models.quarter_car import STATES, suspension_force_f, vehicle_values
    from workbench.sim.lowering import exact_values
    values = exact_values(vehicle_values(result.vehicle))
    force = sp.lambdify(STATES, suspension_force_f().xreplace(values), modules="numpy")
    f = force(result.z_s, result.zdot_s, result.z_u, result.zdot_u)
    # The force held during sample j was commanded at the start of control period
    # (j // per) − d, from the state sampled there.
    per = result.settings.steps_per_control
    source = (np.arange(f.size) // per - result.loop.delay_steps) * per
    arrived = source >= 0
    out = np.zeros_like(f)
    out[arrived] = result.vehicle.theta * (f[arrived] - f[source[arrived]])
    return out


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
