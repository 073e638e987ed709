"""``workbench sweep``: many runs over a grid, a list or random samples of any parameters
(:func:`workbench.explore.sweep.run_sweep` of a :class:`workbench.SweepSpec`), an xarray
Dataset in a NetCDF file (dask: local processes, or an existing cluster), with a summary
as text or JSON."""

from __future__ import annotations

import math
import sys
from dataclasses import fields
from pathlib import Path

from workbench.cli.option_types import MAX_SEED, integer, max_workers, real
from workbench.cli.parameter_options import add_parameter_options, parameter_owners, plugins_named
from workbench.controllers.registry import get_controller
from workbench.core.json_output import dumps
from workbench.core.params import SimulationSettings
from workbench.models.registry import PLANTS
from workbench.roads.catalog import DEFAULT_ISO_DURATION, ROAD_NAMES

__all__ = ["HELP", "configure", "run"]

HELP = ("many runs over a grid of any parameters: an xarray Dataset in a NetCDF file (dask: "
        "local, or --scheduler)")

#: The options that say how a sweep runs, not what it computes, and how many values each
#: takes: left out of the command recorded in the file, so that a resumed sweep writes the
#: file an uninterrupted one would.
_HOW_IT_RUNS = {"--resume": 0, "--workers": 1, "--scheduler": 1}


def configure(parser, plugins=()) -> None:
    """The options of ``sweep``; ``plugins``: plug-in controllers whose parameters become
    flags."""
    parser.add_argument("--controller", default="adaptive", help="controllers, "
                        "comma-separated (built-in names or PATH.py:NAME; a dimension)")
    parser.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    parser.add_argument("--road", default="bump", help="road (bump, iso-a … iso-h)")
    parser.add_argument("--speed", type=real("speed"),
                        help="vehicle speed on iso-* roads [m/s]")
    parser.add_argument("--backend", default="c", choices=["python", "casadi", "c"],
                        help="simulation backend (default c)")
    parser.add_argument("--grid", action="append", metavar="NAME=START:STOP:NUM",
                        help="an axis of NUM values from START to STOP "
                        "(NAME=log:START:STOP:NUM for log spacing); repeatable")
    parser.add_argument("--values", action="append", metavar="NAME=X,Y,…",
                        help="an axis of the values given; repeatable")
    parser.add_argument("--random", action="append", metavar="NAME=LO:HI",
                        help="a parameter sampled in [LO, HI] along the dimension 'sample'; "
                        "repeatable")
    parser.add_argument("--samples", type=integer("samples", 1),
                        help="number of random samples")
    parser.add_argument("--sampler", default="sobol", choices=["sobol", "lhs"],
                        help="scipy.stats.qmc sampler (default sobol)")
    parser.add_argument("--sample-seed", type=integer("sample_seed", 0, MAX_SEED),
                        help="seed of the sampler (default 0)")
    parser.add_argument("--seed", type=integer("seed", 0, MAX_SEED), help="seed of an iso-* "
                        "road, as in simulate (a dimension 'seed' of one value)")
    parser.add_argument("--seeds", help="road seeds A:B (A <= seed < B) or A,B,…: a "
                        "dimension (a negative start: --seeds=-1:3)")
    parser.add_argument("--reference", help="x1r(t) [m] of every run, as in simulate (an "
                        "expression in t; default 0)")
    parser.add_argument("--tau", type=real("tau"), help="actuator delay [s] (default 0.01)")
    parser.add_argument("--dt", type=real("dt"), help="RK4 step [s] (default 1e-4)")
    parser.add_argument("--control-period", type=real("control_period"),
                        help="controller period [s] (default dt)")
    parser.add_argument("--duration", type=real("duration"), help="horizon [s] (default 5 "
                        f"for the bump, {DEFAULT_ISO_DURATION:g} for iso-* roads)")
    parser.add_argument("--out", required=True,
                        help="NetCDF file to write (whole, at the end)")
    parser.add_argument("--csv", help="also write the long table (one row per run) as CSV")
    parser.add_argument("--resume", action="store_true", help="finish an interrupted sweep "
                        "with the same arguments (its OUT.partial/ directory)")
    parser.add_argument("--scheduler", help="address of an existing dask.distributed "
                        "scheduler, tcp://HOST:PORT (default: a local cluster, no server)")
    parser.add_argument("--workers", type=integer("workers", 1, max_workers),
                        help="local workers (default: cores)")
    parser.add_argument("--json", action="store_true", help="a JSON summary on stdout")
    add_parameter_options(parser, plugins)


def run(args) -> int:
    """Run ``sweep``; the exit status."""
    from workbench.explore.exports import check_suffix
    from workbench.explore.sweep import SweepSpec, parse_axis, parse_random, parse_seeds, run_sweep
    check_suffix(args.out, "out", (".nc",), "the sweep's file")  # its target: run_sweep's
    if args.csv is not None:
        check_suffix(args.csv, "csv", (".csv",), "the table")
    names = tuple(n for n in args.controller.split(",") if n)
    for name in names:
        get_controller(name)  # a bad name: one error line before any work
    if args.road not in ROAD_NAMES:
        raise ValueError(f"road must be one of {', '.join(ROAD_NAMES)} (got {args.road!r})")
    fixed = _fixed(args)
    axes = tuple(parse_axis("grid", g) for g in args.grid or ()) + \
        tuple(parse_axis("values", v) for v in args.values or ())
    random = tuple(parse_random(r) for r in args.random or ())
    if random and args.samples is None:
        raise ValueError("samples: --random needs --samples N (an integer >= 1)")
    if args.seed is not None and args.seeds:
        raise ValueError("seed: give a road seed (--seed) or a seed axis (--seeds), not both")
    seeds = parse_seeds(args.seeds) if args.seeds else (
        (args.seed,) if args.seed is not None else ())
    spec = SweepSpec(controllers=names, plant=args.plant, road=args.road,
                     backend=args.backend, axes=axes, random=random,
                     samples=args.samples or 0, sampler=args.sampler,
                     sample_seed=args.sample_seed or 0, seeds=seeds, fixed=fixed,
                     reference=args.reference or "")

    def announce(count: int) -> None:  # once run_sweep's checks have all passed
        sizes = " × ".join(f"{k} {n}" for k, n in spec.sizes().items())
        print(f"sweep: {count} runs ({sizes}), backend {args.backend}", file=sys.stderr)

    dataset = run_sweep(spec, Path(args.out), csv=Path(args.csv) if args.csv else None,
                        resume=args.resume, scheduler=args.scheduler, workers=args.workers,
                        progress=not args.json and sys.stderr.isatty(),
                        command="workbench " + " ".join(_defining_words(args.argv)),
                        announce=announce)
    count = math.prod(int(v) for v in dataset.sizes.values())
    summary = {"out": str(args.out), "csv": args.csv, "runs": count,
               "dims": {k: int(v) for k, v in dataset.sizes.items()},
               "diverged": int(dataset["diverged"].sum()),
               "seconds": float(dataset.attrs["seconds"])}
    if args.json:
        print(dumps(summary, indent=2))
        return 0
    print(f"wrote {args.out}: {count} runs, dims {summary['dims']}, {summary['diverged']} "
          f"diverged, {summary['seconds']:.1f} s")
    return 0


def _fixed(args) -> dict:
    """The settings, parameters and speed given once for every run (``SweepSpec.fixed``)."""
    fixed = {f.name: getattr(args, f.name) for f in fields(SimulationSettings)
             if getattr(args, f.name, None) is not None}
    for name in parameter_owners(plugins_named(args.argv)):
        if getattr(args, name, None) is not None:
            fixed[name] = getattr(args, name)
    if args.speed is not None:
        fixed["speed"] = args.speed
    return fixed


def _defining_words(argv: list[str]) -> list[str]:
    """``argv`` without the options of :data:`_HOW_IT_RUNS` (and their values): the
    command as it defines the results."""
    shown, skip = [], 0
    for word in argv:
        option = word.split("=", 1)[0]
        if skip:
            skip -= 1
        elif option in _HOW_IT_RUNS:
            skip = _HOW_IT_RUNS[option] if "=" not in word else 0
        else:
            shown.append(word)
    return shown
