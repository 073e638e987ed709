"""The command line: ``workbench <command> [options]``, a thin layer over the library.

Bad input ends with one line ``error: …`` on stderr and exit status 2, no traceback: every
number option is read by :mod:`workbench.core.numerals` (ASCII decimal notation only), the
JSON files by bounded readers. So does an output that cannot be written (a full disk, a
read-only directory, also behind ``> file``: the writers of
:mod:`workbench.core.output_file` and :mod:`workbench.core.output_directory` name the
option) and memory that runs out after the estimate let the work start.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import statistics
import sys
from dataclasses import fields
from pathlib import Path

from workbench.controllers.registry import CONTROLLERS, get_controller
from workbench.core.interruption import (
    Interrupted,
    checkpoint,
    exit_status,
    received,
    signal_handlers,
)
from workbench.core.json_output import dumps
from workbench.core.numerals import MAX_DIGITS, parse_integer, parse_real
from workbench.core.params import SETTINGS_RANGES, SimulationSettings
from workbench.models.registry import PLANTS, get_plant
from workbench.roads.catalog import DEFAULT_ISO_DURATION, ROAD_NAMES, default_duration

__all__ = ["main"]


class UsageError(Exception):
    """Bad command-line input (reported as ``error: …``, exit 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(message)


def _parameter_owners(extra_controllers=()) -> dict[str, list]:
    """Every parameter field of the built-in plants and controllers (and of plug-ins
    named on the command line), by name, with the dataclasses that declare it."""
    owners: dict[str, list] = {}
    classes = [p.parameters for p in PLANTS.values()]
    classes += [c.parameters for c in (*CONTROLLERS.values(), *extra_controllers)]
    for cls in dict.fromkeys(classes):  # each dataclass once, in order
        for f in fields(cls):
            owners.setdefault(f.name, []).append(cls)
    return owners


def _add_parameter_options(parser: argparse.ArgumentParser, extra_controllers=()) -> None:
    """``--m-s``, ``--k1``, ``--c-sky``, ``--omega-a`` … : every parameter of every plant and
    controller, by name (each applies to the plant or controller that declares it)."""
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
    for name, classes in _parameter_owners(extra_controllers).items():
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
        group.add_argument(flag, dest=name, type=_real(name), metavar="X",
                           help=f"[{cls.unit(name) or '1'}] in {allowed}{shown} ({where})"
                           .replace("%", "%%"))


def _given(args, cls) -> dict:
    return {f.name: getattr(args, f.name) for f in fields(cls)
            if getattr(args, f.name, None) is not None}


def _loop(args, controller: str | None = None, road_name: str = "bump"):
    """The ClosedLoop of the command line: the plant and controller named, their
    parameters from the flags, the settings from the run options. A parameter flag that
    neither declares is an error (it would silently do nothing)."""
    from workbench.closed_loop import ClosedLoop
    plant = get_plant(getattr(args, "plant", "quarter-car"))
    law = get_controller(controller or args.controller)
    declared = {*plant.parameter_names(), *law.parameter_names()}
    stray = [n for n in _parameter_owners((law,)) if getattr(args, n, None) is not None
             and n not in declared]
    if stray:
        flags = ", ".join(f"--{n.replace('_', '-')}" for n in stray)
        raise ValueError(f"{flags}: not a parameter of controller {law.name!r} or plant "
                         f"{plant.name!r} (theirs: "
                         f"{', '.join(sorted(declared)) or 'none'})")
    return ClosedLoop(plant, law, plant.parameters(**_given(args, plant.parameters)),
                      law.parameters(**_given(args, law.parameters)),
                      _settings(args, road_name))


def _plugins_named(argv) -> list:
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


def _controller_name(text: str) -> str:
    """A built-in controller's name or a plug-in ``PATH.py:NAME`` (loaded, checked)."""
    try:
        get_controller(text)
        return text
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _settings(args, road_name: str) -> SimulationSettings:
    if not hasattr(args, "dt"):  # commands without run options: the defaults
        return SimulationSettings()
    duration = args.duration
    if duration is None:
        duration = default_duration(road_name)
    return SimulationSettings(dt=args.dt, control_period=args.control_period, tau=args.tau,
                              duration=duration)


def _real(name: str):
    """The argparse ``type`` of a real option: ASCII decimal notation, finite, not a
    subnormal (:func:`workbench.core.numerals.parse_real`: Python's ``float`` would take
    ``'１２'``, ``'1_0'``, ``nan``), the error naming ``name``."""
    def parse(text: str) -> float:
        try:
            return parse_real(text, name)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = name
    return parse


#: Most repetitions of a run (``--repeat``): enough for a stable median.
MAX_REPEAT = 1000
#: Largest seed: numpy's and the NetCDF files' 64-bit integers hold it.
MAX_SEED = 2**63 - 1
#: Most frequencies of ``freq --points`` (far beyond any memory budget, which refuses
#: them first; the bound keeps the estimate a float).
MAX_POINTS = 10**12


def _max_order() -> int:
    from workbench.lti.delay_certificate import MAX_ORDER
    return MAX_ORDER


def _max_workers() -> int:
    """The bound of sweep's ``--workers`` and calibrate's ``--threads``: one place."""
    from workbench.explore.sweep import MAX_WORKERS
    return MAX_WORKERS


def _integer(name: str, low: int, high=None):
    """The argparse ``type`` of an integer option in ``[low, high]``: ASCII digits only
    (:func:`workbench.core.numerals.parse_integer`; ``int`` would take ``'１２'`` and
    ``'1_0'``), one message for every bad text, naming ``name`` and the range. ``high``
    may be a function giving it (a bound of a module imported only when it is needed)."""
    def parse(text: str) -> int:
        top = high() if callable(high) else high
        shown = "2^63 - 1" if top == MAX_SEED else top
        allowed = f">= {low}" if top is None else f"in [{low}, {shown}]"
        try:
            value = parse_integer(text, name)
        except ValueError:
            value = None
        if value is None or value < low or (top is not None and value > top):
            raise argparse.ArgumentTypeError(f"{name} must be an integer {allowed} "
                                             f"(got {text!r})")
        return value
    parse.__name__ = name
    return parse


def _add_run_options(parser, with_road: bool = True, with_backend: bool = True) -> None:
    if with_road:
        parser.add_argument("--road", default="bump", choices=ROAD_NAMES,
                            help="road profile (default bump, Eq. 20)")
        parser.add_argument("--speed", type=_real("speed"), help="vehicle speed on iso-* "
                            "roads [m/s] (default 19, see "
                            "workbench.roads.profiles.DEFAULT_ISO_SPEED)")
        parser.add_argument("--seed", type=_integer("seed", 0, MAX_SEED),
                            help="seed of an iso-* road (default 1)")
    parser.add_argument("--tau", type=_real("tau"), default=0.01, help="actuator delay [s] "
                        "(default 0.01)")
    parser.add_argument("--dt", type=_real("dt"), default=1e-4,
                        help="RK4 step [s] (default 1e-4)")
    parser.add_argument("--control-period", type=_real("control_period"),
                        help="controller period [s] (default dt)")
    parser.add_argument("--duration", type=_real("duration"), help="horizon [s] (default 5 "
                        "for the bump, "
                        f"{DEFAULT_ISO_DURATION:g} for iso-* roads)")
    if not with_backend:
        return
    parser.add_argument("--backend", default="python", choices=["python", "casadi", "c"],
                        help="simulation backend: python (reference loop, default), casadi "
                        "(casadi's virtual machine), c (generated C, compiled once per "
                        "parameter set)")


def _cmd_simulate(args) -> int:
    from workbench.sim.metrics import comfort
    from workbench.sim.simulation import simulate
    loop = _loop(args, road_name=args.road)
    settings = loop.settings
    from workbench.roads.profiles import make_road
    road = make_road(args.road, args.speed, args.seed, duration=settings.duration)
    if args.out is not None:  # a bad suffix, target or directory: refused before the work
        from workbench.explore.exports import check_output_file
        check_output_file(args.out, "out", (".csv", ".nc"), "the time-series file")
    walls = []
    result = None
    for _ in range(args.repeat):
        result = simulate(loop, road, backend=args.backend, reference=args.reference)
        walls.append(result.wall_seconds)
    warnings = result.warnings()
    if not result.diverged:  # null comfort metrics say why
        from workbench.sim.comfort import weighting_unavailable_reason
        reason = weighting_unavailable_reason(settings.dt)
        if reason:
            warnings = [*warnings, reason]
    out = {
        "controller": args.controller, "plant": loop.plant.name, "road": args.road,
        "backend": args.backend,
        "parameters": result.parameters(),
        "metrics": result.metrics(),
        "comfort": None,
        "constraints": result.constraints(),
        "warnings": warnings,
        "diverged": result.diverged, "diverged_at": result.diverged_at,
        "wall_seconds_per_run": statistics.median(walls),
        "repeat": args.repeat,
        "road_details": road.as_dict(),
        "reference": args.reference or "0",
        "steps": int(result.t.size),
    }
    out["comfort"] = comfort(out["metrics"], settings.duration)
    if args.out is not None:
        from workbench.explore.exports import write_time_series
        write_time_series(args.out, result, {
            "controller": args.controller, "plant": loop.plant.name, "road": args.road,
            "backend": args.backend, "parameters": out["parameters"],
            "metrics": out["metrics"], "diverged": result.diverged}, name="out")
        print(f"wrote {result.t.size} samples to {args.out}", file=sys.stderr)
    if args.json:
        print(dumps(out, indent=2))
        return 0
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"{result.controller.label} on {args.road}, {loop.plant.label} "
          f"({settings.duration:g} s, dt {settings.dt:g} s, tau {settings.tau:g} s, "
          f"backend {args.backend})")
    if result.diverged:
        print(f"  DIVERGED at t = {result.diverged_at:.4f} s")
    for key, value in out["metrics"].items():
        print(f"  {key:30s} {'n/a' if value is None else f'{value:.6g}'}")
    if out["comfort"] is not None:
        band = out["comfort"]
        print(f"  comfort (ISO 2631-1 C.2.3)     {band['label']}")
        if not band["basic_method_sufficient"]:
            print(f"    {band['reason']} (the band of the RMS alone, withheld: "
                  f"{' / '.join(band['rms_bands'])})")
    for key, ok in out["constraints"].items():
        print(f"  constraint {key:19s} {'satisfied' if ok else 'VIOLATED'}")
    print(f"  wall time per run {out['wall_seconds_per_run']:.4f} s "
          f"(median of {args.repeat})")
    return 0


def _cmd_table3(args) -> int:
    from workbench.paper.table3 import compute_table3
    loop = _loop(args, "adaptive")
    vehicle, gains = loop.plant_params, loop.controller_params
    if args.csv is not None:
        _check_csv_target(args.csv)
    table = compute_table3(vehicle, gains, backend=args.backend,
                           progress=not args.json and sys.stderr.isatty())
    if args.csv is not None:
        from workbench.core.output_file import write_file
        write_file(args.csv, lambda handle: handle.write(table.to_csv()), name="csv")
        print(f"wrote {args.csv}", file=sys.stderr)
    print(dumps(table.as_dict(), indent=2) if args.json else table.to_markdown(),
          end="" if not args.json else "\n")
    return 0


def _check_csv_target(path: str) -> None:
    """``--csv FILE``: a ``.csv`` name, a target that may be replaced (an existing regular
    file is) and an existing directory, before the work."""
    from workbench.explore.exports import check_output_file
    check_output_file(path, "csv", (".csv",))


def _cmd_road(args) -> int:
    from workbench.core.memory import BYTES_PER_ROAD_SAMPLE, require_fits
    from workbench.explore.exports import check_output_file, write_road_csv
    # The suffix, the target and its directory before any work (as every single file).
    check_output_file(args.out, "out", (".csv",), "the road profile")
    if not 1e-9 <= args.step <= 1:
        raise ValueError(f"step must be in [1e-09, 1] s (got {args.step!r})")
    if args.duration is not None:
        SETTINGS_RANGES["duration"].check("duration", args.duration)
    duration = args.duration or default_duration(args.road)
    count = round(duration / args.step) + 1
    require_fits(BYTES_PER_ROAD_SAMPLE * count, "duration/step",
                 f"a profile of {count} samples")
    from workbench.roads.profiles import make_road
    road = make_road(args.road, args.speed, args.seed, duration=duration)
    write_road_csv(args.out, road, args.step, count, name="out")
    print(f"wrote {count} samples of {args.road} to {args.out}", file=sys.stderr)
    return 0


def _cmd_derive(args) -> int:
    from workbench.core.extras import require
    require("certify", "derive (its certified delay bounds)")  # before the checks run
    from workbench import derivations
    from workbench.derivations.checks import Check, format_table
    document = derivations.run()
    if args.json:
        print(dumps(document, indent=2))
        return 0
    checks = [Check(**c) for c in document["checks"]]
    print(format_table(checks))
    counts = {v: sum(c.verdict == v for c in checks)
              for v in ("holds", "holds-if", "fails", "not-established")}
    print("\n" + ", ".join(f"{n} {v}" for v, n in counts.items())
          + f" — {document['seconds']:.1f} s")
    return 0


@contextlib.contextmanager
def _scratch_copy(package: Path, option: str):
    """A copy of ``package`` in a new directory under ``$TMPDIR``, removed on exit: the
    builds of ``--verify`` and ``--target`` leave no objects in the user's directory. An
    ``OSError`` of the copy or the build (no usable ``$TMPDIR``, a full or read-only
    one) is one line naming ``option``; the package itself is already complete."""
    import shutil
    import tempfile

    from workbench.core.output_file import failure_reason
    try:
        scratch = tempfile.mkdtemp(prefix="workbench-build-")
    except OSError as exc:
        raise ValueError(f"{option}: no scratch directory to build in "
                         f"({failure_reason(exc)}); set TMPDIR to a writable directory"
                         ) from None
    try:
        copy = Path(scratch) / "package"
        shutil.copytree(package, copy)
        yield copy
    except OSError as exc:
        raise ValueError(f"{option}: cannot build in the scratch directory {scratch} "
                         f"({failure_reason(exc)}); set TMPDIR to a writable directory "
                         "with space (the package in --out is complete)") from None
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _cmd_codegen(args) -> int:
    from workbench.codegen.package import PACKAGE_FILES, build_demo, run_demo, write_package
    if not args.out.strip():  # Path("") is the working directory: never write there by accident
        raise ValueError("out: the package directory is empty (give --out DIR)")
    loop = _loop(args)
    out = write_package(Path(args.out), loop, args.precision, name="out")
    print(f"wrote {len(PACKAGE_FILES)} files ({args.precision}) to {out}: "
          f"{', '.join(PACKAGE_FILES)}")
    if args.verify:
        from workbench.sim.simulation import simulate
        # Built in a copy: the user's DIR gets no demo binaries or objects from us.
        with _scratch_copy(out, "verify") as copy:
            demo = run_demo(build_demo(copy, "demo"))
        reference = simulate(loop, "bump").metrics()["rms_sprung_acc"]

        def gap(value):
            if reference is None or not math.isfinite(value):
                return "diverged" if reference is None else "not finite"
            return f"relative gap {abs(value / reference - 1):.2e}"
        shown = "diverged" if reference is None else f"{reference:.17g}"
        print(f"python backend rms_sprung_acc = {shown}")
        print(f"{'demo (' + args.precision + ')':<15}rms_sprung_acc = "
              f"{demo['rms_sprung_acc']:.17g} ({gap(demo['rms_sprung_acc'])})")
    if args.target == "cortex-m4f":
        from workbench.codegen.firmware_build import build_firmware
        with _scratch_copy(out, "target") as copy:  # the objects stay out of DIR
            built = build_firmware(copy)
        sizes = built["controller"]
        print(f"Cortex-M4F ({args.precision}, arm-none-eabi-gcc -O2): controller text "
              f"{sizes['text']} B, data {sizes['data']} B, bss {sizes['bss']} B; RAM per "
              f"controller (struct and ring) {built['ram_bytes']} B; stack per step "
              f"{built['stack_per_step_bytes']} B ({' > '.join(built['stack_path'])}); "
              f"linked firmware.elf text {built['elf']['text']} B")
        helpers = built["double_symbols"]
        print("double-precision helpers: " + (", ".join(helpers) if helpers else "none"))
        if args.precision == "float" and helpers:
            raise ValueError("the float build links double-precision helpers: "
                             + ", ".join(helpers))
        print("(make firmware in the package builds the same objects)")
    return 0


_LINEARISATION = ("at rest: x = 0, road = 0, x1r = 0, the law's memory frozen at its initial "
                  "value (the paper's laws: theta_hat frozen at theta_hat0, adaptation off)")


def _linear_parameters(loop, tau: float) -> dict:
    return {**loop.plant_params.as_dict(), **loop.controller_params.as_dict(), **loop.law.reported,
            "tau": tau, "plant": loop.plant.name, "linearisation": _LINEARISATION}


def _check_frequency_options(args) -> None:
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


def _check_freq_files(args) -> None:
    """``--out FILE.csv`` and ``--plot FILE.png|.svg``: a bad suffix, target or directory
    refused before the work."""
    from workbench.explore.exports import check_output_file
    for option, path, allowed in (("out", args.out, (".csv",)),
                                  ("plot", args.plot, (".png", ".svg"))):
        if path is not None:
            check_output_file(path, option, allowed)


def _write_freq_files(args, responses: dict, omega, labels: dict, title: str) -> None:
    from workbench.explore.exports import bode_figure, write_figure, write_frequency_csv
    if args.out is not None:
        write_frequency_csv(args.out, responses, omega, name="out")
        print(f"wrote {args.out}", file=sys.stderr)
    if args.plot is not None:
        write_figure(args.plot, bode_figure(responses, omega, labels, title), name="plot")
        print(f"wrote {args.plot}", file=sys.stderr)


def _cmd_freq(args) -> int:
    import numpy as np

    from workbench.paper.frequency_study import (
        fig3_responses,
        loop_responses,
        magnitudes,
        phases_deg,
        response_peaks,
    )
    _check_frequency_options(args)
    _check_freq_files(args)
    omega = np.geomspace(args.omega_min, args.omega_max, args.points)
    if args.controller is not None:  # one loop, any controller the linearisation supports
        loop = _loop(args)
        study = loop_responses(loop, omega, args.tau, args.pade_order)
        order, exact, pade = study["pade_order"], study["exact"], study["pade"]
        _write_freq_files(args, {args.controller: {"exact": exact, "pade": pade}}, omega,
                          {args.controller: loop.controller.label},
                          f"{loop.controller.label}, {loop.plant.label}: responses per metre "
                          f"of road, τ = {args.tau:g} s, Padé order {order}")
        if args.json:
            print(dumps({"omega": omega, "pade_order": order,
                         "controller": args.controller, "plant": loop.plant.name,
                         "parameters": _linear_parameters(loop, args.tau),
                         "responses": magnitudes(pade), "exact": magnitudes(exact),
                         "phase_deg": phases_deg(pade), "exact_phase_deg": phases_deg(exact)}))
            return 0
        print(f"Frequency responses |y/q| of {loop.controller.label} on {loop.plant.label}, "
              f"{args.points} points {args.omega_min:g}-{args.omega_max:g} rad/s, exact delay "
              f"(peak over the band):")
        for name, (peak, where) in response_peaks(exact, omega).items():
            print(f"  {name:18s} peak {peak:.4g} at {where:.4g} rad/s")
        return 0
    loop = _loop(args, "adaptive")
    data = fig3_responses(omega, args.pade_order, loop.plant_params, loop.controller_params,
                          args.tau)
    complex_responses = data["complex"]
    _write_freq_files(args, complex_responses, omega, data["labels"],
                      f"Fig. 3: responses per metre of road, τ = {args.tau:g} s, Padé "
                      f"order {data['pade_order']} (dashed) and exact (solid)")
    if args.json:
        print(dumps({"omega": omega, "pade_order": data["pade_order"],
                     "parameters": _linear_parameters(loop, args.tau),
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


#: Gain margins above this [dB] are counted, not listed, in the text of ``margin`` (the
#: delay wraps the phase without end: a crossing every 2π/τ rad/s, each far from 0 dB).
_LISTED_GAIN_DB = 20.0


def _cmd_margin(args) -> int:
    from workbench.lti.margins import margin_summary
    from workbench.paper.published import PAPER_CONTROLLERS
    names = args.controller.split(",") if args.controller else \
        [n for n in PAPER_CONTROLLERS if n != "passive"]
    band = (args.omega_min, args.omega_max)
    if not (1e-6 <= band[0] < band[1] <= 1e9):
        raise ValueError(f"omega_min and omega_max must satisfy 1e-6 <= omega_min < "
                         f"omega_max <= 1e9 rad/s (got {band[0]}, {band[1]})")
    settings = SimulationSettings(tau=args.tau)  # the loop of the classical margins
    out = {name: margin_summary(_loop(args, name).replace(settings=settings),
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
        lm = m["loop_margins"]
        if lm["reason"]:
            print(f"  {name:16s} none: {lm['reason']}")
            continue
        print(f"  {name:16s} closed loop {'stable' if lm['stable'] else 'UNSTABLE'} at "
              f"tau = {args.tau:g} s")
        listed = [g for g in lm["gain_margins"] if abs(g["gain_db"]) <= _LISTED_GAIN_DB]
        more = len(lm["gain_margins"]) - len(listed)
        gains = "; ".join(f"{g['gain']:.4g} ({g['gain_db']:+.2f} dB) at {g['omega']:.4g} rad/s"
                          for g in listed) or "none listed"
        if more:
            gains += f"; and {more} more beyond ±{_LISTED_GAIN_DB:g} dB (--json)"
        print(f"    gain margins     {gains}")
        phases = "; ".join(f"{p['phase_deg']:.2f}° at {p['omega']:.4g} rad/s (delay margin "
                           f"{p['delay_margin']:.4g} s)" for p in lm["phase_margins"])
        print(f"    phase margins    {phases or 'none (no gain crossover in the band)'}")
        if lm["stability_margin"] is not None:
            print(f"    stability margin min|1 + L| = {lm['stability_margin']:.4g} at "
                  f"{lm['stability_margin_frequency']:.4g} rad/s")
    return 0


def _cmd_roots(args) -> int:
    from workbench.lti.linear_loop import linearize
    from workbench.lti.spectral_roots import characteristic_roots
    if not 1 <= args.count <= 200:
        raise ValueError(f"count must be an integer in [1, 200] (got {args.count})")
    loop = _loop(args)
    roots = characteristic_roots(linearize(loop, args.tau), args.tau, count=args.count)
    out = {**roots, "controller": args.controller, "plant": loop.plant.name,
           "method": "Chebyshev collocation of the infinitesimal generator (Breda-Maset-"
                     "Vermiglio), each root polished by Newton's method on det(sI - A - "
                     "A_d e^{-s tau}), counted by the argument principle",
           "parameters": _linear_parameters(loop, args.tau)}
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


#: The loops ``certify`` certifies by default: the paper's controlled loops and the
#: baselines the linearisation supports.
_CERTIFIED = ("adaptive", "adaptive-nocomp", "skyhook", "lqr")
#: Largest system ``certify --system`` accepts (the LMI has (N + 3)·n rows).
_MAX_SYSTEM_STATES = 12
#: Largest magnitude of an entry of ``--system``'s matrices: sums, norms and the squares
#: in the LMI blocks stay finite (1e308 + 1e308 overflows).
_MAX_SYSTEM_ENTRY = 1e100


#: Largest ``--system`` file [bytes].
_MAX_SYSTEM_BYTES = 1_000_000
#: Deepest nesting of ``--system``'s JSON (the document needs 3: object, rows, entries).
_MAX_SYSTEM_DEPTH = 16


def _read_system(path: str):
    """``(A, Ad)`` from a JSON file ``{"A": [[…]], "Ad": [[…]]}`` (checked, never run).

    Every failure is ``ValueError`` ``system: FILE: …``. The JSON is bounded before and
    while it is parsed, not by what Python's parser happens to survive: at most 1 MB
    (read so, even if the file grows), nesting at most :data:`_MAX_SYSTEM_DEPTH` deep
    (checked before parsing: ``json`` recurses), every number read by
    :func:`workbench.core.numerals.parse_real` as it is met (at most ``MAX_DIGITS``
    characters, finite, no subnormal: a 401-digit integer would overflow the float
    conversion, a 5000-digit one Python's integer limit), no ``NaN``/``Infinity``.
    """
    import json

    import numpy as np

    from workbench.core.output_file import failure_reason
    where = f"system: {path!r}"
    file = Path(path)
    try:
        if not file.is_file():
            raise ValueError(f"{where} is not a readable file")
        with open(file, "rb") as handle:
            data = handle.read(_MAX_SYSTEM_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"{where}: cannot read it ({failure_reason(exc)})") from None
    if len(data) > _MAX_SYSTEM_BYTES:
        raise ValueError(f"{where} is larger than 1 MB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where} is not JSON (not UTF-8 text: {exc.reason} at byte "
                         f"{exc.start})") from None
    depth = _json_depth(text)
    if depth > _MAX_SYSTEM_DEPTH:
        raise ValueError(f"{where}: JSON nested {depth} levels deep (at most "
                         f"{_MAX_SYSTEM_DEPTH}; the system needs 3)")

    def number(token: str) -> float:
        if len(token) > MAX_DIGITS:
            raise ValueError(f"{where}: a number of {len(token)} characters (at most "
                             f"{MAX_DIGITS})")
        try:
            return parse_real(token, "an entry")
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    def constant(token: str):
        raise ValueError(f"{where}: {token} is not a JSON number (the entries must be "
                         "finite)")
    try:
        doc = json.loads(text, parse_int=number, parse_float=number,
                         parse_constant=constant)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where} is not JSON ({exc})") from None
    except RecursionError:  # not reached after the depth check; never a traceback
        raise ValueError(f"{where}: JSON nested too deep") from None
    if not (isinstance(doc, dict) and {"A", "Ad"} <= doc.keys()):
        raise ValueError(f"{where} must hold an object {{\"A\": [[...]], \"Ad\": [[...]]}}")
    matrices = []
    for key in ("A", "Ad"):
        value = doc[key]
        rows = value if isinstance(value, list) else None
        if not (rows and len(rows) <= _MAX_SYSTEM_STATES
                and all(isinstance(r, list) and len(r) == len(rows) for r in rows)
                and all(isinstance(v, float) and math.isfinite(v) for r in rows for v in r)):
            raise ValueError(f"{where}: {key} must be a square list of lists of finite "
                             f"numbers, 1 to {_MAX_SYSTEM_STATES} rows")
        matrices.append(np.array(rows, dtype=float))
    a, ad = matrices
    if a.shape != ad.shape:
        raise ValueError(f"{where}: A and Ad must have one shape, n × n with n in "
                         f"[1, {_MAX_SYSTEM_STATES}] (got {a.shape} and {ad.shape})")
    largest = max(float(np.max(np.abs(a))), float(np.max(np.abs(ad))))
    if largest > _MAX_SYSTEM_ENTRY:
        raise ValueError(f"{where}: entries of A and Ad must have magnitude <= "
                         f"{_MAX_SYSTEM_ENTRY:g} (got {largest:g}; larger ones overflow "
                         "A + Ad and the LMI blocks)")
    return a, ad


def _json_depth(text: str) -> int:
    """Deepest nesting of arrays and objects in JSON ``text`` (brackets inside strings
    not counted), found without parsing: one pass, no recursion, linear time (a string
    runs to its closing quote or, unterminated, to the end: the regex never retries)."""
    import re
    depth = deepest = 0
    for token in re.finditer(r'"(?:[^"\\]|\\.)*"?|[][{}]', text):
        character = token.group()[0]
        if character in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif character in "]}":
            depth -= 1
    return deepest


def _orders_table(orders: dict) -> list[str]:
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
    return {**doc, "orders": {n: {k: v for k, v in b.items() if k != "certificate"}
                              for n, b in doc.get("orders", {}).items()}}


def _cmd_certify(args) -> int:
    from workbench.lti.delay_certificate import MAX_ORDER, certified_bound, certify_loop
    from workbench.lti.linear_loop import linearize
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
        a, ad = _read_system(args.system)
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
    names = args.controller.split(",") if args.controller else list(_CERTIFIED)
    certificates = {}
    for name in names:
        loop = _loop(args, name)
        try:
            linear = linearize(loop)
        except ValueError as exc:  # a law the linearisation refuses: no certificate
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


def _cmd_compare(args) -> int:
    from workbench.explore.compare import compare
    names = args.controller.split(",") if args.controller else None
    if names:
        for name in names:
            get_controller(name)  # a bad name: one error line before any work
    if args.out is not None:
        from workbench.explore.exports import check_output_file
        check_output_file(args.out, "out", (".png",), "the figure")
    if args.csv is not None:
        _check_csv_target(args.csv)
    comparison = compare(names, plant=args.plant, backend=args.backend,
                         progress=not args.json and sys.stderr.isatty())
    if args.csv is not None:
        from workbench.core.output_file import write_file
        write_file(args.csv, lambda handle: handle.write(comparison.to_csv()), name="csv")
        print(f"wrote {args.csv}", file=sys.stderr)
    if args.out is not None:
        import matplotlib.pyplot as plt

        from workbench.core.output_file import write_file
        fig = comparison.figure()
        try:
            write_file(args.out, lambda handle: fig.savefig(handle, dpi=110, format="png"),
                       binary=True, name="out")
        finally:
            plt.close(fig)
    if args.json:
        print(comparison.to_json())
        return 0
    print(comparison.to_markdown(), end="")
    for finding in comparison.findings():
        print(f"- {finding}")
    return 0


def _cmd_sweep(args) -> int:
    from workbench.core.params import SimulationSettings
    from workbench.explore.exports import check_suffix
    from workbench.explore.sweep import SweepSpec, parse_axis, parse_random, parse_seeds, run_sweep
    check_suffix(args.out, "out", (".nc",), "the sweep's file")  # its target: run_sweep's
    if args.csv is not None:
        check_suffix(args.csv, "csv", (".csv",), "the table")
    names = tuple(n for n in args.controller.split(",") if n)
    for name in names:
        get_controller(name)  # a bad name: one error line before any work
    if args.road not in ROAD_NAMES:
        raise ValueError(f"road must be one of {', '.join(ROAD_NAMES)} (got {args.road!r})")
    fixed = {f.name: getattr(args, f.name) for f in fields(SimulationSettings)
             if getattr(args, f.name, None) is not None}
    for name in _parameter_owners(_plugins_named(args.argv)):
        if getattr(args, name, None) is not None:
            fixed[name] = getattr(args, name)
    if args.speed is not None:
        fixed["speed"] = args.speed
    axes = tuple(parse_axis("grid", g) for g in args.grid or ()) + \
        tuple(parse_axis("values", v) for v in args.values or ())
    random = tuple(parse_random(r) for r in args.random or ())
    if random and args.samples is None:
        raise ValueError("samples: --random needs --samples N (an integer >= 1)")
    if args.seed is not None and args.seeds:
        raise ValueError("seed: give a road seed (--seed) or a seed axis (--seeds), not both")
    seeds = parse_seeds(args.seeds) if args.seeds else (
        (args.seed,) if args.seed is not None else ())
    spec = SweepSpec(controllers=names, plant=args.plant, road=args.road,
                     backend=args.backend, axes=axes, random=random,
                     samples=args.samples or 0, sampler=args.sampler,
                     sample_seed=args.sample_seed or 0, seeds=seeds, fixed=fixed,
                     reference=args.reference or "")
    def announce(count: int) -> None:  # once run_sweep's checks have all passed
        sizes = " × ".join(f"{k} {n}" for k, n in spec.sizes().items())
        print(f"sweep: {count} runs ({sizes}), backend {args.backend}", file=sys.stderr)

    # The command as it defines the results: how it is run (resumed, on which workers or
    # cluster) is left out, so a resumed sweep writes the file an uninterrupted one would.
    how = {"--resume": 0, "--workers": 1, "--scheduler": 1}
    shown, skip = [], 0
    for word in args.argv:
        option = word.split("=", 1)[0]
        if skip:
            skip -= 1
        elif option in how:
            skip = how[option] if "=" not in word else 0
        else:
            shown.append(word)
    dataset = run_sweep(spec, Path(args.out), csv=Path(args.csv) if args.csv else None,
                        resume=args.resume, scheduler=args.scheduler, workers=args.workers,
                        progress=not args.json and sys.stderr.isatty(),
                        command="workbench " + " ".join(shown), announce=announce)
    count = math.prod(int(v) for v in dataset.sizes.values())
    summary = {"out": str(args.out), "csv": args.csv, "runs": count,
               "dims": {k: int(v) for k, v in dataset.sizes.items()},
               "diverged": int(dataset["diverged"].sum()),
               "seconds": float(dataset.attrs["seconds"])}
    if args.json:
        print(dumps(summary, indent=2))
        return 0
    print(f"wrote {args.out}: {count} runs, dims {summary['dims']}, {summary['diverged']} "
          f"diverged, {summary['seconds']:.1f} s")
    return 0


def _cmd_calibrate(args) -> int:
    from workbench.core.extras import require
    from workbench.paper.gain_fit import (
        DEFAULT_BUDGET,
        MAX_BUDGET,
        check_targets,
        fit_gains,
        write_fit,
    )
    require("sweep", "calibrate")  # its global stage is a sweep: before any work
    budget = DEFAULT_BUDGET
    if args.budget is not None:  # one message for every bad budget: fit_gains's
        try:
            budget = parse_integer(args.budget, "budget")
        except ValueError:
            raise ValueError(f"budget must be an integer in [4, {MAX_BUDGET}] (got "
                             f"{args.budget!r})") from None
    # Before minutes of work, not after: one path for both, a file calibrate did not
    # write, an unwritable directory.
    check_targets(args.out, args.samples_out)
    from workbench.explore.exports import check_suffix
    for path, option, suffix, what in ((args.out, "out", ".json", "the result"),
                                       (args.samples_out, "samples_out", ".npz",
                                        "the samples")):
        if path is not None:
            check_suffix(path, option, (suffix,), what)
    # Progress goes to stderr, the JSON to stdout: it follows stderr's terminal only.
    progress = sys.stderr.isatty()
    fit = fit_gains(budget, args.sample_seed, sampler=args.sampler, starts=args.starts,
                    local_evaluations=args.local_evaluations, workers=args.threads,
                    progress=progress)
    if args.out is not None or args.samples_out is not None:
        write_fit(fit, args.out, args.samples_out,
                  command="workbench " + " ".join(args.argv))
    if args.json:
        print(dumps(fit.as_dict(), indent=2))
        return 0
    print(fit.to_markdown(), end="")
    return 0


def _cmd_baselines(args) -> int:
    from workbench.explore.baselines import CRITERION, baseline_study
    from workbench.explore.compare import default_backend
    backend = args.backend or default_backend()
    print(f"searching the baselines' defaults ({CRITERION}); about 80 simulations with the "
          f"{backend} backend", file=sys.stderr)
    doc = baseline_study(backend=backend)
    if args.json:
        print(dumps(doc, indent=2))
        return 0
    print(f"Criterion: {doc['criterion']}.")
    for name in ("skyhook", "lqr"):
        found = doc[name]
        print(f"  {name}: {found['parameter']} = {found['value']:g} (optimum before rounding "
              f"{found['optimum']:.6g}; comfort monotone: {found['comfort_monotone']}, "
              f"travel binding: {found['travel_binding']})")
    for c, m in doc["margins"].items():
        print(f"  delay margin {c}: {m['delay_margin']:.4g} s")
    return 0


def _cmd_bench(args) -> int:
    from workbench.benchmark.kernels import format_benchmark, run_benchmark
    if args.startup:
        from workbench.benchmark.startup import format_startup, startup_benchmark
        doc = startup_benchmark(repeat=args.repeat or 7,
                                progress=not args.json and sys.stderr.isatty())
        print(dumps(doc, indent=2) if args.json else format_startup(doc), end="")
        if args.json:
            print()
        return 0
    if args.sweep:
        from workbench.core.extras import require
        require("sweep", "bench --sweep")
        from workbench.benchmark.kernels import format_sweep_benchmark, sweep_benchmark
        doc = sweep_benchmark(progress=not args.json and sys.stderr.isatty())
        print(dumps(doc, indent=2) if args.json else format_sweep_benchmark(doc), end="")
        if args.json:
            print()
        return 0
    loop = _loop(args)
    doc = run_benchmark(repeat=args.repeat or 20, progress=not args.json and sys.stderr.isatty(),
                        loop=loop)
    print(dumps(doc, indent=2) if args.json else format_benchmark(doc), end="")
    if args.json:
        print()
    return 0


def _cmd_reproduce(args) -> int:
    from workbench.core.output_directory import write_errors
    from workbench.report.build import write_report
    # The report builds its directory with new_sibling/replace_directory but writes its
    # files between the studies: a full disk there is one line naming --out.
    with write_errors(Path(args.out), "out"):
        index = write_report(Path(args.out), short=args.short, progress=True)
    print(f"report written: {index}")
    return 0


def _version() -> str:
    from workbench.core.provenance import version
    return version()


#: The release that removes the deprecated option names (CHANGELOG.md lists them).
ALIASES_REMOVED_IN = "0.3.0"


def _given_once(parser, namespace, dest: str, option: str) -> None:
    """Refuse a value given twice under an option's two names (which would win?)."""
    given = namespace.__dict__.setdefault("_given_names", {})
    if dest in given and given[dest] != option:
        parser.error(f"{given[dest]} and {option} are one option ({dest}): give it once")
    given[dest] = option


class _RenamedOption(argparse._StoreAction):
    """An option that has a former name (:class:`_DeprecatedAlias`): it stores as usual
    and refuses to be given together with that name."""

    def __call__(self, parser, namespace, values, option_string=None):
        _given_once(parser, namespace, self.dest, option_string)
        setattr(namespace, self.dest, values)


class _DeprecatedAlias(_RenamedOption):
    """An option's former name, kept for a release: it stores what the new name stores and
    says so in one line on stderr."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        _given_once(parser, namespace, self.dest, option_string)  # before the warning
        print(f"warning: {option_string} is deprecated, use {self.new} (the old name goes "
              f"in {ALIASES_REMOVED_IN})", file=sys.stderr)
        super().__call__(parser, namespace, values, option_string)


def _deprecated_alias(parser, old: str, new: str, dest: str, type=None) -> None:
    """Accept ``old`` for ``new`` (hidden from --help; :class:`_DeprecatedAlias`)."""
    parser.add_argument(old, dest=dest, type=type, action=_DeprecatedAlias, new=new,
                        default=argparse.SUPPRESS, help=argparse.SUPPRESS)


class _VersionAction(argparse.Action):
    """``--version``: ``workbench.__version__`` (the one definition, which the package's
    metadata is built from)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help=None):
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} {_version()}")
        parser.exit()


def _add_controller_options(parser, default: str = "adaptive") -> None:
    names = ", ".join(CONTROLLERS)
    parser.add_argument("--controller", type=_controller_name, default=default,
                        help=f"{names}, or PATH.py:NAME (a plug-in: a Controller named NAME "
                        f"in the Python file PATH.py; default {default})")
    parser.add_argument("--plant", default="quarter-car", choices=list(PLANTS),
                        help="plant (default quarter-car)")


def build_parser(plugins=()) -> argparse.ArgumentParser:
    """The parser; ``plugins``: plug-in controllers whose parameters become flags."""
    parser = _Parser(prog="workbench", description="Control-design workbench for an active "
                     "quarter-car suspension with actuator delay (Yao et al., J. "
                     "Vibroengineering 21(3), 2019): simulate, verify, generate C, analyse.")
    parser.add_argument("--version", action=_VersionAction,
                        help="show the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="one time-domain run")
    _add_controller_options(p)
    _add_run_options(p)
    p.add_argument("--reference", help="x1r(t) [m], an expression in t: numbers, t, pi, "
                   "+ - * / ^, sin cos tan exp log sqrt tanh abs min max (default 0)")
    p.add_argument("--repeat", type=_integer("repeat", 1, MAX_REPEAT), default=1,
                   help="run N times; report the median wall time per run")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.add_argument("--out", metavar="FILE", help="also write the time series (t, states, "
                   "q, u, u_applied, the controller's signals, the outputs): FILE.csv "
                   "(header 'name [unit]') or FILE.nc (NetCDF, units as attributes)")
    _add_parameter_options(p, plugins)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("table3", help="the paper's Table 3 beside the workbench's")
    p.add_argument("--backend", default="python", choices=["python", "casadi", "c"])
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.add_argument("--csv", metavar="FILE.csv", help="also write the cells (with the "
                   "ISO 2631-1 comfort metrics) as CSV")
    _add_parameter_options(p, plugins)
    p.set_defaults(func=_cmd_table3)

    p = sub.add_parser("road", help="write a road profile (t, q, qdot) as CSV")
    p.add_argument("--road", default="bump", choices=ROAD_NAMES)
    p.add_argument("--speed", type=_real("speed"), help="vehicle speed on iso-* roads [m/s]")
    p.add_argument("--seed", type=_integer("seed", 0, MAX_SEED),
                   help="seed of an iso-* road (default 1)")
    p.add_argument("--duration", type=_real("duration"), help="length [s] (default 5 bump, "
                   f"{DEFAULT_ISO_DURATION:g} iso)")
    p.add_argument("--step", type=_real("step"), default=1e-3,
                   help="sample step [s] (default 1e-3)")
    p.add_argument("--out", required=True, metavar="FILE.csv", help="CSV file to write")
    p.set_defaults(func=_cmd_road)

    p = sub.add_parser("derive", help="symbolic checks of Eqs. 1-19, a verdict per claim")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.set_defaults(func=_cmd_derive)

    p = sub.add_parser("codegen", help="C package of the plant and the controller, with a "
                       "Makefile and a demo")
    p.add_argument("--out", required=True, help="directory to write (its own files "
                   "replaced on a rerun; other files kept)")
    _add_controller_options(p)
    _add_run_options(p, with_road=False, with_backend=False)
    p.add_argument("--precision", default="double", choices=["double", "float"],
                   help="the controller's real type (default double; float on an MCU with a "
                   "single-precision FPU, e.g. Cortex-M4F)")
    p.add_argument("--target", default="host", choices=["host", "cortex-m4f"],
                   help="cortex-m4f: also cross-compile the controller (arm-none-eabi-gcc) "
                   "and report its size, stack per step and any double-precision helper")
    p.add_argument("--verify", action="store_true", help="build and run the demo and compare "
                   "with the python backend")
    _add_parameter_options(p, plugins)
    p.set_defaults(func=_cmd_codegen)

    p = sub.add_parser("freq", help="frequency responses (Fig. 3), Padé and exact delay, "
                       "and the claims of Section 3.1")
    p.add_argument("--pade-order", type=_integer("pade_order", 1), default=None,
                   help="Padé order (default: the lowest within 1 %% of exact, 1-1000 rad/s)")
    # --points: also refused beyond MAX_POINTS and the memory budget, with the other
    # options' checks.
    p.add_argument("--points", type=_integer("points", 2), default=1000,
                   help="frequencies (default 1000)")
    p.add_argument("--omega-min", type=_real("omega_min"), default=1.0,
                   help="rad/s (default 1)")
    p.add_argument("--omega-max", type=_real("omega_max"), default=1000.0,
                   help="rad/s (default 1000)")
    p.add_argument("--tau", type=_real("tau"), default=0.01, help="delay [s] (default 0.01)")
    p.add_argument("--controller", type=_controller_name, default=None,
                   help="one controller's responses (default: the paper's three cases, "
                   "Fig. 3, and the claims of Section 3.1)")
    p.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.add_argument("--out", metavar="FILE.csv", help="also write the responses as a long "
                   "table controller,model,output,omega,magnitude,phase_deg (model exact or "
                   "pade; omega [rad/s], magnitude per metre of road, phase unwrapped [deg])")
    p.add_argument("--plot", metavar="FILE", help="also write a Bode figure (magnitude and "
                   "phase rows): FILE.png or FILE.svg")
    _add_parameter_options(p, plugins)
    p.set_defaults(func=_cmd_freq)

    p = sub.add_parser("margin", help="delay margin of each controller (exact delay), and "
                       "every gain, phase and delay margin of the loop at the actuator")
    p.add_argument("--controller", default=None, help="controller(s), comma-separated "
                   "(default: adaptive,adaptive-nocomp); laws the linearisation does not "
                   "support are an error")
    p.add_argument("--tau", type=_real("tau"), default=0.01, help="actuator delay [s] of the "
                   "loop whose classical margins are reported (default 0.01; the exact "
                   "delay margin does not depend on it)")
    p.add_argument("--omega-min", type=_real("omega_min"), default=1e-2, help="lowest frequency "
                   "searched for crossings [rad/s] (default 0.01)")
    p.add_argument("--omega-max", type=_real("omega_max"), default=1e4, help="highest frequency "
                   "searched for crossings [rad/s] (default 10000)")
    p.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    _add_parameter_options(p, plugins)
    p.set_defaults(func=_cmd_margin)

    p = sub.add_parser("roots", help="rightmost characteristic roots of a linearised loop "
                       "(spectral discretisation, Newton, argument principle)")
    _add_controller_options(p)
    p.add_argument("--tau", type=_real("tau"), default=0.01, help="delay [s], in [1e-290, "
                   "100] (actuator delay and compensation window; default 0.01; beyond a "
                   "few tens of seconds, or far below the loop's time scale, the roots are "
                   "marked unverified: no verdict)")
    p.add_argument("--count", type=_integer("count", 1, 200), default=8,
                   help="roots to report, 1-200 (default 8)")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    _add_parameter_options(p, plugins)
    p.set_defaults(func=_cmd_roots)

    p = sub.add_parser("certify", help="certified delay bounds: Lyapunov-Krasovskii LMIs "
                       "(Bessel-Legendre hierarchy), verified after solving")
    p.add_argument("--controller", default=None, help="controllers, comma-separated "
                   f"(default: {','.join(_CERTIFIED)})")
    p.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    p.add_argument("--system", default=None, metavar="FILE.json",
                   help='instead: any x\' = A x + Ad x(t - tau) from {"A": [[...]], '
                   '"Ad": [[...]]}')
    p.add_argument("--order", type=_integer("order", 0, _max_order), default=2,
                   help="highest Bessel-Legendre order N "
                   "(0 Jensen, 1 Wirtinger, ...; orders 0..N are reported; default 2)")
    p.add_argument("--rtol", type=_real("rtol"), default=1e-4, help="relative width of the "
                   "bisection's last bracket (default 1e-4)")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    _add_parameter_options(p, plugins)
    p.set_defaults(func=_cmd_certify)

    p = sub.add_parser("compare", help="every controller on the bump and the C road: "
                       "comfort, travel, tyre load, constraints, delay margin")
    p.add_argument("--controller", default=None, help="controllers, comma-separated "
                   "(built-in names or PATH.py:NAME; default: every built-in one)")
    p.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    p.add_argument("--backend", default=None, choices=["python", "casadi", "c"],
                   help="simulation backend (default c if a C compiler is installed)")
    p.add_argument("--out", default=None, help="also write the figure to this PNG file")
    p.add_argument("--csv", metavar="FILE.csv", help="also write the table (one row per "
                   "controller and road: every metric, the comfort band, the delay margin) "
                   "as CSV")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("sweep", help="many runs over a grid of any parameters: an xarray "
                       "Dataset in a NetCDF file (dask: local, or --scheduler)")
    p.add_argument("--controller", default="adaptive", help="controllers, comma-separated "
                   "(built-in names or PATH.py:NAME; a dimension)")
    p.add_argument("--plant", default="quarter-car", choices=list(PLANTS))
    p.add_argument("--road", default="bump", help="road (bump, iso-a … iso-h)")
    p.add_argument("--speed", type=_real("speed"), help="vehicle speed on iso-* roads [m/s]")
    p.add_argument("--backend", default="c", choices=["python", "casadi", "c"],
                   help="simulation backend (default c)")
    p.add_argument("--grid", action="append", metavar="NAME=START:STOP:NUM",
                   help="an axis of NUM values from START to STOP (NAME=log:START:STOP:NUM "
                   "for log spacing); repeatable")
    p.add_argument("--values", action="append", metavar="NAME=X,Y,…",
                   help="an axis of the values given; repeatable")
    p.add_argument("--random", action="append", metavar="NAME=LO:HI",
                   help="a parameter sampled in [LO, HI] along the dimension 'sample'; "
                   "repeatable")
    p.add_argument("--samples", type=_integer("samples", 1), help="number of random samples")
    p.add_argument("--sampler", default="sobol", choices=["sobol", "lhs"],
                   help="scipy.stats.qmc sampler (default sobol)")
    p.add_argument("--sample-seed", type=_integer("sample_seed", 0, MAX_SEED),
                   help="seed of the sampler (default 0)")
    p.add_argument("--seed", type=_integer("seed", 0, MAX_SEED), help="seed of an iso-* "
                   "road, as in simulate (a "
                   "dimension 'seed' of one value)")
    p.add_argument("--seeds", help="road seeds A:B (A <= seed < B) or A,B,…: a dimension "
                   "(a negative start: --seeds=-1:3)")
    p.add_argument("--reference", help="x1r(t) [m] of every run, as in simulate (an "
                   "expression in t; default 0)")
    p.add_argument("--tau", type=_real("tau"), help="actuator delay [s] (default 0.01)")
    p.add_argument("--dt", type=_real("dt"), help="RK4 step [s] (default 1e-4)")
    p.add_argument("--control-period", type=_real("control_period"),
                   help="controller period [s] (default dt)")
    p.add_argument("--duration", type=_real("duration"), help="horizon [s] (default 5 for "
                   "the bump, "
                   f"{DEFAULT_ISO_DURATION:g} for iso-* roads)")
    p.add_argument("--out", required=True, help="NetCDF file to write (whole, at the end)")
    p.add_argument("--csv", help="also write the long table (one row per run) as CSV")
    p.add_argument("--resume", action="store_true", help="finish an interrupted sweep with "
                   "the same arguments (its OUT.partial/ directory)")
    p.add_argument("--scheduler", help="address of an existing dask.distributed scheduler, "
                   "tcp://HOST:PORT (default: a local cluster, no server)")
    p.add_argument("--workers", type=_integer("workers", 1, _max_workers),
                   help="local workers (default: cores)")
    p.add_argument("--json", action="store_true", help="a JSON summary on stdout")
    _add_parameter_options(p, plugins)
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("calibrate", help="the Table 2 inverse problem: the controller "
                       "parameters closest to Table 3's controlled cells, the floor, the "
                       "sensitivities (minutes)")
    p.add_argument("--budget", default=None,
                   help="points of the global stage, 4-131072 (6 runs each; default 8192: "
                   "2-4 min on a 2-core machine, 21 min when it is shared)")
    p.add_argument("--sample-seed", type=_integer("sample_seed", 0, MAX_SEED), default=0,
                   action=_RenamedOption,
                   help="seed of the sampler (default 0; as sweep's --sample-seed)")
    _deprecated_alias(p, "--seed", "--sample-seed", "sample_seed",
                      _integer("sample_seed", 0, MAX_SEED))
    p.add_argument("--sampler", default="sobol", choices=["sobol", "lhs"],
                   help="scipy.stats.qmc sampler of the global stage (default sobol)")
    p.add_argument("--starts", type=_integer("starts", 0), default=2,
                   help="local refinements per reading "
                   "of Eq. 6 (default 2)")
    p.add_argument("--local-evaluations", type=_integer("local_evaluations", 0), default=None,
                   help="objective evaluations per local refinement (default "
                   "min(200, max(20, budget/16)))")
    p.add_argument("--threads", type=_integer("threads", 1, _max_workers),
                   action=_RenamedOption,
                   help="threads of the simulations (default: cores)")
    _deprecated_alias(p, "--workers", "--threads", "threads",
                      _integer("threads", 1, _max_workers))
    p.add_argument("--out", help="also write the result with its provenance (command, "
                   "version, git commit, source hash, date) as JSON; an existing file is "
                   "replaced only if it is a previous calibrate output")
    p.add_argument("--samples-out", action=_RenamedOption,
                   help="also write the global samples (.npz; as --out, "
                   "and not the same file); both files are written or neither")
    _deprecated_alias(p, "--samples", "--samples-out", "samples_out")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("baselines", help="search the baselines' defaults again by their "
                       "criterion (minutes; the defaults in the code came from this)")
    p.add_argument("--backend", default=None, choices=["python", "casadi", "c"],
                   help="simulation backend (default c if a C compiler is installed)")
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    p.set_defaults(func=_cmd_baselines)

    p = sub.add_parser("bench", help="speed of the backends, a hand-written C loop, "
                       "solve_ivp and the embedded controller step")
    p.add_argument("--repeat", type=_integer("repeat", 1, MAX_REPEAT), default=None,
                   help="runs per compiled backend (median; default 20, python: 5); with "
                   "--startup the runs of each command (default 7)")
    p.add_argument("--sweep", action="store_true", help="instead: sweeps of 1,000 and 10,000 "
                   "bump runs against as many single compiled runs")
    p.add_argument("--startup", action="store_true", help="instead: whole commands "
                   "(--version, --help, simulate --backend c, margin) in new processes, "
                   "warm caches, beside the floor python -c 'import numpy'; and the exact "
                   "delay margin at new numbers in process")
    _add_controller_options(p)
    p.add_argument("--json", action="store_true", help="JSON on stdout")
    _add_parameter_options(p, plugins)
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("reproduce", help="run every study and write the report")
    p.add_argument("--out", default="report", help="report directory (default report/)")
    p.add_argument("--short", action="store_true",
                   help="short horizons (for tests; numbers are not Table 3's)")
    p.set_defaults(func=_cmd_reproduce)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``workbench`` console script.

    Exit status: 0 done; 2 bad input, an unusable tool, an output that cannot be written
    (a full disk, also behind ``> file``) or memory that ran out (one ``error: …`` line);
    130/143 interrupted by SIGINT/SIGTERM (one line; outputs are left as they were before
    the command); 141 when the reader of stdout went away (``| head``).
    """
    from workbench.codegen.compiler import CompilerError
    from workbench.core.extras import MissingExtra
    argv = sys.argv[1:] if argv is None else list(argv)
    with signal_handlers(), _guarded_stdout():
        try:
            parser = build_parser(_plugins_named(argv))
            args = parser.parse_args(argv)
            args.argv = argv
            status = args.func(args)
            checkpoint()  # an interrupt some library swallowed still ends the command
            sys.stdout.flush()  # a full disk behind `> file` fails here, not at exit
            return status
        except Interrupted as exc:
            return _interrupted(exc.signum)
        except KeyboardInterrupt:
            return _interrupted(received() or 2)
        except BrokenPipeError:
            return _stdout_gone()
        except (UsageError, ValueError, CompilerError, MissingExtra, _StdoutFailed,
                MemoryError, OSError) as exc:
            if received():  # a library turned the interrupt into another error
                return _interrupted(received())
            print(f"error: {_one_line(exc)}", file=sys.stderr)
            if isinstance(exc, _StdoutFailed):
                _stdout_gone()  # what is still buffered would fail again at exit
            return 2
        except Exception:
            if received():  # e.g. nbclient's clean-up failing after the interrupt
                return _interrupted(received())
            raise


def _one_line(exc: BaseException) -> str:
    """The ``error:`` line of an exception main reports."""
    from workbench.core.memory import BUDGET_ENV
    from workbench.core.output_file import failure_reason
    if isinstance(exc, _StdoutFailed):
        return f"stdout: cannot write the output ({failure_reason(exc.error)})"
    if isinstance(exc, MemoryError):
        # The estimate let the work start: the user's budget, or a wrong estimate.
        budget = os.environ.get(BUDGET_ENV)
        why = (f"${BUDGET_ENV}={budget} allowed it" if budget else
               "the estimate made before it was too low (please report it)")
        detail = " ".join(str(exc).split()) or "MemoryError"
        return f"out of memory ({detail}): {why}; make the work smaller"
    if isinstance(exc, OSError):
        # No writer converted it (each output option has its own message): still one line.
        where = f" ({exc.filename})" if exc.filename else ""
        return f"cannot complete the command: {failure_reason(exc)}{where}"
    text = str(exc).strip()
    return text.splitlines()[0] if text else exc.__class__.__name__


class _StdoutFailed(Exception):
    """Writing to stdout failed (not a closed pipe: a full disk or an I/O error behind
    ``> file``); ``error`` is the ``OSError``."""

    def __init__(self, error: OSError) -> None:
        super().__init__(str(error))
        self.error = error


class _StdoutGuard:
    """``sys.stdout`` while a command runs: a failed write raises :class:`_StdoutFailed`
    (``BrokenPipeError`` passes unchanged: the reader went away, status 141)."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def _guard(self, call, *args):
        try:
            return call(*args)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise _StdoutFailed(exc) from None

    def write(self, text: str) -> int:
        return self._guard(self._stream.write, text)

    def writelines(self, lines) -> None:
        return self._guard(self._stream.writelines, lines)

    def flush(self) -> None:
        return self._guard(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextlib.contextmanager
def _guarded_stdout():
    stream = sys.stdout
    sys.stdout = _StdoutGuard(stream)
    try:
        yield
    finally:
        sys.stdout = stream


def _interrupted(signum: int) -> int:
    import signal
    print(f"error: interrupted ({signal.Signals(signum).name})", file=sys.stderr)
    return exit_status(signum)


def _stdout_gone() -> int:
    # Python would report the broken pipe again when it flushes stdout at exit.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141


if __name__ == "__main__":
    sys.exit(main())
