"""The embedded C package written by ``workbench codegen --out DIR``.

Contents of ``DIR`` (complete or not created):

* ``wb_model.c/.h`` — generated, double: ``wb_plant``, ``wb_outputs``, ``wb_rk4`` and the
  bump of Eq. 20 (``wb_bump``, from :meth:`workbench.roads.Bump.symbolic`);
* ``wb_control_gen.c/.h`` — generated, in ``wb_ctrl_real`` (double or float):
  ``wb_control`` (Eqs. 5-12) and ``wb_adapt`` (Eq. 11, Euler + projection + clip);
* ``wb_controller.h/.c`` — the delay-line wrapper (templates in ``workbench/c``): a ring
  buffer of ``WB_RING_SIZE`` commands (τ / control period, at most
  :data:`MAX_PACKAGE_DELAY_STEPS`) in storage the caller provides,
  ``int wb_controller_init(wb_controller*, wb_ctrl_real* ring, size_t ring_length)``
  (``WB_OK`` = 0, ``WB_ERR_STORAGE`` = -1 for NULL or short storage, ``WB_ERR_CONTROLLER``
  = -2 for a NULL controller);
* ``demo.c`` (declares the ring as a static array), ``Makefile`` (``make`` builds ``demo``;
  ``make demo_float``), ``README.md``.

Everything compiles with ``-std=c99 -Wall -Wextra -Wno-unused-parameter -Werror`` and
allocates nothing; the controller keeps no writable static state (checked by
``tests/test_codegen.py``; the demo's ring array is the application's).
"""

from __future__ import annotations

import os
import shutil
import string
import subprocess
from pathlib import Path

import casadi as ca

from workbench.closed_loop import casadi_functions
from workbench.codegen import (
    CompilerError,
    find_compiler,
    first_error_line,
    generate_c,
    template,
)
from workbench.controllers import get_controller
from workbench.lowering import to_casadi
from workbench.output_directory import new_sibling, replace_directory
from workbench.params import ControllerGains, SimulationSettings, Vehicle, delay_steps
from workbench.roads import Bump

__all__ = ["MAX_PACKAGE_DELAY_STEPS", "PACKAGE_FILES", "build_demo", "run_demo",
           "write_package"]

#: Longest delay line the C package accepts, in control periods (``WB_MAX_DELAY_STEPS``).
#: 100 000 periods are 10 s of delay at the default 0.1 ms period, 1000 times the paper's
#: τ = 10 ms, and a ring of 800 kB in double (400 kB in float): more than that is a
#: mistake in τ or the period, not a controller for a microcontroller's RAM. Indices stay
#: far from the limit of a 32-bit ``int`` (the C code indexes with ``size_t`` anyway), and
#: the ring no longer sits in the struct, so the cap is about memory, not the stack.
MAX_PACKAGE_DELAY_STEPS = 100_000

#: Every file of a package.
PACKAGE_FILES = ("wb_model.c", "wb_model.h", "wb_control_gen.c", "wb_control_gen.h",
                 "wb_controller.c", "wb_controller.h", "demo.c", "Makefile", "README.md")


def _bump_function(bump: Bump) -> ca.Function:
    import sympy as sp
    t = sp.Symbol("t", real=True)
    t_sx = ca.SX.sym("t")
    values = [to_casadi(e, {t: t_sx}) for e in bump.symbolic()]
    return ca.Function("wb_bump", [t_sx], [ca.vertcat(*values)], ["t"],
                       ["q_qdotright_qdotleft"])


def write_package(out: Path, controller: str = "adaptive", vehicle: Vehicle | None = None,
                  gains: ControllerGains | None = None,
                  settings: SimulationSettings | None = None,
                  e2_theta: str = "estimate") -> Path:
    """Write the embedded package to ``out`` (replaced as a whole); return ``out``.

    The demo simulates the bump for ``settings.duration`` with ``controller``; it declares
    the controller's ring storage (``WB_RING_SIZE`` elements, passed to
    ``wb_controller_init``) as a static array.

    Raises
    ------
    ValueError
        For a passive controller, or a delay line longer than
        :data:`MAX_PACKAGE_DELAY_STEPS` control periods; nothing is written then.
    """
    controller_obj = get_controller(controller)
    if not controller_obj.active:
        raise ValueError("controller must be an active one ('adaptive' or "
                         "'adaptive-nocomp') to generate controller code")
    vehicle, gains = vehicle or Vehicle(), gains or ControllerGains()
    settings = settings or SimulationSettings()
    delay = delay_steps(settings)
    if delay > MAX_PACKAGE_DELAY_STEPS:
        raise ValueError(
            f"tau must be <= {MAX_PACKAGE_DELAY_STEPS * settings.control_period:.12g} s for "
            f"the C package at control_period {settings.control_period:.12g} s (at most "
            f"{MAX_PACKAGE_DELAY_STEPS} periods in the delay line; got {settings.tau:.12g})")
    out = Path(out).resolve()
    functions = casadi_functions(controller_obj, vehicle, gains, settings, e2_theta)
    tmp = new_sibling(out, PACKAGE_FILES)
    try:
        generate_c([functions["wb_plant"], functions["wb_outputs"], functions["wb_rk4"],
                    _bump_function(Bump())], "wb_model", tmp)
        generate_c([functions["wb_control"], functions["wb_adapt"]], "wb_control_gen", tmp,
                   real="wb_ctrl_real")
        configuration = (f"controller {controller_obj.name}, e2 with "
                         f"{'theta_hat' if e2_theta == 'estimate' else 'the true theta'}, "
                         f"tau {settings.tau:g} s, dt {settings.dt:g} s")
        fields = {
            "CONFIGURATION": configuration,
            "CONTROL_PERIOD": repr(settings.control_period),
            "DELAY_STEPS": str(delay),
            "MAX_DELAY_STEPS": str(MAX_PACKAGE_DELAY_STEPS),
            "RING_BYTES_DOUBLE": str(8 * max(delay, 1)),
            "RING_BYTES_FLOAT": str(4 * max(delay, 1)),
            "MAX_BYTES_DOUBLE": str(8 * MAX_PACKAGE_DELAY_STEPS),
            "THETA_HAT0": repr(gains.theta_hat0),
            "DT": repr(settings.dt),
            "STEPS": str(settings.steps),
            "STEPS_PER_CONTROL": str(settings.steps_per_control),
            "PARAMETERS": "\n".join(f"| `{k}` | {v!r} |" for k, v in
                                    {**vehicle.as_dict(), **gains.as_dict(),
                                     **settings.as_dict()}.items()),
        }
        for name, target in (("wb_controller.h", "wb_controller.h"),
                             ("wb_controller.c", "wb_controller.c"), ("demo.c", "demo.c"),
                             ("Makefile.in", "Makefile"), ("package_README.md", "README.md")):
            (tmp / target).write_text(string.Template(template(name)).substitute(fields))
        replace_directory(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def build_demo(package: Path, target: str = "demo", extra_cflags: str = "") -> Path:
    """Build ``demo`` (or ``demo_float``) of a package with its Makefile.

    Raises :class:`workbench.codegen.CompilerError` (one self-contained first line) when
    ``make`` is missing or the build fails.
    """
    if shutil.which("make") is None:
        raise CompilerError("make not found: install make to build the package's demo")
    compiler = find_compiler()
    env = {**os.environ, "CC": compiler}
    if extra_cflags:
        env["CFLAGS"] = f"-O2 {extra_cflags}"
    done = subprocess.run(["make", "-s", "-C", str(package), target], capture_output=True,
                          text=True, env=env)
    executable = Path(package) / target
    if done.returncode != 0 or not executable.is_file():
        first = first_error_line(done.stderr + done.stdout)
        raise CompilerError(f"building {target} with C compiler {compiler} failed: {first}"
                            f"\n{done.stdout}{done.stderr}")
    return executable


def run_demo(executable: Path, wrapper: tuple[str, ...] = ()) -> dict[str, float]:
    """Run a demo and parse its ``key=value`` lines."""
    done = subprocess.run([*wrapper, str(executable)], capture_output=True, text=True,
                          check=True)
    return {k: float(v) for k, v in (line.split("=", 1) for line in done.stdout.split())}
