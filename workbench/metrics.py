"""Performance metrics and the constraints of Eq. 4 for a simulation result.

All RMS values are over the samples ``t = 0, dt, …, T − dt`` (README, "The discrete-time contract").

Examples
--------
>>> import numpy as np
>>> rms(np.array([3.0, -3.0, 3.0, -3.0]))
3.0
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "SETTLING_FRACTION",
    "check_constraints",
    "compute_metrics",
    "delay_mismatch_acceleration",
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
    rms_tracking_error : m
        RMS of ``e1 = z_s − x1r`` (Eq. 5).

    A diverged run has every metric ``None``: numbers over a run that blew up would
    only mislead.
    """
    keys = ("rms_sprung_acc", "peak_sprung_acc", "settling_time", "rms_suspension_travel",
            "max_suspension_travel", "rms_dynamic_tire_load", "max_dynamic_tire_load_ratio",
            "rms_tracking_error")
    if result.diverged:
        return dict.fromkeys(keys, None)
    travel = result.suspension_travel
    settle = (settling_time(result.t, result.sprung_acc, result.road.onset)
              if result.road.transient else None)
    values = (rms(result.sprung_acc), float(np.max(np.abs(result.sprung_acc))), settle,
              rms(travel), float(np.max(np.abs(travel))), rms(result.tire_load),
              float(np.max(np.abs(result.tire_load))) / result.vehicle.static_tire_load,
              rms(result.e1))
    return dict(zip(keys, values, strict=True))


def delay_mismatch_acceleration(result) -> np.ndarray:
    """The part of z̈_s that the delayed force cancellation leaves: ``θ·[f(t) − f(t − τ)]``.

    The plant receives ``u(t − τ)`` and Eq. 12 makes ``u = −f + W/θ̂``, so by Eq. 2b
    ``z̈_s = θ·[f(t) − f(t − τ)] + θ·W(t − τ)/θ̂(t − τ)`` (under the hold, ``t − τ`` means
    the start of the control period whose command is arriving): the first term is what no
    definition of ``e2`` can reach, since ``f(t)`` is driven by the road through the
    suspension deflection. Zero before ``t = τ`` (no command has arrived) and for the
    passive car.
    """
    if not result.controller.active:
        return np.zeros_like(result.t)
    from workbench.lowering import suspension_force_function
    from workbench.params import delay_steps
    f = suspension_force_function(result.vehicle)(result.z_s, result.zdot_s, result.z_u,
                                                 result.zdot_u)
    # The force held during sample j was commanded at the start of control period
    # (j // per) − d, from the state sampled there.
    per = result.settings.steps_per_control
    source = (np.arange(f.size) // per - delay_steps(result.settings)) * per
    arrived = source >= 0
    out = np.zeros_like(f)
    out[arrived] = result.vehicle.theta * (f[arrived] - f[source[arrived]])
    return out


def check_constraints(result) -> dict[str, bool]:
    """The constraints of Eq. 4 over the whole run.

    * ``tire_load`` (Eq. 4a): ``|c_u(ż_u − q̇) + k_u(z_u − q)| <= (m_s,min + m_u)·g``, with
      ``m_s,min = 1/θ_max``, the lightest sprung mass the controller allows for.
    * ``suspension_travel`` (Eq. 4b): ``|z_s − z_u| <= z_max``.

    A diverged run satisfies neither.
    """
    if result.diverged:
        return {"tire_load": False, "suspension_travel": False}
    vehicle = result.vehicle
    tire_limit = (1.0 / result.gains.theta_max + vehicle.m_u) * vehicle.g
    return {
        "tire_load": bool(np.max(np.abs(result.tire_load)) <= tire_limit),
        "suspension_travel": bool(np.max(np.abs(result.suspension_travel)) <= vehicle.z_max),
    }
