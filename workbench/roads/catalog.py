"""The roads by name and their defaults: what a command line and a sweep need to know of
the roads before any road is made (no numpy, no sympy).

Examples
--------
>>> ROAD_NAMES[:2]
('bump', 'iso-a')
>>> default_duration("bump"), default_duration("iso-c")
(5.0, 20.0)
"""

from __future__ import annotations

from workbench.core.params import SimulationSettings

__all__ = ["BUMP_DURATION", "DEFAULT_ISO_DURATION", "DEFAULT_ISO_PERIOD", "DEFAULT_ISO_SPEED",
           "ISO_CLASSES", "ROAD_NAMES", "default_duration"]

#: Geometric-mean displacement PSD ``Gd(n0)`` [m³] of the ISO 8608 classes, n0 = 0.1 c/m.
ISO_CLASSES: dict[str, float] = {c: 16e-6 * 4.0**i for i, c in enumerate("ABCDEFGH")}
#: Accepted road names.
ROAD_NAMES = ("bump", *(f"iso-{c.lower()}" for c in ISO_CLASSES))

#: Vehicle speed [m/s] on ISO roads when none is given (C road of Table 3). The paper does
#: not state it: it is the speed at which the linearised passive car's expected RMS sprung
#: acceleration on a class C road equals Table 3's passive value, 1.1139 m/s²
#: (computed by :func:`workbench.paper.omitted_values.iso_speed_for_passive_rms`: 19.08 m/s;
#: rounded to the nearest whole m/s, 19 m/s = 68.4 km/h, checked by
#: ``tests/test_omitted_values.py``).
DEFAULT_ISO_SPEED = 19.0
#: Duration [s] of an ISO road run when none is given (not stated in the paper): the
#: shortest of 5, 10, 20, 40 s at which the passive RMS sprung acceleration varies by less
#: than 5 % between seeds (measured at 19 m/s over seeds 1-10: 13.8 %, 7.3 %, 4.1 %,
#: 3.3 %, by :func:`workbench.paper.omitted_values.iso_duration_spread`).
DEFAULT_ISO_DURATION = 20.0
#: Shortest period [s] of an ISO realisation (frequency resolution 0.01 Hz); longer runs
#: get a longer period (:func:`iso_period`), so that no run sees the road repeat.
DEFAULT_ISO_PERIOD = 100.0
#: Duration [s] of a bump run when none is given: Table 3's bump runs (Eq. 20: the bump
#: from 1 s to 1.25 s, then the car settles) — the default horizon of a run, one number.
BUMP_DURATION = SimulationSettings.duration


def default_duration(road: str) -> float:
    """The horizon [s] of a run on the road called ``road`` when none is given: one rule
    for every command and the library (:data:`BUMP_DURATION` for the bump,
    :data:`DEFAULT_ISO_DURATION` for the ISO roads)."""
    return BUMP_DURATION if road == "bump" else DEFAULT_ISO_DURATION
