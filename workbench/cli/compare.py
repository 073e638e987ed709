"""``workbench compare``: every controller on the bump and the C road
(:func:`workbench.explore.compare.compare`) — comfort, travel, tyre load, constraints,
delay margin — as Markdown or JSON, optionally a CSV table and a figure."""

from __future__ import annotations

import sys

from workbench.controllers.registry import get_controller
from workbench.models.registry import PLANTS

__all__ = ["HELP", "configure", "run"]

HELP = ("every controller on the bump and the C road: comfort, travel, tyre load, "
        "constraints, delay margin")


def configure(parser, plugins=()) -> None:
    """The options of ``compare`` (``plugins``: unused, it has no parameter flags)."""
    parser.add_argument("--controller", default=None, help="controllers, comma-separated "
                        "(built-in names or PATH.py:NAME; default: every built-in one)")
    parser.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    parser.add_argument("--backend", default=None, choices=["python", "casadi", "c"],
                        help="simulation backend (default c if a C compiler is installed)")
    parser.add_argument("--out", default=None, help="also write the figure to this PNG file")
    parser.add_argument("--csv", metavar="FILE.csv", help="also write the table (one row "
                        "per controller and road: every metric, the comfort band, the delay "
                        "margin) as CSV")
    parser.add_argument("--json", action="store_true", help="JSON on stdout")


def run(args) -> int:
    """Run ``compare``; the exit status."""
    from workbench.explore.compare import compare
    names = args.controller.split(",") if args.controller else None
    if names:
        for name in names:
            get_controller(name)  # a bad name: one error line before any work
    if args.out is not None:
        from workbench.explore.exports import check_output_file
        check_output_file(args.out, "out", (".png",), "the figure")
    if args.csv is not None:
        from workbench.explore.exports import check_output_file
        # A .csv name, a target that may be replaced and an existing directory, first.
        check_output_file(args.csv, "csv", (".csv",))
    comparison = compare(names, plant=args.plant, backend=args.backend,
                         progress=not args.json and sys.stderr.isatty())
    if args.csv is not None:
        from workbench.core.output_file import write_file
        write_file(args.csv, lambda handle: handle.write(comparison.to_csv()), name="csv")
        print(f"wrote {args.csv}", file=sys.stderr)
    if args.out is not None:
        _write_figure(args.out, comparison)
    if args.json:
        print(comparison.to_json())
        return 0
    print(comparison.to_markdown(), end="")
    for finding in comparison.findings():
        print(f"- {finding}")
    return 0


def _write_figure(path: str, comparison) -> None:
    """``--out FILE.png``: the comparison's figure, closed after it is written."""
    import matplotlib.pyplot as plt

    from workbench.core.output_file import write_file
    fig = comparison.figure()
    try:
        write_file(path, lambda handle: fig.savefig(handle, dpi=110, format="png"),
                   binary=True, name="out")
    finally:
        plt.close(fig)
