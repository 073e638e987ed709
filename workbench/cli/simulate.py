"""``workbench simulate``: one time-domain run (:func:`workbench.simulate`), its metrics,
comfort band and constraints as text or JSON, optionally the time series as a file."""

from __future__ import annotations

import statistics
import sys

from workbench.cli.option_types import MAX_REPEAT, integer
from workbench.cli.parameter_options import add_parameter_options, closed_loop
from workbench.cli.run_options import add_controller_options, add_run_options
from workbench.core.json_output import dumps

__all__ = ["HELP", "configure", "run"]

HELP = "one time-domain run"


def configure(parser, plugins=()) -> None:
    """The options of ``simulate``; ``plugins``: plug-in controllers whose parameters
    become flags."""
    add_controller_options(parser)
    add_run_options(parser)
    parser.add_argument("--reference", help="x1r(t) [m], an expression in t: numbers, t, pi, "
                        "+ - * / ^, sin cos tan exp log sqrt tanh abs min max (default 0)")
    parser.add_argument("--repeat", type=integer("repeat", 1, MAX_REPEAT), default=1,
                        help="run N times; report the median wall time per run")
    parser.add_argument("--json", action="store_true", help="JSON on stdout")
    parser.add_argument("--out", metavar="FILE", help="also write the time series (t, "
                        "states, q, u, u_applied, the controller's signals, the outputs): "
                        "FILE.csv (header 'name [unit]') or FILE.nc (NetCDF, units as "
                        "attributes)")
    add_parameter_options(parser, plugins)


def run(args) -> int:
    """Run ``simulate``; the exit status."""
    import workbench as wb
    from workbench.sim.metrics import comfort
    loop = closed_loop(args, road_name=args.road)
    settings = loop.settings
    from workbench.roads.profiles import make_road
    road = make_road(args.road, args.speed, args.seed, duration=settings.duration)
    if args.out is not None:  # a bad suffix, target or directory: refused before the work
        from workbench.explore.exports import check_output_file
        check_output_file(args.out, "out", (".csv", ".nc"), "the time-series file")
    walls = []
    result = None
    for _ in range(args.repeat):
        result = wb.simulate(loop, road, backend=args.backend, reference=args.reference)
        walls.append(result.wall_seconds)
    warnings = result.warnings()
    if not result.diverged:  # null comfort metrics say why
        from workbench.sim.comfort import weighting_unavailable_reason
        reason = weighting_unavailable_reason(settings.dt)
        if reason:
            warnings = [*warnings, reason]
    out = {
        "controller": args.controller, "plant": loop.plant.name, "road": args.road,
        "backend": args.backend,
        "parameters": result.parameters(),
        "metrics": result.metrics(),
        "comfort": None,
        "constraints": result.constraints(),
        "warnings": warnings,
        "diverged": result.diverged, "diverged_at": result.diverged_at,
        "wall_seconds_per_run": statistics.median(walls),
        "repeat": args.repeat,
        "road_details": road.to_dict(),
        "reference": args.reference or "0",
        "steps": int(result.t.size),
    }
    out["comfort"] = comfort(out["metrics"], settings.duration)
    if args.out is not None:
        from workbench.explore.exports import write_time_series
        write_time_series(args.out, result, {
            "controller": args.controller, "plant": loop.plant.name, "road": args.road,
            "backend": args.backend, "parameters": out["parameters"],
            "metrics": out["metrics"], "diverged": result.diverged}, name="out")
        print(f"wrote {result.t.size} samples to {args.out}", file=sys.stderr)
    if args.json:
        print(dumps(out, indent=2))
        return 0
    _print_text(args, loop, result, out)
    return 0


def _print_text(args, loop, result, out: dict) -> None:
    """The run as text: warnings on stderr, the metrics, comfort and constraints."""
    settings = loop.settings
    for warning in out["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"{result.controller.label} on {args.road}, {loop.plant.label} "
          f"({settings.duration:g} s, dt {settings.dt:g} s, tau {settings.tau:g} s, "
          f"backend {args.backend})")
    if result.diverged:
        print(f"  DIVERGED at t = {result.diverged_at:.4f} s")
    for key, value in out["metrics"].items():
        print(f"  {key:30s} {'n/a' if value is None else f'{value:.6g}'}")
    if out["comfort"] is not None:
        band = out["comfort"]
        print(f"  comfort (ISO 2631-1 C.2.3)     {band['label']}")
        if not band["basic_method_sufficient"]:
            print(f"    {band['reason']} (the band of the RMS alone, withheld: "
                  f"{' / '.join(band['rms_bands'])})")
    for key, ok in out["constraints"].items():
        print(f"  constraint {key:19s} {'satisfied' if ok else 'VIOLATED'}")
    print(f"  wall time per run {out['wall_seconds_per_run']:.4f} s "
          f"(median of {args.repeat})")
