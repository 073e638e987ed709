"""``workbench roots``: the rightmost characteristic roots of a loop linearised at rest
(:func:`workbench.roots`: spectral discretisation, Newton, argument principle), as text
or JSON."""

from __future__ import annotations

from workbench.cli.linearisation import linear_parameters
from workbench.cli.option_types import integer, real
from workbench.cli.parameter_options import add_parameter_options, closed_loop
from workbench.cli.run_options import add_controller_options
from workbench.core.json_output import dumps

__all__ = ["HELP", "configure", "run"]

HELP = ("rightmost characteristic roots of a linearised loop (spectral discretisation, "
        "Newton, argument principle)")

#: How the roots were found, for the JSON.
METHOD = ("Chebyshev collocation of the infinitesimal generator (Breda-Maset-Vermiglio), "
          "each root polished by Newton's method on det(sI - A - A_d e^{-s tau}), counted "
          "by the argument principle")


def configure(parser, plugins=()) -> None:
    """The options of ``roots``; ``plugins``: plug-in controllers whose parameters become
    flags."""
    add_controller_options(parser)
    parser.add_argument("--tau", type=real("tau"), default=0.01, help="delay [s], in "
                        "[1e-290, 100] (actuator delay and compensation window; default "
                        "0.01; beyond a few tens of seconds, or far below the loop's time "
                        "scale, the roots are marked unverified: no verdict)")
    parser.add_argument("--count", type=integer("count", 1, 200), default=8,
                        help="roots to report, 1-200 (default 8)")
    parser.add_argument("--json", action="store_true", help="JSON on stdout")
    add_parameter_options(parser, plugins)


def run(args) -> int:
    """Run ``roots``; the exit status."""
    import workbench as wb
    if not 1 <= args.count <= 200:
        raise ValueError(f"count must be an integer in [1, 200] (got {args.count})")
    loop = closed_loop(args)
    roots = dict(wb.roots(loop, args.tau, count=args.count).record)
    out = {**roots, "controller": args.controller, "plant": loop.plant.name,
           "method": METHOD, "parameters": linear_parameters(loop, args.tau)}
    if args.json:
        print(dumps(out, indent=2))
        return 0
    ap = roots["argument_principle"]
    print(f"Rightmost characteristic roots of {loop.controller.label} on {loop.plant.label}, "
          f"linearised at rest, tau = {args.tau:g} s (spectral collocation of degree "
          f"{roots['degree']}, Newton-polished):")
    for re, im in roots["roots"]:
        if im >= 0:
            print(f"  {re:.6g}" + (f" ± {im:.6g}j" if im > 0 else ""))
    if roots["verified"]:
        verdict = "stable" if roots["stable"] else "NOT stable"
    else:  # roots may be missing: no verdict
        verdict = f"unverified ({roots['reason']})"
    abscissa = roots["spectral_abscissa"]  # None when no root was found: no number
    print(f"spectral abscissa {'none found' if abscissa is None else f'{abscissa:.6g} 1/s'}"
          f": {verdict}")
    for s in roots["spurious"]:
        print(f"excluded: s = {s['root'][0]:g} (spurious): {s['reason']}")
    checks = ("no root to check" if not roots["roots"] else
              f"backward error <= {roots['residual']:.2g}")
    if roots["characteristic_residual"] is not None:
        checks += (f", relative |det(sI - A)F(s)| <= "
                   f"{roots['characteristic_residual']:.2g}")
    if ap["counted"] is not None and ap["sigma"] is not None:
        agrees = "agrees" if ap["agrees"] else "DISAGREES"
        checks += (f"; argument principle: {ap['counted']} roots of det with Re s > "
                   f"{ap['sigma']:.4g}, {ap['found']} found ({agrees})")
    else:
        checks += f"; argument principle: {ap['reason']}"
    print(f"checks: {checks}")
    return 0
