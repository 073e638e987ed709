"""The options several commands share: which loop (``--controller``, ``--plant``) and how
it runs (road, delay, step, horizon, backend)."""

from __future__ import annotations

from workbench.cli.option_types import MAX_SEED, controller_name, integer, real
from workbench.controllers.registry import CONTROLLERS
from workbench.models.registry import PLANTS
from workbench.roads.catalog import DEFAULT_ISO_DURATION, ROAD_NAMES

__all__ = ["add_controller_options", "add_run_options"]


def add_controller_options(parser, default: str = "adaptive") -> None:
    """``--controller`` (a built-in name or a plug-in) and ``--plant``."""
    names = ", ".join(CONTROLLERS)
    parser.add_argument("--controller", type=controller_name, default=default,
                        help=f"{names}, or PATH.py:NAME (a plug-in: a Controller named NAME "
                        f"in the Python file PATH.py; default {default})")
    parser.add_argument("--plant", default="quarter-car", choices=list(PLANTS),
                        help="plant (default quarter-car)")


def add_run_options(parser, with_road: bool = True, with_backend: bool = True) -> None:
    """The road (``--road``, ``--speed``, ``--seed``), the settings (``--tau``, ``--dt``,
    ``--control-period``, ``--duration``) and ``--backend``
    (:func:`workbench.cli.parameter_options.settings_from` reads them)."""
    if with_road:
        parser.add_argument("--road", default="bump", choices=ROAD_NAMES,
                            help="road profile (default bump, Eq. 20)")
        parser.add_argument("--speed", type=real("speed"), help="vehicle speed on iso-* "
                            "roads [m/s] (default 19, see "
                            "workbench.roads.profiles.DEFAULT_ISO_SPEED)")
        parser.add_argument("--seed", type=integer("seed", 0, MAX_SEED),
                            help="seed of an iso-* road (default 1)")
    parser.add_argument("--tau", type=real("tau"), default=0.01, help="actuator delay [s] "
                        "(default 0.01)")
    parser.add_argument("--dt", type=real("dt"), default=1e-4,
                        help="RK4 step [s] (default 1e-4)")
    parser.add_argument("--control-period", type=real("control_period"),
                        help="controller period [s] (default dt)")
    parser.add_argument("--duration", type=real("duration"), help="horizon [s] (default 5 "
                        "for the bump, "
                        f"{DEFAULT_ISO_DURATION:g} for iso-* roads)")
    if not with_backend:
        return
    parser.add_argument("--backend", default="python", choices=["python", "casadi", "c"],
                        help="simulation backend: python (reference loop, default), casadi "
                        "(casadi's virtual machine), c (generated C, compiled once per "
                        "parameter set)")
