"""``workbench certify``: certified delay bounds — Lyapunov-Krasovskii LMIs of the
Bessel-Legendre hierarchy, every certificate verified after solving — of the loops
linearised at rest (:func:`workbench.lti.delay_certificate.certify_loop`) or of one system
``x' = A x + Ad x(t - tau)`` from a file
(:func:`workbench.lti.delay_certificate.certified_bound`), as Markdown tables or JSON."""

from __future__ import annotations

from workbench.cli.option_types import integer, max_order, real
from workbench.cli.parameter_options import add_parameter_options, closed_loop
from workbench.core.json_output import dumps
from workbench.models.registry import PLANTS

__all__ = ["CERTIFIED", "HELP", "configure", "run"]

HELP = ("certified delay bounds: Lyapunov-Krasovskii LMIs (Bessel-Legendre hierarchy), "
        "verified after solving")

#: The loops certified by default: the paper's controlled loops and the baselines the
#: linearisation supports.
CERTIFIED = ("adaptive", "adaptive-nocomp", "skyhook", "lqr")


def configure(parser, plugins=()) -> None:
    """The options of ``certify``; ``plugins``: plug-in controllers whose parameters
    become flags."""
    parser.add_argument("--controller", default=None, help="controllers, comma-separated "
                        f"(default: {','.join(CERTIFIED)})")
    parser.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    parser.add_argument("--system", default=None, metavar="FILE.json",
                        help='instead: any x\' = A x + Ad x(t - tau) from {"A": [[...]], '
                        '"Ad": [[...]]}')
    parser.add_argument("--order", type=integer("order", 0, max_order), default=2,
                        help="highest Bessel-Legendre order N "
                        "(0 Jensen, 1 Wirtinger, ...; orders 0..N are reported; default 2)")
    parser.add_argument("--rtol", type=real("rtol"), default=1e-4, help="relative width of "
                        "the bisection's last bracket (default 1e-4)")
    parser.add_argument("--json", action="store_true", help="JSON on stdout")
    add_parameter_options(parser, plugins)


def run(args) -> int:
    """Run ``certify``; the exit status."""
    from workbench.core.extras import require
    from workbench.lti.delay_certificate import MAX_ORDER
    require("certify", "certify")  # before any linearisation or file read
    if not 0 <= args.order <= MAX_ORDER:
        raise ValueError(f"order must be an integer in [0, {MAX_ORDER}] (got {args.order})")
    if not 1e-6 <= args.rtol <= 0.1:
        raise ValueError(f"rtol must be in [1e-06, 0.1] (got {args.rtol})")
    orders = range(0, args.order + 1)
    method = ("Bessel-Legendre LMI hierarchy (Seuret-Gouaisbaut), orders "
              f"0-{args.order}, bisection to rtol {args.rtol:g}, cvxpy with Clarabel (SCS "
              "fallback); every certificate verified after solving (eigenvalues of each "
              "block with a relative margin) and valid for every constant delay in "
              "(0, bound]")
    if args.system is not None:
        if args.controller is not None:
            raise ValueError("--controller: not with --system (the system file is the "
                             "whole equation; certify either loops or one system)")
        return _system(args, orders, method)
    return _loops(args, orders, method)


def _system(args, orders: range, method: str) -> int:
    """``--system FILE``: the bound of that one equation."""
    from workbench.cli.system_file import read_system
    from workbench.lti.delay_certificate import certified_bound
    a, ad = read_system(args.system)
    doc = certified_bound(a, ad, orders=orders, rtol=args.rtol)
    doc = {**_without_certificates(doc), "method": method, "system": args.system}
    if args.json:
        print(dumps(doc, indent=2))
        return 0
    shown = "none" if doc["bound"] is None else f"{doc['bound']:.6g} s"
    print(f"Certified delay bound of {args.system} ({method}):")
    print("\n".join(_orders_table(doc["orders"])))
    exact = (f"{doc['exact_margin']:.6g} s" if doc["exact_margin"] is not None
             else f"none ({doc['exact_reason']})")
    print(f"bound {shown} (order {doc['order']}); exact delay margin {exact}"
          + (f"; {doc['reason']}" if doc["reason"] else ""))
    return 0


def _loops(args, orders: range, method: str) -> int:
    """The loops of ``--controller`` (default :data:`CERTIFIED`), one row each."""
    from workbench.lti.delay_certificate import certify_loop
    from workbench.lti.linear_loop import linearize
    names = args.controller.split(",") if args.controller else list(CERTIFIED)
    certificates = {}
    for name in names:
        loop = closed_loop(args, name)
        # Linearised here, not inside wb.certify: a law the linearisation refuses is a
        # row without a certificate, while any other ValueError still ends the command.
        try:
            linear = linearize(loop)
        except ValueError as exc:
            certificates[name] = {"bound": None, "order": None, "verified": False,
                                  "exact_margin": None, "reason": str(exc), "orders": {}}
            continue
        certificates[name] = _without_certificates(certify_loop(linear, orders, args.rtol))
    doc = {"certificates": certificates, "method": method, "plant": args.plant}
    if args.json:
        print(dumps(doc, indent=2))
        return 0
    print(f"Certified delay bounds of the loops linearised at rest ({method}):")
    head = " | ".join(f"order {n}" for n in orders)
    print(f"| controller | {head} | bound [s] | exact margin [s] | bound / exact |")
    print("|---|" + "---:|" * (len(orders) + 3))
    for name, c in certificates.items():
        cells = []
        for n in orders:
            b = c["orders"].get(n)
            cells.append("—" if b is None or b["bound"] is None else f"{b['bound']:.6g}")
        bound = "—" if c["bound"] is None else f"{c['bound']:.6g}"
        exact = "—" if c["exact_margin"] is None else f"{c['exact_margin']:.6g}"
        ratio = "—" if c.get("ratio") is None else f"{c['ratio']:.5f}"
        print(f"| {name} | {' | '.join(cells)} | {bound} | {exact} | {ratio} |")
    for name, c in certificates.items():
        seconds = sum(b["seconds"] for b in c["orders"].values())
        notes = [f"{seconds:.1f} s"]
        notes += [f"order {n}: {b['reason']}" for n, b in c["orders"].items() if b["reason"]]
        if c["bound"] is None and c["reason"]:
            notes.append(c["reason"])
        print(f"- {name}: " + "; ".join(notes))
    return 0


def _orders_table(orders: dict) -> list[str]:
    """The Markdown rows of one equation's orders: bound, verified, solver status."""
    rows = ["| order | bound [s] | verified | solver status | SDPs | time [s] |",
            "|---:|---:|---|---|---:|---:|"]
    for n, b in orders.items():
        bound = "—" if b["bound"] is None else f"{b['bound']:.6g}"
        status = b["status"] or "—"
        if b.get("lifted_from") is not None:
            status += f" (order {b['lifted_from']}'s certificate, lifted)"
        rows.append(f"| {n} | {bound} | {'yes' if b['verified'] else 'no'} | "
                    f"{status} | {b['solves']} | {b['seconds']:.2f} |")
    return rows


def _without_certificates(doc: dict) -> dict:
    """The per-order results without their matrices (the library keeps them)."""
    return {**doc, "orders": {n: {k: v for k, v in b.to_dict().items() if k != "certificate"}
                              for n, b in doc.get("orders", {}).items()}}
