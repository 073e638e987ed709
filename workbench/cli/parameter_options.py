"""The parameter flags (``--m-s``, ``--k1``, ``--c-sky``, ``--omega-a`` …), generated from
the parameter dataclasses of every plant and controller, and the
:class:`~workbench.closed_loop.ClosedLoop` a command builds from them.

Plug-in controllers named by ``--controller PATH.py:NAME`` are loaded before the parser is
built (:func:`plugins_named`), so that their parameters become flags too.
"""

from __future__ import annotations

import argparse
from dataclasses import fields

from workbench.cli.option_types import real
from workbench.controllers.registry import CONTROLLERS, get_controller
from workbench.core.params import SimulationSettings
from workbench.models.registry import PLANTS, get_plant
from workbench.roads.catalog import default_duration

__all__ = ["add_parameter_options", "closed_loop", "given_parameters", "parameter_owners",
           "plugins_named", "settings_from"]


def parameter_owners(extra_controllers=()) -> dict[str, list]:
    """Every parameter field of the built-in plants and controllers (and of plug-ins
    named on the command line), by name, with the dataclasses that declare it."""
    owners: dict[str, list] = {}
    classes = [p.parameters for p in PLANTS.values()]
    classes += [c.parameters for c in (*CONTROLLERS.values(), *extra_controllers)]
    for cls in dict.fromkeys(classes):  # each dataclass once, in order
        for f in fields(cls):
            owners.setdefault(f.name, []).append(cls)
    return owners


def add_parameter_options(parser: argparse.ArgumentParser, extra_controllers=()) -> None:
    """``--m-s``, ``--k1``, ``--c-sky``, ``--omega-a`` … : every parameter of every plant and
    controller, by name (each applies to the plant or controller that declares it).

    Added after the command's own options: a plug-in's parameter named like one of them
    is refused (``ValueError``) rather than silently shadowing it.
    """
    group = parser.add_argument_group(
        "plant and controller parameters (each flag applies where it is declared; "
        "defaults: the dataclass of the plant or controller)")
    users = {}
    for c in (*CONTROLLERS.values(), *extra_controllers):
        for name in c.parameter_names():
            users.setdefault(name, []).append(c.name)
    for p in PLANTS.values():
        for name in p.parameter_names():
            users.setdefault(name, []).append(p.name)
    for name, classes in parameter_owners(extra_controllers).items():
        cls = classes[0]
        default = next(f.default for f in fields(cls) if f.name == name)
        where = ", ".join(dict.fromkeys(users.get(name, [])))
        flag = f"--{name.replace('_', '-')}"
        if flag in parser._option_string_actions:  # a plug-in's parameter named like an option
            raise ValueError(f"controller {where}: parameter {name!r} clashes with the "
                             f"command's option {flag}: name it apart")
        if name in cls.choices:
            group.add_argument(flag, dest=name, choices=cls.choices[name],
                               help=f"[{where}] (default {default})".replace("%", "%%"))
            continue
        shown = "" if default is None else f", default {default:g}"
        interval = cls.ranges[name]
        allowed = (f"{'(' if interval.open_low else '['}{interval.low:g}, "
                   f"{interval.high:g}]")
        # The unit first, in brackets ("1": dimensionless), then where the flag applies.
        group.add_argument(flag, dest=name, type=real(name), metavar="X",
                           help=f"[{cls.unit(name) or '1'}] in {allowed}{shown} ({where})"
                           .replace("%", "%%"))


def given_parameters(args, cls) -> dict:
    """The fields of the parameter dataclass ``cls`` given on the command line."""
    return {f.name: getattr(args, f.name) for f in fields(cls)
            if getattr(args, f.name, None) is not None}


def closed_loop(args, controller: str | None = None, road_name: str = "bump"):
    """The ClosedLoop of the command line: the plant and controller named, their
    parameters from the flags, the settings from the run options. A parameter flag that
    neither declares is an error (it would silently do nothing)."""
    from workbench.closed_loop import ClosedLoop
    plant = get_plant(getattr(args, "plant", "quarter-car"))
    law = get_controller(controller or args.controller)
    declared = {*plant.parameter_names(), *law.parameter_names()}
    stray = [n for n in parameter_owners((law,)) if getattr(args, n, None) is not None
             and n not in declared]
    if stray:
        flags = ", ".join(f"--{n.replace('_', '-')}" for n in stray)
        raise ValueError(f"{flags}: not a parameter of controller {law.name!r} or plant "
                         f"{plant.name!r} (theirs: "
                         f"{', '.join(sorted(declared)) or 'none'})")
    return ClosedLoop(plant, law, plant.parameters(**given_parameters(args, plant.parameters)),
                      law.parameters(**given_parameters(args, law.parameters)),
                      settings_from(args, road_name))


def plugins_named(argv) -> list:
    """Plug-in controllers named by ``--controller PATH.py:NAME`` in ``argv``, loaded before
    the parser is built so that their parameters become flags (errors: ValueError)."""
    found = []
    for i, arg in enumerate(argv):
        value = None
        # --controller or an unambiguous prefix of it (argparse accepts those too;
        # "--control" could also be --control-period)
        option, _, inline = arg.partition("=")
        if len(option) > len("--control") and "--controller".startswith(option):
            value = inline if "=" in arg else (argv[i + 1] if i + 1 < len(argv) else None)
        if value:
            for name in value.split(","):
                if ".py:" in name:
                    found.append(get_controller(name))
    return found


def settings_from(args, road_name: str) -> SimulationSettings:
    """The run options (:func:`workbench.cli.run_options.add_run_options`) as settings;
    the defaults for a command without them. No ``--duration``: the road's default."""
    if not hasattr(args, "dt"):  # commands without run options: the defaults
        return SimulationSettings()
    duration = args.duration
    if duration is None:
        duration = default_duration(road_name)
    return SimulationSettings(dt=args.dt, control_period=args.control_period, tau=args.tau,
                              duration=duration)
