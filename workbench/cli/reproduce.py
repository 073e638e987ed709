"""``workbench reproduce``: every study, and the report of them
(:func:`workbench.report.build.write_report`)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["HELP", "configure", "run"]

HELP = "run every study and write the report"


def configure(parser, plugins=()) -> None:
    """The options of ``reproduce`` (``plugins``: unused, it has no parameter flags)."""
    parser.add_argument("--out", default="report", help="report directory (default report/)")
    parser.add_argument("--short", action="store_true",
                        help="short horizons (for tests; numbers are not Table 3's)")


def run(args) -> int:
    """Run ``reproduce``; the exit status."""
    from workbench.core.output_directory import write_errors
    from workbench.report.build import write_report
    # The report builds its directory with new_sibling/replace_directory but writes its
    # files between the studies: a full disk there is one line naming --out.
    with write_errors(Path(args.out), "out"):
        index = write_report(Path(args.out), short=args.short, progress=True)
    print(f"report written: {index}")
    return 0
