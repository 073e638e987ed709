"""``workbench codegen``: the embedded C package of a loop
(:func:`workbench.codegen.write_package`), optionally its demo built and compared with the
python backend (``--verify``) and the controller cross-compiled for a Cortex-M4F
(``--target``)."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

from workbench.cli.parameter_options import add_parameter_options, closed_loop
from workbench.cli.run_options import add_controller_options, add_run_options

__all__ = ["HELP", "configure", "run"]

HELP = "C package of the plant and the controller, with a Makefile and a demo"


def configure(parser, plugins=()) -> None:
    """The options of ``codegen``; ``plugins``: plug-in controllers whose parameters
    become flags."""
    parser.add_argument("--out", required=True, help="directory to write (its own files "
                        "replaced on a rerun; other files kept)")
    add_controller_options(parser)
    add_run_options(parser, with_road=False, with_backend=False)
    parser.add_argument("--precision", default="double", choices=["double", "float"],
                        help="the controller's real type (default double; float on an MCU "
                        "with a single-precision FPU, e.g. Cortex-M4F)")
    parser.add_argument("--prefix", default=None, help="start of every external name, "
                        "type, macro and file of the package (lower-case letters, digits, "
                        "inner underscores; at most 16; default: the controller's name, "
                        "e.g. lqr_predictor): packages of different prefixes link into "
                        "one firmware")
    parser.add_argument("--target", default="host", choices=["host", "cortex-m4f"],
                        help="cortex-m4f: also cross-compile the controller "
                        "(arm-none-eabi-gcc) and report its size, stack per step and any "
                        "double-precision helper")
    parser.add_argument("--verify", action="store_true", help="build and run the demo and "
                        "compare with the python backend")
    add_parameter_options(parser, plugins)


def run(args) -> int:
    """Run ``codegen``; the exit status."""
    import workbench as wb
    from workbench.codegen.package import actuator_limits, default_prefix, package_files
    if not args.out.strip():  # Path("") is the working directory: never write there by accident
        raise ValueError("out: the package directory is empty (give --out DIR)")
    loop = closed_loop(args)
    from workbench.sim.sil_reference import sil_vectors
    prefix = default_prefix(loop) if args.prefix is None else args.prefix
    out = wb.codegen.write_package(Path(args.out), loop, args.precision, name="out",
                                   prefix=prefix, vectors=sil_vectors(loop, args.precision))
    files = package_files(prefix)
    print(f"wrote {len(files)} files ({args.precision}, prefix {prefix}) to {out}: "
          f"{', '.join(files)}")
    u_max, u_rate_max = actuator_limits(loop)
    print(f"default limits: the actuator rating, |u| <= {u_max:g} N, {u_rate_max:g} N/s "
          f"({u_rate_max * loop.settings.control_period:g} N per control period); "
          "measurements: finite (set the sensors' ranges, x_abs_max and x_step_max: "
          "README.md)" + ("; the law's memory frozen while the command is clipped"
                          if loop.law.memory else ""))
    if args.verify:
        _verify(out, loop, args.precision)
    if args.target == "cortex-m4f":
        _cross_compile(out, args.precision)
    return 0


def _verify(out: Path, loop, precision: str) -> None:
    """``--verify``: the demo's RMS sprung acceleration on the bump beside the python
    backend's."""
    import workbench as wb

    # Built in a copy: the user's DIR gets no demo binaries or objects from us.
    from workbench.codegen.package import build_demo, run_demo, run_vectors
    with _scratch_copy(out, "verify") as copy:
        demo = run_demo(build_demo(copy, "demo"))
        vectors = run_vectors(copy, "host")
    reference = wb.simulate(loop, "bump").metrics()["rms_sprung_acc"]

    def gap(value):
        if reference is None or not math.isfinite(value):
            return "diverged" if reference is None else "not finite"
        return f"relative gap {abs(value / reference - 1):.2e}"
    shown = "diverged" if reference is None else f"{reference:.17g}"
    print(f"python backend rms_sprung_acc = {shown}")
    print(f"{'demo (' + precision + ')':<15}rms_sprung_acc = "
          f"{demo['rms_sprung_acc']:.17g} ({gap(demo['rms_sprung_acc'])})")
    if demo.get("flagged_steps", 0):
        print(f"(the demo's controller reported a status in {demo['flagged_steps']:.0f} "
              "steps — its limits bound: the demo's actuator is limited, the python "
              "backend's ideal, so the gap is theirs, not an error of the C)")
    _print_vectors(vectors, "on this machine")


def _print_vectors(vectors: dict, where: str) -> None:
    """The test vectors' result; failed steps are an error."""
    failed = int(vectors["failed"])
    detail = (f" (largest error {vectors['worst']:.3g} of its tolerance)"
              if "worst" in vectors else "")
    print(f"test vectors {where}: {failed} failed steps{detail}")
    if failed:
        first = (f", the first at step {int(vectors['first_failure'])}"
                 if "first_failure" in vectors else "")
        raise ValueError(f"the package fails {failed} of its test vectors {where}{first}")


def _cross_compile(out: Path, precision: str) -> None:
    """``--target cortex-m4f``: the controller's sizes, RAM and stack on the MCU; a float
    build that links double-precision helpers is an error."""
    from workbench.codegen.firmware_build import build_firmware, instructions_per_step, qemu
    from workbench.codegen.package import run_vectors
    with _scratch_copy(out, "target") as copy:  # the objects stay out of DIR
        built = build_firmware(copy)
        emulated = qemu() is not None
        if emulated:
            counts = instructions_per_step(copy)
            vectors = run_vectors(copy, "qemu")
    sizes = built["controller"]
    print(f"Cortex-M4F ({precision}, arm-none-eabi-gcc -O2): controller text "
          f"{sizes['text']} B, data {sizes['data']} B, bss {sizes['bss']} B; RAM per "
          f"controller (struct and ring) {built['ram_bytes']} B; stack per step "
          f"{built['stack_per_step_bytes']} B ({' > '.join(built['stack_path'])}); "
          f"linked firmware.elf text {built['elf']['text']} B")
    image = built["image"]
    print(f"flashable image firmware.bin for an {image['part']}: {image['flash_bytes']} B of "
          f"flash; initial stack {image['initial_stack']:#010x}, reset handler "
          f"{image['reset_handler']:#010x}")
    helpers = built["double_symbols"]
    print("double-precision helpers: " + (", ".join(helpers) if helpers else "none"))
    if precision == "float" and helpers:
        raise ValueError("the float build links double-precision helpers: "
                         + ", ".join(helpers))
    if emulated:
        law = sum(v for k, v in counts.items() if k != "total" and "_control_" in k
                  and "_controller_" not in k)
        print(f"instructions per step (qemu-arm): {counts['total']:.0f} ({law:.0f} in the "
              "law, the rest in the wrapper: checks, limits, delay line, status); about "
              f"{counts['cycles']:.0f} cycles (Cortex-M4 timings, no wait states: "
              f"{counts['cycles'] / 168:.1f} us at 168 MHz)")
        _print_vectors(vectors, "on the Cortex-M4F (qemu-arm)")
    else:
        print("qemu-arm not installed: no instruction count and no test vectors on the "
              "target (Debian: qemu-user)")
    _print_misra(out)


def _print_misra(out: Path) -> None:
    """The MISRA C:2012 check of the controller (cppcheck's addon), where cppcheck is
    installed: the findings outside the deviation record (``docs/misra.md``)."""
    from workbench.codegen.misra import cppcheck_version, misra_findings
    version = cppcheck_version()
    if version is None:
        print("cppcheck not installed: no MISRA C:2012 check (Debian: cppcheck)")
        return
    findings = misra_findings(out)
    print(f"MISRA C:2012 (cppcheck {version}): {len(findings)} findings outside the "
          "deviation record (docs/misra.md)")
    for finding in findings:
        print(f"  {Path(finding.file).name}:{finding.line}: {finding.id}")
    print("(make firmware in the package builds the same objects; make vectors-qemu runs "
          "the vectors)")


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
