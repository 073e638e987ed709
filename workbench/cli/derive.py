"""``workbench derive``: the symbolic checks of Eqs. 1-19, a verdict per claim
(:func:`workbench.derivations.run`), as a table or JSON."""

from __future__ import annotations

from workbench.core.json_output import dumps

__all__ = ["HELP", "configure", "run"]

HELP = "symbolic checks of Eqs. 1-19, a verdict per claim"


def configure(parser, plugins=()) -> None:
    """The options of ``derive`` (``plugins``: unused, it has no parameter flags)."""
    parser.add_argument("--json", action="store_true", help="JSON on stdout")


def run(args) -> int:
    """Run ``derive``; the exit status."""
    from workbench.core.extras import require
    require("certify", "derive (its certified delay bounds)")  # before the checks run
    from workbench import derivations
    from workbench.derivations.checks import VERDICTS, Check, format_table
    document = derivations.run()
    if args.json:
        print(dumps(document, indent=2))
        return 0
    checks = [Check(**c) for c in document["checks"]]
    print(format_table(checks))
    counts = {v: sum(c.verdict == v for c in checks) for v in VERDICTS}
    print("\n" + ", ".join(f"{n} {v}" for v, n in counts.items())
          + f" — {document['seconds']:.1f} s")
    return 0
