"""``workbench margin``: the exact delay margin of each controller's loop, and every gain,
phase and delay margin of the loop broken at the actuator
(:func:`workbench.lti.margins.margin_summary`), as text or JSON."""

from __future__ import annotations

from workbench.cli.option_types import real
from workbench.cli.parameter_options import add_parameter_options, closed_loop
from workbench.core.json_output import dumps
from workbench.core.params import SimulationSettings
from workbench.models.registry import PLANTS, get_plant

__all__ = ["HELP", "configure", "run"]

HELP = ("delay margin of each controller (exact delay), and every gain, phase and delay "
        "margin of the loop at the actuator")

#: Gain margins above this [dB] are counted, not listed, in the text (the delay wraps the
#: phase without end: a crossing every 2π/τ rad/s, each far from 0 dB).
LISTED_GAIN_DB = 20.0


def configure(parser, plugins=()) -> None:
    """The options of ``margin``; ``plugins``: plug-in controllers whose parameters become
    flags."""
    parser.add_argument("--controller", default=None, help="controller(s), comma-separated "
                        "(default: adaptive,adaptive-nocomp); laws the linearisation does "
                        "not support are an error")
    parser.add_argument("--tau", type=real("tau"), default=0.01, help="actuator delay [s] of "
                        "the loop whose classical margins are reported (default 0.01; the "
                        "exact delay margin does not depend on it)")
    parser.add_argument("--omega-min", type=real("omega_min"), default=1e-2,
                        help="lowest frequency searched for crossings [rad/s] (default 0.01)")
    parser.add_argument("--omega-max", type=real("omega_max"), default=1e4,
                        help="highest frequency searched for crossings [rad/s] "
                        "(default 10000)")
    parser.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    parser.add_argument("--json", action="store_true", help="JSON on stdout")
    add_parameter_options(parser, plugins)


def run(args) -> int:
    """Run ``margin``; the exit status."""
    from workbench.lti.margins import margin_summary
    from workbench.paper.published import PAPER_CONTROLLERS
    names = args.controller.split(",") if args.controller else \
        [n for n in PAPER_CONTROLLERS if n != "passive"]
    band = (args.omega_min, args.omega_max)
    if not (1e-6 <= band[0] < band[1] <= 1e9):
        raise ValueError(f"omega_min and omega_max must satisfy 1e-6 <= omega_min < "
                         f"omega_max <= 1e9 rad/s (got {band[0]}, {band[1]})")
    settings = SimulationSettings(tau=args.tau)  # the loop of the classical margins
    out = {name: margin_summary(closed_loop(args, name).replace(settings=settings),
                                all_margins=True, band=band) for name in names}
    method = ("exact: imaginary-axis crossings of the characteristic function "
              "1 − e^{−sτ}G(s) − k_I(1 − e^{−sτ})/s of the loop linearised at rest "
              "(the law's memory frozen: for the paper's laws θ̂ frozen, adaptation off); "
              "τ is both the actuator delay and the compensation window")
    loop_method = ("the loop broken at the actuator input, L(s) = −e^{−sτ}G(s)/(1 − "
                   "k_I(1 − e^{−sτ})/s) at the run's τ (negative-feedback sign), as MATLAB's "
                   "allmargin: a gain margin at every phase crossover, a phase margin and "
                   "a delay margin PM/ω at every gain crossover (that delay is an extra "
                   "one the controller does not know: its window stays τ), the stability "
                   f"margin min|1 + L|; crossings searched in {band[0]:g}-{band[1]:g} rad/s")
    if args.json:
        print(dumps({"margins": out, "method": method, "loop_margins_method": loop_method,
                     "plant": get_plant(args.plant).name, "tau": args.tau}, indent=2))
        return 0
    print(f"Delay margins ({method}):")
    for name, m in out.items():
        if m["delay_margin"] is None:
            print(f"  {name:16s} none: {m['reason']}")
        else:
            print(f"  {name:16s} {m['delay_margin']:.6g} s at {m['crossing_frequency']:.4g} "
                  "rad/s")
    print(f"\nAll margins at the actuator, tau = {args.tau:g} s ({loop_method}):")
    for name, m in out.items():
        _print_loop_margins(name, m["loop_margins"], args.tau)
    return 0


def _print_loop_margins(name: str, lm: dict, tau: float) -> None:
    """One controller's classical margins: the gain margins within ±LISTED_GAIN_DB, the
    phase and delay margins, the stability margin."""
    if lm["reason"]:
        print(f"  {name:16s} none: {lm['reason']}")
        return
    print(f"  {name:16s} closed loop {'stable' if lm['stable'] else 'UNSTABLE'} at "
          f"tau = {tau:g} s")
    listed = [g for g in lm["gain_margins"] if abs(g["gain_db"]) <= LISTED_GAIN_DB]
    more = len(lm["gain_margins"]) - len(listed)
    gains = "; ".join(f"{g['gain']:.4g} ({g['gain_db']:+.2f} dB) at {g['omega']:.4g} rad/s"
                      for g in listed) or "none listed"
    if more:
        gains += f"; and {more} more beyond ±{LISTED_GAIN_DB:g} dB (--json)"
    print(f"    gain margins     {gains}")
    phases = "; ".join(f"{p['phase_deg']:.2f}° at {p['omega']:.4g} rad/s (delay margin "
                       f"{p['delay_margin']:.4g} s)" for p in lm["phase_margins"])
    print(f"    phase margins    {phases or 'none (no gain crossover in the band)'}")
    if lm["stability_margin"] is not None:
        print(f"    stability margin min|1 + L| = {lm['stability_margin']:.4g} at "
              f"{lm['stability_margin_frequency']:.4g} rad/s")
