"""The embedded C package written by ``workbench codegen --out DIR``, for any closed loop.

Contents of ``DIR`` (complete or not created), for a :class:`~workbench.closed_loop.ClosedLoop`
of any plant and any controller that commands a force:

* ``wb_model.c/.h`` — generated, double: ``wb_plant``, ``wb_outputs``, ``wb_rk4`` and the
  bump of Eq. 20 (``wb_bump``, from :meth:`workbench.sim.roads.Bump.symbolic`);
* ``wb_control_gen.c/.h`` — generated, in ``wb_ctrl_real`` (double or float): the law as
  one function, ``wb_control(x, ref, I, u_applied, m) -> (u, m_next, signals)``;
* ``wb_controller.h/.c`` — the wrapper (templates in ``workbench/codegen/c``): the law's
  memory and last signals, and the delay line of ``wb_delay_line.h`` (copied into the
  package: the one C delay line, also the ``c`` backend's) over a ring of
  ``WB_RING_SIZE`` commands (τ / control period, at most
  :data:`MAX_PACKAGE_DELAY_STEPS`) in storage the caller provides;
  ``int wb_controller_init(wb_controller*, wb_ctrl_real* ring, size_t ring_length)``
  (``WB_OK`` = 0, ``WB_ERR_STORAGE`` = -1 for NULL or short storage, ``WB_ERR_CONTROLLER``
  = -2 for a NULL controller) and ``wb_controller_step``. The sizes (``WB_NX`` states,
  ``WB_NM`` memory values, ``WB_NS`` signals), an index macro per state, memory value and
  signal name (``WB_STATE_Z_S``, ``WB_SIGNAL_THETA_HAT``, …) and the initial memory are
  generated into ``wb_controller.h``;
* ``demo.c`` (the bump with the loop's settings; declares the ring as a static array),
  ``Makefile`` (``make`` builds ``demo``; ``make demo_float``), ``README.md`` (generated
  from the loop: names, parameters, states, signals, memory).

Everything compiles with ``-std=c99 -Wall -Wextra -Wno-unused-parameter -Werror`` and
allocates nothing; the controller keeps no writable static state (checked by
``tests/test_codegen.py``; the demo's ring array is the application's).

Examples
--------
>>> c_identifier("theta_hat"), c_identifier("x.dot [m/s]")
('THETA_HAT', 'X_DOT_M_S')
"""

from __future__ import annotations

import math
import os
import re
import shutil
import string
import subprocess
from pathlib import Path

from workbench.codegen.compiler import (
    CompilerError,
    find_compiler,
    first_error_line,
    generate_c,
    template,
)
from workbench.core.output_directory import new_sibling, replace_directory

__all__ = ["MAX_PACKAGE_DELAY_STEPS", "PACKAGE_FILES", "build_demo", "c_identifier",
           "run_demo", "write_package"]

#: Longest delay line the C package accepts, in control periods (``WB_MAX_DELAY_STEPS``).
#: 100 000 periods are 10 s of delay at the default 0.1 ms period, 1000 times the paper's
#: τ = 10 ms, and a ring of 800 kB in double (400 kB in float): more than that is a
#: mistake in τ or the period, not a controller for a microcontroller's RAM. Indices stay
#: far from the limit of a 32-bit ``int`` (the C code indexes with ``size_t`` anyway), and
#: the ring does not sit in the struct, so the cap is about memory, not the stack.
MAX_PACKAGE_DELAY_STEPS = 100_000

#: Every file of a package.
PACKAGE_FILES = ("wb_model.c", "wb_model.h", "wb_control_gen.c", "wb_control_gen.h",
                 "wb_delay_line.h", "wb_controller.c", "wb_controller.h", "demo.c",
                 "Makefile", "README.md")

#: Templates filled in by :func:`write_package`, and the file each becomes.
_TEMPLATES = (("wb_controller.h", "wb_controller.h"), ("wb_controller.c", "wb_controller.c"),
              ("demo.c", "demo.c"), ("Makefile.in", "Makefile"),
              ("package_README.md", "README.md"))


def c_identifier(name: str) -> str:
    """``name`` as the tail of a C macro: upper case, every run of other characters than
    ASCII letters and digits one ``_`` (``"theta_hat"`` → ``"THETA_HAT"``, ``"ż"`` → ``"X"``
    for a name with none left)."""
    tail = re.sub(r"[^0-9A-Za-z]+", "_", name).strip("_").upper()
    return tail or "X"


def _index_macros(prefix: str, names, what: str) -> str:
    """``#define <prefix>_<NAME> i`` per name (a clash after sanitising gets ``_<i>``), each
    with the original name in a comment."""
    lines, taken = [], set()
    for i, name in enumerate(names):
        macro = f"{prefix}_{c_identifier(name)}"
        if macro in taken:
            macro = f"{macro}_{i}"
        taken.add(macro)
        lines.append(f"#define {macro} {i} /* {what} {_comment(name)} */")
    return "\n".join(lines) if lines else f"/* ({what}: none) */"


def _comment(text: str) -> str:
    """``text`` safe inside a C comment, on one line."""
    return " ".join(str(text).split()).replace("*/", "* /")


def _cell(text) -> str:
    """``text`` safe in a cell of a Markdown table."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _c_double(value: float, what: str) -> str:
    """A C literal that reads back as exactly ``value`` (repr: the shortest round-trip)."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite for the C package (got {value!r})")
    return repr(value)


def _bump_function():
    import casadi as ca
    import sympy as sp

    from workbench.sim.lowering import to_casadi
    from workbench.sim.roads import Bump
    t = sp.Symbol("t", real=True)
    t_sx = ca.SX.sym("t")
    values = [to_casadi(e, {t: t_sx}) for e in Bump().symbolic()]
    return ca.Function("wb_bump", [t_sx], [ca.vertcat(*values)], ["t"],
                       ["q_qdotright_qdotleft"])


def _value_text(value) -> str:
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value_text(v) for v in value) + "]"
    return repr(value)


def _parameter_rows(loop) -> str:
    """README table rows: every number of the plant, the settings, the controller and what
    the law reports (an LQR gain, …), with its unit where it has one."""
    groups = [("plant", loop.plant_params), ("simulation", loop.settings),
              ("controller", loop.params)]
    rows = []
    for group, params in groups:
        for name, value in params.as_dict().items():
            unit = type(params).unit(name) if hasattr(type(params), "unit") else ""
            rows.append(f"| {group} | `{_cell(name)}` | {_cell(_value_text(value))} | "
                        f"{_cell(unit)} |")
    for name, value in loop.law.reported.items():
        rows.append(f"| law (computed) | `{_cell(name)}` | {_cell(_value_text(value))} | |")
    return "\n".join(rows)


def _name_rows(names, kind: str, prefix: str, extra=None) -> str:
    if not names:
        return f"| — | (no {kind}) | |" + (" |" if extra is not None else "")
    macros = _index_macros(prefix, names, kind).splitlines()
    return "\n".join(
        f"| {i} | `{_cell(name)}` | `{macro.split()[1]}` |"
        + (f" {_cell(extra[i])} |" if extra is not None else "")
        for i, (name, macro) in enumerate(zip(names, macros, strict=True)))


def _fields(loop) -> dict[str, str]:
    """The ``${…}`` fields of the templates, all from the loop."""
    from workbench.sim.casadi_loop import sizes
    settings, law, plant = loop.settings, loop.law, loop.plant
    n = sizes(loop)
    delay = loop.delay_steps
    memory_names = [str(m) for m in law.memory]
    signal_names = list(law.signals)
    outputs = list(plant.outputs)
    initial = [_c_double(v, f"initial value of the memory {m}")
               for m, v in zip(memory_names, law.initial, strict=True)]
    configuration = (f"controller {loop.controller.name} ({loop.controller.label}) on plant "
                     f"{plant.name} ({plant.label}), tau {settings.tau:g} s, control period "
                     f"{settings.control_period:g} s, dt {settings.dt:g} s")
    bounded = [int(s in plant.bounded) for s in plant.states]
    return {
        "CONFIGURATION": _comment(configuration),
        "CONTROLLER_NAME": _comment(loop.controller.name),
        "CONTROLLER_LABEL": _comment(loop.controller.label),
        "PLANT_NAME": _comment(plant.name),
        "PLANT_LABEL": _comment(plant.label),
        "CONTROL_PERIOD": _c_double(settings.control_period, "the control period"),
        "DELAY_STEPS": str(delay),
        "MAX_DELAY_STEPS": str(MAX_PACKAGE_DELAY_STEPS),
        "RING_BYTES_DOUBLE": str(8 * max(delay, 1)),
        "RING_BYTES_FLOAT": str(4 * max(delay, 1)),
        "MAX_BYTES_DOUBLE": str(8 * MAX_PACKAGE_DELAY_STEPS),
        "NX": str(n["nx"]), "NM": str(n["nm"]), "NS": str(n["ns"]), "NY": str(n["ny"]),
        "STATE_MACROS": _index_macros("WB_STATE", plant.state_names, "state"),
        "MEMORY_MACROS": _index_macros("WB_MEMORY", memory_names, "memory"),
        "SIGNAL_MACROS": _index_macros("WB_SIGNAL", signal_names, "signal"),
        "OUTPUT_MACROS": _index_macros("WB_OUTPUT", outputs, "output"),
        "INITIAL_MEMORY": "{" + (", ".join(initial) if initial else "0") + "}",
        "BOUNDED": "{" + ", ".join(map(str, bounded)) + "}",
        "DT": _c_double(settings.dt, "dt"),
        "STEPS": str(settings.steps),
        "STEPS_PER_CONTROL": str(settings.steps_per_control),
        "OUTPUT_SPRUNG_ACC": str(outputs.index("sprung_acc")),
        "OUTPUT_SUSPENSION_TRAVEL": str(outputs.index("suspension_travel")),
        # README (Markdown)
        "MD_CONTROLLER": _cell(f"`{loop.controller.name}` — {loop.controller.label}"),
        "MD_CONTROLLER_DESCRIPTION": _cell(loop.controller.description or "—"),
        "MD_PLANT": _cell(f"`{plant.name}` — {plant.label}"),
        "MD_PLANT_DESCRIPTION": _cell(plant.description or "—"),
        "MD_TAU": f"{settings.tau:g}",
        "MD_STATES": _name_rows(plant.state_names, "state", "WB_STATE"),
        "MD_MEMORY": _name_rows(memory_names, "memory", "WB_MEMORY",
                                [repr(float(v)) for v in law.initial]),
        "MD_SIGNALS": _name_rows(signal_names, "signal", "WB_SIGNAL"),
        "MD_OUTPUTS": _name_rows(outputs, "output", "WB_OUTPUT"),
        "MD_WARNINGS": ("\n".join(f"* {_cell(w)}" for w in law.warnings)
                        if law.warnings else "None: no assumption of the law is violated."),
        "PARAMETERS": _parameter_rows(loop),
    }


def write_package(out: Path, loop) -> Path:
    """Write the embedded package of ``loop`` to ``out`` (replaced as a whole); return it.

    Parameters
    ----------
    out : Path
        The package directory: written complete, or left as it was (see
        :mod:`workbench.core.output_directory`).
    loop : ClosedLoop
        Any plant and any controller that commands a force. The demo simulates the bump
        for ``loop.settings.duration`` and declares the controller's ring storage
        (``WB_RING_SIZE`` elements, passed to ``wb_controller_init``) as a static array.

    Raises
    ------
    ValueError
        For a law that commands no force, or a delay line longer than
        :data:`MAX_PACKAGE_DELAY_STEPS` control periods; nothing is written then.
    """
    from workbench.closed_loop import ClosedLoop
    from workbench.sim.casadi_loop import casadi_functions
    if not isinstance(loop, ClosedLoop):
        raise TypeError(f"write_package: loop must be a ClosedLoop (got {type(loop).__name__})")
    if loop.law.is_passive:
        raise ValueError(f"controller {loop.controller.name} commands no force: nothing to "
                         "generate")
    settings, delay = loop.settings, loop.delay_steps
    if delay > MAX_PACKAGE_DELAY_STEPS:
        raise ValueError(
            f"tau must be <= {MAX_PACKAGE_DELAY_STEPS * settings.control_period:.12g} s for "
            f"the C package at control_period {settings.control_period:.12g} s (at most "
            f"{MAX_PACKAGE_DELAY_STEPS} periods in the delay line; got {settings.tau:.12g})")
    fields = _fields(loop)  # before anything is written: a bad number raises here
    out = Path(out).resolve()
    functions = casadi_functions(loop)
    tmp = new_sibling(out, PACKAGE_FILES)
    try:
        generate_c([functions["wb_plant"], functions["wb_outputs"], functions["wb_rk4"],
                    _bump_function()], "wb_model", tmp)
        generate_c([functions["wb_control"]], "wb_control_gen", tmp, real="wb_ctrl_real")
        (tmp / "wb_delay_line.h").write_text(template("wb_delay_line.h"))
        for name, target in _TEMPLATES:
            (tmp / target).write_text(string.Template(template(name)).substitute(fields))
        replace_directory(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def build_demo(package: Path, target: str = "demo", extra_cflags: str = "") -> Path:
    """Build ``demo`` (or ``demo_float``) of a package with its Makefile.

    Raises :class:`workbench.codegen.compiler.CompilerError` (one self-contained first line)
    when ``make`` is missing or the build fails.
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
