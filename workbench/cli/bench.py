"""``workbench bench``: the speed of the backends, a hand-written C loop, solve_ivp and
the embedded controller step (:mod:`workbench.benchmark.kernels`); or of sweeps
(``--sweep``), or of whole commands (``--startup``, :mod:`workbench.benchmark.startup`)."""

from __future__ import annotations

import sys

from workbench.cli.option_types import MAX_REPEAT, integer
from workbench.cli.parameter_options import add_parameter_options, closed_loop
from workbench.cli.run_options import add_controller_options
from workbench.core.json_output import dumps

__all__ = ["HELP", "configure", "run"]

HELP = ("speed of the backends, a hand-written C loop, solve_ivp and the embedded "
        "controller step")


def configure(parser, plugins=()) -> None:
    """The options of ``bench``; ``plugins``: plug-in controllers whose parameters become
    flags."""
    parser.add_argument("--repeat", type=integer("repeat", 1, MAX_REPEAT), default=None,
                        help="runs per compiled backend (median; default 20, python: 5); "
                        "with --startup the runs of each command (default 7)")
    parser.add_argument("--sweep", action="store_true", help="instead: sweeps of 1,000 and "
                        "10,000 bump runs against as many single compiled runs")
    parser.add_argument("--startup", action="store_true", help="instead: whole commands "
                        "(--version, --help, simulate --backend c, margin) in new "
                        "processes, warm caches, beside the floor python -c 'import numpy'; "
                        "and the exact delay margin at new numbers in process")
    add_controller_options(parser)
    parser.add_argument("--json", action="store_true", help="JSON on stdout")
    add_parameter_options(parser, plugins)


def run(args) -> int:
    """Run ``bench``; the exit status."""
    from workbench.benchmark.kernels import format_benchmark, run_benchmark
    progress = not args.json and sys.stderr.isatty()
    if args.startup:
        from workbench.benchmark.startup import format_startup, startup_benchmark
        doc = startup_benchmark(repeat=args.repeat or 7, progress=progress)
        _print(args, doc, format_startup)
        return 0
    if args.sweep:
        from workbench.core.extras import require
        require("sweep", "bench --sweep")
        from workbench.benchmark.kernels import format_sweep_benchmark, sweep_benchmark
        doc = sweep_benchmark(progress=progress)
        _print(args, doc, format_sweep_benchmark)
        return 0
    loop = closed_loop(args)
    doc = run_benchmark(repeat=args.repeat or 20, progress=progress, loop=loop)
    _print(args, doc, format_benchmark)
    return 0


def _print(args, doc: dict, format_text) -> None:
    """``doc`` as JSON (``--json``) or as ``format_text`` writes it."""
    print(dumps(doc, indent=2) if args.json else format_text(doc), end="")
    if args.json:
        print()
