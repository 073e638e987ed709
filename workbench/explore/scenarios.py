"""The standard scenarios: the two roads every comparison runs on, with their settings.

They are the roads of the paper's Table 3 (the bump of Eq. 20 over 5 s; an ISO 8608
class C road at the default speed and seed), the workbench's defaults for comparing
controllers (``compare``, the baselines' search, calibrate's fit).

Examples
--------
>>> sorted(scenarios())
['bump', 'iso-c']
>>> scenarios()["bump"][1].duration
5.0
"""

from __future__ import annotations

from workbench.core.params import SimulationSettings
from workbench.roads.catalog import BUMP_DURATION, DEFAULT_ISO_DURATION

__all__ = ["ROAD_LABELS", "scenarios"]

#: The scenarios' roads by name, as a table labels them (Table 3's columns).
ROAD_LABELS = {"bump": "Bump road", "iso-c": "C level road"}


def scenarios(iso_duration: float = DEFAULT_ISO_DURATION,
              bump_duration: float = BUMP_DURATION) -> dict:
    """The two roads with their settings, ``{name: (road, settings)}``: the bump over
    ``bump_duration`` (default :data:`~workbench.roads.catalog.BUMP_DURATION`), the C road
    at the default speed and seed over ``iso_duration`` (default
    :data:`~workbench.roads.catalog.DEFAULT_ISO_DURATION`)."""
    from workbench.roads.profiles import Bump, IsoRoad
    return {"bump": (Bump(), SimulationSettings(duration=bump_duration)),
            "iso-c": (IsoRoad("C"), SimulationSettings(duration=iso_duration))}
