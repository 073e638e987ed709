"""The evidence behind the values the paper leaves out: ``c_s``, the C road's speed and duration.

* :func:`damping_digit_study` — Table 1 lost the first digit of ``c_s`` ("?,000 N·s/m").
  The passive bump run has no other unknown, so the digit is the one whose passive RMS
  sprung acceleration matches Table 3 (0.7868 m/s²).
* :func:`iso_speed_for_passive_rms` — the paper gives no speed for its class C road. For
  ``w = 2`` the road's temporal PSD grows linearly with the speed, so the expected passive
  RMS acceleration grows like ``√v``; the speed at which the linearised passive car's
  expected RMS equals Table 3's 1.1139 m/s² follows from one frequency-domain integral, with
  no simulation and no choice of seed.
* :func:`iso_duration_spread` — how much the passive RMS on a class C road varies between
  seeds for a given duration (the basis of :data:`workbench.roads.profiles.DEFAULT_ISO_DURATION`).

Examples
--------
>>> round(expected_passive_rms_acc(IsoRoad(speed=19.0)), 3)
1.111
"""

from __future__ import annotations

import numpy as np
from scipy import integrate, optimize

from workbench.core.params import SimulationSettings
from workbench.models.quarter_car import quarter_car
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.paper.published import TABLE3
from workbench.roads.profiles import DEFAULT_ISO_DURATION, IsoRoad

__all__ = [
    "damping_digit_study",
    "expected_passive_rms_acc",
    "iso_duration_spread",
    "iso_speed_for_passive_rms",
    "passive_acc_response",
]


def damping_digit_study(digits=range(1, 10), plant_params: QuarterCarParameters | None = None,
                        ) -> dict[float, float]:
    """Passive bump RMS sprung acceleration [m/s²] for ``c_s = digit·1000`` N·s/m.

    Compare with Table 3's passive bump value (:data:`workbench.paper.published.TABLE3`).
    """
    from workbench.sim.simulation import simulate
    plant_params = plant_params or QuarterCarParameters()
    out = {}
    for digit in digits:
        result = simulate("passive", "bump", plant_params=plant_params.replace(c_s=1000.0 * digit))
        out[1000.0 * digit] = result.metrics()["rms_sprung_acc"]
    return out


def passive_acc_response(plant_params: QuarterCarParameters,
                         frequency_hz: np.ndarray) -> np.ndarray:
    """|z̈_s / q| of the passive car linearised at rest, at ``frequency_hz``.

    From the Jacobians of :func:`workbench.models.quarter_car.plant_rhs` (u = 0): with
    ``ẋ = A x + b_q q + b_q̇ q̇``, ``z̈_s = A[1]·x`` and ``Q(s) = (b_q + s·b_q̇)``,
    ``H(s) = A[1]·(sI − A)⁻¹·Q(s)``.
    """
    lin = quarter_car().linearization(plant_params)  # u = 0: the passive car
    a, b_q, b_qd = lin["a"], lin["e_q"], lin["e_qd"]
    s = 2j * np.pi * np.asarray(frequency_hz, dtype=float)
    identity = np.eye(4)
    out = np.empty(s.shape, dtype=complex)
    for i, si in np.ndenumerate(s):
        out[i] = a[1] @ np.linalg.solve(si * identity - a, b_q + si * b_qd)
    return np.abs(out)


def expected_passive_rms_acc(road: IsoRoad,
                             plant_params: QuarterCarParameters | None = None) -> float:
    """Expected RMS z̈_s [m/s²] of the linearised passive car on ``road``.

    ``σ² = ∫ |H(j2πf)|² G(f) df`` over the road's band ``[n_min·v, n_max·v]``, with the
    one-sided temporal PSD ``G`` of :meth:`workbench.roads.profiles.IsoRoad.temporal_psd`.
    """
    plant_params = plant_params or QuarterCarParameters()
    f_lo, f_hi = road.n_min * road.speed, road.n_max * road.speed
    f = np.geomspace(f_lo, f_hi, 4001)
    integrand = passive_acc_response(plant_params, f) ** 2 * road.temporal_psd(f)
    return float(np.sqrt(integrate.simpson(integrand, x=f)))


def iso_speed_for_passive_rms(target: float = TABLE3["iso-c"]["passive"],
                              road_class: str = "C",
                              plant_params: QuarterCarParameters | None = None) -> float:
    """Speed v [m/s] at which :func:`expected_passive_rms_acc` equals ``target`` [m/s²]."""
    def gap(speed):
        road = IsoRoad(road_class=road_class, speed=speed, period=10.0)
        return expected_passive_rms_acc(road, plant_params) - target
    return float(optimize.brentq(gap, 0.5, 100.0, xtol=1e-6))


def iso_duration_spread(durations=(5.0, 10.0, 20.0, 40.0), seeds=range(1, 11),
                        road_class: str = "C", speed: float | None = None,
                        ) -> dict[float, tuple[float, float]]:
    """Mean and relative standard deviation between seeds of the passive RMS z̈_s.

    Returns ``{duration: (mean m/s², std/mean)}``. This measures how much a run's RMS
    depends on the realisation; it does not pick a seed.
    """
    from workbench.sim.simulation import simulate
    out = {}
    for duration in durations:
        values = []
        for seed in seeds:
            road = IsoRoad(road_class=road_class, seed=seed,
                           **({} if speed is None else {"speed": speed}))
            result = simulate("passive", road, settings=SimulationSettings(duration=duration))
            values.append(result.metrics()["rms_sprung_acc"])
        values = np.array(values)
        out[duration] = (float(values.mean()), float(values.std(ddof=1) / values.mean()))
    return out


if __name__ == "__main__":  # pragma: no cover - a report for people
    print("c_s study (passive bump RMS z̈_s, Table 3:", TABLE3["bump"]["passive"], "m/s²)")
    for c, value in damping_digit_study().items():
        print(f"  c_s = {c:6.0f} N·s/m  ->  {value:.4f} m/s²")
    print(f"speed for the passive C-road RMS: {iso_speed_for_passive_rms():.3f} m/s")
    print(f"spread between seeds (default duration {DEFAULT_ISO_DURATION} s):")
    for duration, (mean, cv) in iso_duration_spread().items():
        print(f"  T = {duration:5.1f} s: mean {mean:.4f} m/s², seed-to-seed std {100 * cv:.2f} %")
