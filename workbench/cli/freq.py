"""``workbench freq``: frequency responses, Padé and exact delay — the paper's three cases
with the claims of Section 3.1 (:func:`workbench.paper.frequency_study.fig3_responses`),
or one loop's (:func:`workbench.paper.frequency_study.loop_responses`) — as text or JSON,
optionally a CSV table and a Bode figure."""

from __future__ import annotations

import sys

from workbench.cli.linearisation import linear_parameters
from workbench.cli.option_types import MAX_POINTS, controller_name, integer, real
from workbench.cli.parameter_options import add_parameter_options, closed_loop
from workbench.core.json_output import dumps
from workbench.models.registry import PLANTS

__all__ = ["HELP", "configure", "run"]

HELP = "frequency responses (Fig. 3), Padé and exact delay, and the claims of Section 3.1"


def configure(parser, plugins=()) -> None:
    """The options of ``freq``; ``plugins``: plug-in controllers whose parameters become
    flags."""
    parser.add_argument("--pade-order", type=integer("pade_order", 1), default=None,
                        help="Padé order (default: the lowest within 1 %% of exact, "
                        "1-1000 rad/s)")
    # --points: also refused beyond MAX_POINTS and the memory budget, with the other
    # options' checks.
    parser.add_argument("--points", type=integer("points", 2), default=1000,
                        help="frequencies (default 1000)")
    parser.add_argument("--omega-min", type=real("omega_min"), default=1.0,
                        help="rad/s (default 1)")
    parser.add_argument("--omega-max", type=real("omega_max"), default=1000.0,
                        help="rad/s (default 1000)")
    parser.add_argument("--tau", type=real("tau"), default=0.01,
                        help="delay [s] (default 0.01)")
    parser.add_argument("--controller", type=controller_name, default=None,
                        help="one controller's responses (default: the paper's three cases, "
                        "Fig. 3, and the claims of Section 3.1)")
    parser.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    parser.add_argument("--json", action="store_true", help="JSON on stdout")
    parser.add_argument("--out", metavar="FILE.csv", help="also write the responses as a "
                        "long table controller,model,output,omega,magnitude,phase_deg (model "
                        "exact or pade; omega [rad/s], magnitude per metre of road, phase "
                        "unwrapped [deg])")
    parser.add_argument("--plot", metavar="FILE", help="also write a Bode figure (magnitude "
                        "and phase rows): FILE.png or FILE.svg")
    add_parameter_options(parser, plugins)


def run(args) -> int:
    """Run ``freq``; the exit status."""
    import numpy as np
    _check_frequency_options(args)
    _check_files(args)
    omega = np.geomspace(args.omega_min, args.omega_max, args.points)
    if args.controller is not None:  # one loop, any controller the linearisation supports
        return _one_loop(args, omega)
    return _paper_cases(args, omega)


def _one_loop(args, omega) -> int:
    """``--controller``: that loop's responses, their peaks as text."""
    from workbench.paper.frequency_study import (
        loop_responses,
        magnitudes,
        phases_deg,
        response_peaks,
    )
    loop = closed_loop(args)
    study = loop_responses(loop, omega, args.tau, args.pade_order)
    order, exact, pade = study["pade_order"], study["exact"], study["pade"]
    _write_files(args, {args.controller: {"exact": exact, "pade": pade}}, omega,
                 {args.controller: loop.controller.label},
                 f"{loop.controller.label}, {loop.plant.label}: responses per metre "
                 f"of road, τ = {args.tau:g} s, Padé order {order}")
    if args.json:
        print(dumps({"omega": omega, "pade_order": order,
                     "controller": args.controller, "plant": loop.plant.name,
                     "parameters": linear_parameters(loop, args.tau),
                     "responses": magnitudes(pade), "exact": magnitudes(exact),
                     "phase_deg": phases_deg(pade), "exact_phase_deg": phases_deg(exact)}))
        return 0
    print(f"Frequency responses |y/q| of {loop.controller.label} on {loop.plant.label}, "
          f"{args.points} points {args.omega_min:g}-{args.omega_max:g} rad/s, exact delay "
          f"(peak over the band):")
    for name, (peak, where) in response_peaks(exact, omega).items():
        print(f"  {name:18s} peak {peak:.4g} at {where:.4g} rad/s")
    return 0


def _paper_cases(args, omega) -> int:
    """No ``--controller``: Fig. 3's cases and the claims of Section 3.1."""
    from workbench.paper.frequency_study import fig3_responses, phases_deg
    loop = closed_loop(args, "adaptive")
    data = fig3_responses(omega, args.pade_order, loop.plant_params, loop.controller_params,
                          args.tau)
    complex_responses = data["complex"]
    _write_files(args, complex_responses, omega, data["labels"],
                 f"Fig. 3: responses per metre of road, τ = {args.tau:g} s, Padé "
                 f"order {data['pade_order']} (dashed) and exact (solid)")
    if args.json:
        print(dumps({"omega": omega, "pade_order": data["pade_order"],
                     "parameters": linear_parameters(loop, args.tau),
                     "responses": data["responses"], "exact": data["exact"],
                     "phase_deg": {c: phases_deg(r["pade"])
                                   for c, r in complex_responses.items()},
                     "exact_phase_deg": {c: phases_deg(r["exact"])
                                         for c, r in complex_responses.items()},
                     "findings": data["findings"], "seconds": data["seconds"]}))
        return 0
    print(f"Frequency responses per metre of road displacement, {args.points} points "
          f"{args.omega_min:g}-{args.omega_max:g} rad/s, Padé order {data['pade_order']} "
          f"and exact ({data['seconds']:.2f} s). Section 3.1 claims (exact responses):")
    for f in data["findings"]:
        print(f"  [{'true ' if f['holds'] else 'FALSE'}] {f['controller']}: {f['claim']} — "
              f"{f['detail']}")
    return 0


def _check_frequency_options(args) -> None:
    """The band, the number of frequencies (and their memory) and the delay, before any
    work."""
    from workbench.core.memory import BYTES_PER_FREQUENCY, require_fits
    if args.points < 2:
        raise ValueError(f"points must be an integer >= 2 (got {args.points})")
    if args.points > MAX_POINTS:  # before the estimate: a 400-digit count is no float
        raise ValueError(f"points must be an integer in [2, {MAX_POINTS}] (got one of "
                         f"{len(str(args.points))} digits)")
    require_fits(BYTES_PER_FREQUENCY * args.points, "points",
                 f"a frequency response at {args.points} frequencies")
    if not (1e-6 <= args.omega_min < args.omega_max <= 1e9):
        raise ValueError(f"omega_min and omega_max must satisfy 1e-6 <= omega_min < "
                         f"omega_max <= 1e9 rad/s "
                         f"(got {args.omega_min}, {args.omega_max})")
    if not 1e-6 <= args.tau <= 1e3:
        # Below a microsecond the Padé coefficients underflow (control.pade divides by
        # zero from ~1e-30 s) and the delay is invisible at any plotted frequency.
        raise ValueError(f"tau must be in [1e-06, 1000] s (got {args.tau})")


def _check_files(args) -> None:
    """``--out FILE.csv`` and ``--plot FILE.png|.svg``: a bad suffix, target or directory
    refused before the work."""
    from workbench.explore.exports import check_output_file
    for option, path, allowed in (("out", args.out, (".csv",)),
                                  ("plot", args.plot, (".png", ".svg"))):
        if path is not None:
            check_output_file(path, option, allowed)


def _write_files(args, responses: dict, omega, labels: dict, title: str) -> None:
    """``--out`` (the long table) and ``--plot`` (the Bode figure) of ``responses``."""
    from workbench.explore.exports import bode_figure, write_figure, write_frequency_csv
    if args.out is not None:
        write_frequency_csv(args.out, responses, omega, name="out")
        print(f"wrote {args.out}", file=sys.stderr)
    if args.plot is not None:
        write_figure(args.plot, bode_figure(responses, omega, labels, title), name="plot")
        print(f"wrote {args.plot}", file=sys.stderr)
