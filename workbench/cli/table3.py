"""``workbench table3``: the paper's Table 3 beside the workbench's
(:func:`workbench.paper.table3.compute_table3`), as Markdown or JSON, optionally CSV."""

from __future__ import annotations

import sys

from workbench.cli.parameter_options import add_parameter_options, closed_loop
from workbench.core.json_output import dumps

__all__ = ["HELP", "configure", "run"]

HELP = "the paper's Table 3 beside the workbench's"


def configure(parser, plugins=()) -> None:
    """The options of ``table3``; ``plugins``: plug-in controllers whose parameters
    become flags."""
    parser.add_argument("--backend", default="python", choices=["python", "casadi", "c"])
    parser.add_argument("--json", action="store_true", help="JSON on stdout")
    parser.add_argument("--csv", metavar="FILE.csv", help="also write the cells (with the "
                        "ISO 2631-1 comfort metrics) as CSV")
    add_parameter_options(parser, plugins)


def run(args) -> int:
    """Run ``table3``; the exit status."""
    from workbench.paper.table3 import compute_table3
    loop = closed_loop(args, "adaptive")
    plant_params, controller_params = loop.plant_params, loop.controller_params
    if args.csv is not None:
        from workbench.explore.exports import check_output_file
        # A .csv name, a target that may be replaced and an existing directory, first.
        check_output_file(args.csv, "csv", (".csv",))
    table = compute_table3(plant_params, controller_params, backend=args.backend,
                           progress=not args.json and sys.stderr.isatty())
    if args.csv is not None:
        from workbench.core.output_file import write_file
        write_file(args.csv, lambda handle: handle.write(table.to_csv()), name="csv")
        print(f"wrote {args.csv}", file=sys.stderr)
    print(dumps(table.to_dict(), indent=2) if args.json else table.to_markdown(),
          end="" if not args.json else "\n")
    return 0
