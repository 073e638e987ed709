"""``workbench baselines``: the search of the baselines' defaults by their criterion
(:func:`workbench.explore.baselines.baseline_study`; the defaults in the code came from
it), as text or JSON."""

from __future__ import annotations

import sys

from workbench.core.json_output import dumps

__all__ = ["HELP", "configure", "run"]

HELP = ("search the baselines' defaults again by their criterion (minutes; the defaults in "
        "the code came from this)")


def configure(parser, plugins=()) -> None:
    """The options of ``baselines`` (``plugins``: unused, it has no parameter flags)."""
    parser.add_argument("--backend", default=None, choices=["python", "casadi", "c"],
                        help="simulation backend (default c if a C compiler is installed)")
    parser.add_argument("--json", action="store_true", help="JSON on stdout")


def run(args) -> int:
    """Run ``baselines``; the exit status."""
    from workbench.explore.baselines import CRITERION, baseline_study
    from workbench.explore.compare import default_backend
    backend = args.backend or default_backend()
    print(f"searching the baselines' defaults ({CRITERION}); about 80 simulations with the "
          f"{backend} backend", file=sys.stderr)
    doc = baseline_study(backend=backend)
    if args.json:
        print(dumps(doc, indent=2))
        return 0
    print(f"Criterion: {doc['criterion']}.")
    for name in ("skyhook", "lqr"):
        found = doc[name]
        print(f"  {name}: {found['parameter']} = {found['value']:g} (optimum before rounding "
              f"{found['optimum']:.6g}; comfort monotone: {found['comfort_monotone']}, "
              f"travel binding: {found['travel_binding']})")
    for c, m in doc["margins"].items():
        print(f"  delay margin {c}: {m['delay_margin']:.4g} s")
    return 0
