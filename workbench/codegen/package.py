"""The embedded C package written by ``workbench codegen --out DIR``, for any closed loop.

A package is of one precision (``precision="float"`` or ``"double"``, fixed at generation:
``wb_precision.h`` typedefs ``wb_ctrl_real``, defining it on the command line is an
error, and the functions' symbols carry it, ``wb_controller_step_f32_<id>`` /
``_f64_<id>``, so that mixing precisions fails to link). ``<id>`` is the package's
configuration id (:func:`configuration_id`: a hash of its headers and its wrapper, so of
the sizes, the delay and the struct layout): a header of one package with the objects of
another (another controller, τ, plant, precision) does not link either, where it would
otherwise corrupt memory. Contents of ``DIR`` (complete or not created), for a
:class:`~workbench.closed_loop.ClosedLoop` of any plant and any controller that commands a
force:

* ``wb_model.c/.h`` — generated, double: ``wb_plant``, ``wb_outputs``, ``wb_rk4`` and the
  bump of Eq. 20 (``wb_bump``, from :meth:`workbench.roads.profiles.Bump.symbolic`), for the
  demo;
* ``wb_control_gen.c/.h`` — generated in the package's precision (in float: single
  precision only, :mod:`workbench.codegen.firmware_source`): the law as one function,
  ``wb_control_<f32|f64>_<id>(x, ref, I, u_applied, m) -> (u, m_increment, signals)``,
  from the same casadi Function as the simulations (:func:`package_control_function`);
* ``wb_precision.h``, ``wb_controller.h/.c`` — the wrapper (templates in
  ``workbench/codegen/c``): ``wb_controller_init`` / ``reset`` (memory and a warm start of
  the delay line) / ``step`` (a status: input checks, law faults, command saturation and
  rate limit) / ``missed``; the law's memory accumulated compensated; the delay line of
  ``wb_delay_line.h`` (copied into the package with its real type fixed to
  ``wb_ctrl_real``, :func:`packaged_delay_line`: the one C delay line, also the ``c``
  backend's; here its compensated, re-summed exchange) over a ring of ``WB_RING_SIZE``
  commands (τ / control period, at most :data:`MAX_PACKAGE_DELAY_STEPS`) in storage the
  caller provides. The sizes, an index macro per state, memory value and signal name
  (``WB_STATE_Z_S``, ``WB_SIGNAL_THETA_HAT``, …), the initial memory and the bounds the
  law keeps its memory in (:func:`memory_bounds`: θ_min ≤ θ̂ ≤ θ_max, which ``reset``
  enforces) are generated into ``wb_controller.h``;
* ``demo.c`` (the bump with the loop's settings, or a road file), ``firmware_main.c`` (the
  smallest Cortex-M4F firmware around the controller), ``Makefile`` (``make``: the demo;
  ``make firmware``: the Cortex-M4F build), ``README.md`` (generated from the loop).

Everything compiles with :data:`~workbench.codegen.compiler.STRICT_FLAGS` (``-std=c99
-Wall -Wextra -Wdouble-promotion -Wfloat-conversion -Wmissing-prototypes -Werror``) in C
and its headers from C++, allocates nothing, and the controller keeps no writable static
state (``tests/test_codegen.py``, ``tests/test_firmware.py``).

Examples
--------
>>> c_identifier("theta_hat"), c_identifier("x.dot [m/s]")
('THETA_HAT', 'X_DOT_M_S')
>>> import sympy as sp
>>> m, a = sp.symbols("m a")
>>> memory_increment(sp.Min(sp.Max(m + a, 1), 2), m) == sp.Min(sp.Max(a, 1 - m), 2 - m)
True
>>> memory_bounds(sp.Min(sp.Max(m + a, sp.Symbol("lo")), 2), {sp.Symbol("lo"): 0.5})
(0.5, 2.0)
>>> memory_bounds(m + a, {})
(-inf, inf)
"""

from __future__ import annotations

import errno
import hashlib
import math
import os
import shutil
import string
import subprocess
from pathlib import Path

from workbench.codegen.compiler import (
    STRICT_FLAGS,
    CompilerError,
    find_compiler,
    first_error_line,
    generate_c,
    template,
)
from workbench.codegen.firmware_build import DOUBLE_HELPER_ERE
from workbench.codegen.firmware_source import (
    CASADI_OPTIONS,
    FP_PRAGMAS,
    c_double_literal,
    c_real_literal,
    firmware_source,
    single_precision_literals,
)
from workbench.codegen.package_prefix import (
    c_identifier,
    check_prefix,
    default_prefix,
    prefixed,
)
from workbench.codegen.vector_files import vector_fields, vectors_csv
from workbench.core.output_directory import building

__all__ = ["MAX_PACKAGE_DELAY_STEPS", "PACKAGE_FILES", "PRECISIONS", "actuator_limits",
           "build_demo",
           "configuration_id", "memory_bounds", "memory_increment", "package_control_function",
           "package_files", "packaged_delay_line", "run_demo", "run_vectors",
           "write_package"]

#: Longest delay line the C package accepts, in control periods (``WB_MAX_DELAY_STEPS``).
#: 100 000 periods are 10 s of delay at the default 0.1 ms period, 1000 times the paper's
#: τ = 10 ms, and a ring of 800 kB in double (400 kB in float): more than that is a
#: mistake in τ or the period, not a controller for a microcontroller's RAM. Indices stay
#: far from the limit of a 32-bit ``int`` (the C code indexes with ``size_t`` anyway), and
#: the ring does not sit in the struct, so the cap is about memory, not the stack.
MAX_PACKAGE_DELAY_STEPS = 100_000

#: Every file of a package, as the templates name them: in a package every ``wb_`` is its
#: prefix (:func:`package_files`).
PACKAGE_FILES = ("wb_model.c", "wb_model.h", "wb_control_gen.c", "wb_control_gen.h",
                 "wb_precision.h", "wb_delay_line.h", "wb_controller.c", "wb_controller.h",
                 "wb_vectors.c", "wb_vectors.h", "vectors.csv", "demo.c", "firmware_main.c",
                 "stm32f4.ld", "vectors_main.c", "Makefile", "README.md")

#: The files of the test vectors (:mod:`workbench.codegen.vector_files`).
_VECTOR_FILES = ("wb_vectors.c", "wb_vectors.h", "vectors.csv", "vectors_main.c")

#: The precisions of a package: (C type, symbol suffix, bytes).
PRECISIONS = {"float": ("float", "f32", 4), "double": ("double", "f64", 8)}

#: How every file casadi's code generator writes ends (its extern "C" block closed): a
#: file that does not is incomplete.
_CASADI_END = '} /* extern "C" */\n#endif'

#: Stands for the configuration id in the texts it is computed from (an identifier).
_ID_PLACEHOLDER = "WBCONFIGID"

#: The files an application compiles against or links: their texts (with the placeholder)
#: make the configuration id.
_ID_FILES = ("wb_precision.h", "wb_delay_line.h", "wb_controller.h", "wb_controller.c",
             "wb_control_gen.h")

#: The real-type default of the shared ``wb_delay_line.h``, and what the package's copy
#: has instead.
_DELAY_LINE_DEFAULT = "#ifndef WB_DELAY_LINE_REAL\n#define WB_DELAY_LINE_REAL double\n#endif\n"
_DELAY_LINE_PACKAGED = """/* This copy belongs to a controller package: its real type is the
 * package's wb_ctrl_real (wb_precision.h), whichever header is included first. */
#ifdef WB_DELAY_LINE_REAL
#error "the package's wb_delay_line.h is in wb_ctrl_real: do not define WB_DELAY_LINE_REAL"
#endif
#include "wb_precision.h"
#define WB_DELAY_LINE_REAL wb_ctrl_real
#define WB_DELAY_LINE_PACKAGED 1
"""

#: Where the shared ``wb_delay_line.h``'s batched-lane functions start (to its last line,
#: ``#endif``).
_DELAY_LINES_MARK = "/* (Not in a controller package's copy, packaged_delay_line"

#: The templates in the package's precision, their literals written in double (``0.0``)
#: and ``f``-suffixed in a float package (no double arithmetic, MISRA C:2012 10.3/10.4).
_REAL_TEMPLATES = ("wb_controller.c", "wb_vectors.c")

#: Templates filled in by :func:`write_package`, and the file each becomes.
_TEMPLATES = (("wb_precision.h", "wb_precision.h"), ("wb_controller.h", "wb_controller.h"),
              ("wb_controller.c", "wb_controller.c"), ("demo.c", "demo.c"),
              ("firmware_main.c", "firmware_main.c"), ("stm32f4.ld", "stm32f4.ld"),
              ("Makefile.in", "Makefile"),
              ("wb_vectors.c", "wb_vectors.c"), ("wb_vectors.h", "wb_vectors.h"),
              ("vectors_main.c", "vectors_main.c"),
              ("package_README.md", "README.md"))


def package_files(prefix: str = "wb", vectors: bool = True) -> tuple[str, ...]:
    """The files of a package of ``prefix`` (:data:`PACKAGE_FILES` renamed; without the
    test vectors' files unless ``vectors``)."""
    return tuple(prefixed(name, prefix) for name in PACKAGE_FILES
                 if vectors or name not in _VECTOR_FILES)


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


def memory_increment(update, memory):
    """``update − memory`` with the subtraction moved inside ``Min``, ``Max`` and
    ``Piecewise`` (exact: ``min(a, b) − m = min(a − m, b − m)``), so that sympy cancels the
    memory where the update is ``memory + increment``: the paper's projected update
    ``min(max(θ̂ + T·ρ, θ_min), θ_max)`` (Eqs. 11–12) becomes
    ``min(max(T·ρ, θ_min − θ̂), θ_max − θ̂)``, an increment computed without θ̂'s magnitude,
    which the C wrapper adds to θ̂ compensated."""
    import sympy as sp
    if isinstance(update, sp.Min | sp.Max):
        return update.func(*(memory_increment(a, memory) for a in update.args))
    if isinstance(update, sp.Piecewise):
        return sp.Piecewise(*((memory_increment(e, memory), c) for e, c in update.args))
    return update - memory


def memory_bounds(update, values) -> tuple[float, float]:
    """``(low, high)``: the interval a memory's ``update`` always lies in, read from its
    outer ``Min``/``Max`` with arguments that are numbers once ``values`` (symbol →
    number) are substituted — the projection ``min(max(θ̂ + T·ρ, θ_min), θ_max)`` of the
    paper's law gives ``(θ_min, θ_max)``; ``(-inf, inf)`` where the law has no such
    bound. A value outside is one the law never produces (``wb_controller_reset`` refuses
    it: a θ̂ of 0 divides by zero in the command and would fault every later period)."""
    import sympy as sp

    from workbench.core.expression import as_expression
    low, high, expression = -math.inf, math.inf, update
    # Symbols and numbers only (a string is refused, never parsed).
    values = {as_expression(k, "memory bound"): as_expression(v, "memory bound")
              for k, v in values.items()}
    while isinstance(expression, sp.Min | sp.Max):
        numbers, others = [], []
        for argument in expression.args:
            value = argument.xreplace(values) if argument.free_symbols else argument
            (numbers if value.is_number and value.is_real else others).append(
                float(value) if value.is_number and value.is_real else argument)
        if numbers and isinstance(expression, sp.Min):
            high = min(high, *numbers)
        elif numbers:
            low = max(low, *numbers)
        if len(others) != 1:
            break
        expression = others[0]
    if not low <= high:  # an empty projection: no bound the wrapper could check
        return -math.inf, math.inf
    return low, high


def packaged_delay_line(precision: str = "double") -> str:
    """The package's ``wb_delay_line.h``: the shared template with its real type fixed to
    ``wb_ctrl_real`` (the template defaults to ``double`` for the simulation backends, so
    an application including it before ``wb_controller.h`` would get another struct
    layout), without the batched-lane functions (``simulate_lanes.c``'s, from
    :data:`_DELAY_LINES_MARK` on: the controller does not call them), and in ``float`` its
    literals ``f``-suffixed."""
    text = template("wb_delay_line.h")
    if text.count(_DELAY_LINE_DEFAULT) != 1 or text.count(_DELAY_LINES_MARK) != 1:
        raise ValueError("wb_delay_line.h has no WB_DELAY_LINE_REAL default block or no "
                         "batched-lane section")
    text = text[:text.index(_DELAY_LINES_MARK)] + "#endif\n"
    if precision == "float":
        text = single_precision_literals(text)
    text = text.replace(
        " * The includer defines WB_DELAY_LINE_REAL (the floating-point type) before including.\n"
        " * The controller package's copy has it fixed to its wb_ctrl_real instead\n"
        " * (workbench.codegen.package.packaged_delay_line).\n",
        " * This copy belongs to a controller package: its real type is wb_ctrl_real.\n")
    return text.replace(_DELAY_LINE_DEFAULT, _DELAY_LINE_PACKAGED)


def configuration_id(texts) -> str:
    """The package's configuration id: 8 hex digits of the SHA-256 of ``texts`` (the
    headers and the wrapper, with the id's placeholder), the tail of every exported
    symbol."""
    digest = hashlib.sha256()
    for text in texts:
        digest.update(text.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:8]


def package_control_function(loop, name: str = "wb_control"):
    """The law as the package's casadi Function ``name(x, ref, I, u_applied, m) -> (u,
    m_increment, signals)``.

    The command and the signals are those of
    :func:`workbench.codegen.casadi_loop.casadi_functions`'s ``wb_control`` (called on symbols:
    the same graph); the memory's increment is :func:`memory_increment` of the law's
    update, lowered as ``wb_control`` lowers the update (the loop's numbers as casadi
    constants). Common subexpressions merged (``ca.cse``).
    """
    import casadi as ca

    from workbench.codegen.casadi_loop import casadi_functions, sizes
    from workbench.codegen.lowering import law_arguments, to_casadi
    n = sizes(loop)
    control = casadi_functions(loop)["wb_control"]
    x, ref, integral = ca.SX.sym("x", n["nx"]), ca.SX.sym("ref", 3), ca.SX.sym("I")
    u_applied, m = ca.SX.sym("u_applied"), ca.SX.sym("m", n["nm"])
    u, _, signals = control(x, ref, integral, u_applied, m)
    inputs = dict(zip(law_arguments(loop),
                      [*ca.vertsplit(x), *ca.vertsplit(ref), integral, u_applied,
                       *(ca.vertsplit(m) if n["nm"] else [])], strict=True))
    constants = {symbol: ca.SX(float(value)) for symbol, value in loop.values.items()}
    increments = [to_casadi(memory_increment(loop.substituted(update), symbol),
                            {**inputs, **constants})
                  for update, symbol in zip(loop.law.update, loop.law.memory, strict=True)]
    outputs = ca.cse([u, ca.vertcat(*increments), signals])
    return ca.Function(name, [x, ref, integral, u_applied, m], outputs,
                       ["x", "ref", "I", "u_applied", "m"], ["u", "m_increment", "signals"])


def _generate(functions, stem: str, directory: Path, real: str, precision: str,
              real_header: str | None) -> None:
    """casadi's C of ``functions`` as ``stem.c/.h`` in the package's form."""
    generate_c(functions, stem, directory,
               options={**CASADI_OPTIONS, "casadi_real": real, "prefix": stem})
    c_path, h_path = directory / f"{stem}.c", directory / f"{stem}.h"
    texts = [c_path.read_text(), h_path.read_text()]
    for path, text in zip((c_path, h_path), texts, strict=True):
        # casadi's writer does not report a failed write (a full disk leaves a short or
        # empty file without an error): both files end with the extern "C" block's end.
        if not text.rstrip().endswith(_CASADI_END):
            raise OSError(errno.EIO, f"casadi's code generator wrote an incomplete "
                          f"{path.name} (a full disk?)", str(path))
    c_text, h_text = firmware_source(*texts, stem, real, precision, real_header,
                                     keep=[f.name() for f in functions])
    c_path.write_text(c_text)
    h_path.write_text(h_text)


def _bump_function():
    import casadi as ca
    import sympy as sp

    from workbench.codegen.lowering import to_casadi
    from workbench.roads.profiles import Bump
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
              ("controller", loop.controller_params)]
    rows = []
    for group, params in groups:
        for name, value in params.to_dict().items():
            unit = type(params).unit(name) if hasattr(type(params), "unit") else ""
            rows.append(f"| {group} | `{_cell(name)}` | {_cell(_value_text(value))} | "
                        f"{_cell(unit)} |")
    for name, value in loop.law.reported.items():
        rows.append(f"| law (computed) | `{_cell(name)}` | {_cell(_value_text(value))} | |")
    return "\n".join(rows)


def _name_rows(names, kind: str, prefix: str, extra=None, columns: int = 1) -> str:
    """Rows ``| i | name | macro |`` (and ``columns`` cells of ``extra[i]``, a value or a
    tuple of them)."""
    if not names:
        return f"| — | (no {kind}) | |" + (" |" * columns if extra is not None else "")
    macros = _index_macros(prefix, names, kind).splitlines()

    def cells(value):
        values = value if isinstance(value, tuple) else (value,)
        return "".join(f" {_cell(v)} |" for v in values)
    return "\n".join(
        f"| {i} | `{_cell(name)}` | `{macro.split()[1]}` |"
        + (cells(extra[i]) if extra is not None else "")
        for i, (name, macro) in enumerate(zip(names, macros, strict=True)))


def _bound_text(value: float, precision: str, sign: str) -> str:
    """A memory bound as a C constant: the literal, or ``±FLT_MAX``/``±DBL_MAX`` (no
    bound: every finite value is inside)."""
    if math.isinf(value):
        return f"{sign}{'FLT_MAX' if precision == 'float' else 'DBL_MAX'}"
    return c_real_literal(value, "a bound of the memory", precision)


def _fields(loop, precision: str) -> dict[str, str]:
    """The ``${…}`` fields of the templates, all from the loop and the precision."""
    from workbench.codegen.casadi_loop import sizes
    real, suffix, real_bytes = PRECISIONS[precision]
    settings, law, plant = loop.settings, loop.law, loop.plant
    n = sizes(loop)
    delay = loop.delay_steps
    memory_names = [str(m) for m in law.memory]
    signal_names = list(law.signals)
    outputs = list(plant.outputs)
    initial = [c_real_literal(v, f"initial value of the memory {m}", precision)
               for m, v in zip(memory_names, law.initial, strict=True)]
    bounds = [memory_bounds(loop.substituted(update), loop.values) for update in law.update]
    for name, value, (low, high) in zip(memory_names, law.initial, bounds, strict=True):
        if not low <= float(value) <= high:
            raise ValueError(f"the initial value {float(value)!r} of the memory {name} lies "
                             f"outside the bounds [{low!r}, {high!r}] its update keeps it in")
    configuration = (f"controller {loop.controller.name} ({loop.controller.label}) on plant "
                     f"{plant.name} ({plant.label}), tau {settings.tau:g} s, control period "
                     f"{settings.control_period:g} s, dt {settings.dt:g} s")
    bounded = [int(s in plant.bounded) for s in plant.states]
    rating = actuator_limits(loop)
    return {
        "RATED_FORCE": c_real_literal(rating[0], "the actuator rating u_max", precision),
        "RATED_FORCE_RATE": c_real_literal(rating[1], "the actuator rating u_rate_max", precision),
        "MD_RATED_FORCE": f"{rating[0]:g}", "MD_RATED_FORCE_RATE": f"{rating[1]:g}",
        # one second of periods, and never below the default hold (10 periods)
        "MAX_HOLD_PERIODS": str(max(10, round(1.0 / settings.control_period))),
        "FP_PRAGMAS": FP_PRAGMAS.rstrip(),
        "CONFIGURATION": _comment(configuration),
        "CONTROLLER_NAME": _comment(loop.controller.name),
        "CONTROLLER_LABEL": _comment(loop.controller.label),
        "PLANT_NAME": _comment(plant.name),
        "PLANT_LABEL": _comment(plant.label),
        "CONTROL_PERIOD": c_real_literal(settings.control_period, "the control period", precision),
        "MD_CONTROL_PERIOD": f"{settings.control_period:g}",
        "CONTROL_PERIOD_NS": str(max(1, round(settings.control_period * 1e9))),
        "DELAY_STEPS": str(delay),
        "MAX_DELAY_STEPS": str(MAX_PACKAGE_DELAY_STEPS),
        "RING_BYTES": str(real_bytes * max(delay, 1)),
        "MAX_BYTES": str(real_bytes * MAX_PACKAGE_DELAY_STEPS),
        "PRECISION": precision, "REAL": real, "SUFFIX": suffix, "REAL_BYTES": str(real_bytes),
        "IS_FLOAT": str(int(precision == "float")),
        # the symbols' tail: the precision and the configuration id (its placeholder here)
        "SYMBOL": f"{suffix}_{_ID_PLACEHOLDER}", "CONFIGURATION_ID": _ID_PLACEHOLDER,
        "CONTROL_FUNCTION": f"wb_control_{suffix}_{_ID_PLACEHOLDER}",
        "DOUBLE_HELPER_ERE": DOUBLE_HELPER_ERE,
        "STRICT": " ".join(STRICT_FLAGS),
        "NX": str(n["nx"]), "NM": str(n["nm"]), "NS": str(n["ns"]), "NY": str(n["ny"]),
        "STATE_MACROS": _index_macros("WB_STATE", plant.state_names, "state"),
        "MEMORY_MACROS": _index_macros("WB_MEMORY", memory_names, "memory"),
        "SIGNAL_MACROS": _index_macros("WB_SIGNAL", signal_names, "signal"),
        "OUTPUT_MACROS": _index_macros("WB_OUTPUT", outputs, "output"),
        "INITIAL_MEMORY": "{" + (", ".join(initial) if initial else "0") + "}",
        "MEMORY_MIN": "{" + (", ".join(_bound_text(lo, precision, "-") for lo, _ in bounds)
                             if bounds else "0") + "}",
        "MEMORY_MAX": "{" + (", ".join(_bound_text(hi, precision, "") for _, hi in bounds)
                             if bounds else "0") + "}",
        "BOUNDED": "{" + ", ".join(map(str, bounded)) + "}",
        "DT": c_double_literal(settings.dt, "dt"),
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
                                [(repr(float(v)), "none" if math.isinf(lo) and math.isinf(hi)
                                  else f"[{lo!r}, {hi!r}]")
                                 for v, (lo, hi) in zip(law.initial, bounds, strict=True)],
                                columns=2),
        "MD_SIGNALS": _name_rows(signal_names, "signal", "WB_SIGNAL"),
        "MD_OUTPUTS": _name_rows(outputs, "output", "WB_OUTPUT"),
        "MD_WARNINGS": ("\n".join(f"* {_cell(w)}" for w in law.warnings)
                        if law.warnings else "None: no assumption of the law is violated."),
        "PARAMETERS": _parameter_rows(loop),
    }


def actuator_limits(loop) -> tuple[float, float]:
    """``(u_max [N], u_rate_max [N/s])`` the plant declares, checked: the default limits
    of the package's command."""
    rate = loop.plant.actuator_rating
    if rate is None:
        raise ValueError(f"plant {loop.plant.name} declares no actuator rating (Plant."
                         "actuator_rating): the embedded controller's command needs limits")
    u_max, u_rate_max = (float(v) for v in rate(loop.plant_params))
    for what, value in (("u_max", u_max), ("u_rate_max", u_rate_max)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{what}: the actuator rating must be finite and > 0 (got "
                             f"{value!r})")
    return u_max, u_rate_max


def write_package(out: Path, loop, precision: str = "double", name: str = "out",
                  prefix: str | None = None, vectors: dict | None = None) -> Path:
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
    precision : {"double", "float"}
        The controller's real type (the demo's plant stays double). ``float`` for a
        microcontroller whose FPU is single precision (Cortex-M4F): nothing is computed
        in double then.
    name : str
        The option that named ``out``, for the errors.
    prefix : str, optional
        The start of every external name, type, macro, include guard and file of the
        package (:func:`check_prefix`; default :func:`default_prefix`, the controller's
        name): packages of different prefixes link into one program.
    vectors : dict, optional
        The package's test vectors, :func:`workbench.sim.sil_reference.sil_vectors` of
        ``loop`` in ``precision`` (computed by the simulation, which sits above this
        module; ``workbench codegen`` always passes them): written as ``wb_vectors.c/.h``,
        ``vectors.csv`` and ``vectors_main.c`` (``make vectors``, ``make vectors-qemu``).
        ``None``: a package without them.

    Raises
    ------
    ValueError
        For a law that commands no force, a plant without an actuator rating, a bad
        ``prefix``, another precision, or a delay line longer than
        :data:`MAX_PACKAGE_DELAY_STEPS` control periods; nothing is written then. For a
        directory that cannot be written (a full disk, a quota, a read-only file system:
        ``out: cannot write DIR (reason)``), or a file there the command did not write;
        ``out`` is then as it was.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)} "
                         f"(got {precision!r})")
    from workbench.closed_loop import ClosedLoop
    from workbench.codegen.casadi_loop import casadi_functions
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
    prefix = default_prefix(loop) if prefix is None else check_prefix(prefix)
    fields = _fields(loop, precision)  # before anything is written: a bad number raises
    fields["PREFIX"] = prefix
    out = Path(out).resolve()
    functions = casadi_functions(loop)
    control = package_control_function(loop, fields["CONTROL_FUNCTION"])
    if vectors is not None:
        fields.update(vector_fields(vectors, precision))
    # A full disk, a quota or a read-only directory: one line naming the option, the old
    # package intact and no debris (the shared mechanism of every output directory).
    with building(out, package_files(prefix, vectors is not None), name) as tmp:
        # Generated under the templates' names, renamed as a whole below.
        scratch = tmp / ".generated"
        scratch.mkdir()
        _generate([functions["wb_plant"], functions["wb_outputs"], functions["wb_rk4"],
                   _bump_function()], "wb_model", scratch, "double", "double", None)
        _generate([control], "wb_control_gen", scratch, "wb_ctrl_real", precision,
                  "wb_precision.h")
        texts = {"wb_delay_line.h": packaged_delay_line(precision)}
        if vectors is not None:
            texts["vectors.csv"] = vectors_csv(vectors, loop.plant.state_names)
        for generated in ("wb_model.c", "wb_model.h", "wb_control_gen.c", "wb_control_gen.h"):
            texts[generated] = (scratch / generated).read_text()
        shutil.rmtree(scratch)
        for template_name, target in _TEMPLATES:
            if vectors is None and target in _VECTOR_FILES:
                continue
            texts[target] = string.Template(template(template_name)).substitute(fields)
            if precision == "float" and target in _REAL_TEMPLATES:
                texts[target] = single_precision_literals(texts[target])
        texts = {prefixed(target, prefix): prefixed(text, prefix)
                 for target, text in texts.items()}
        identity = configuration_id(texts[prefixed(n, prefix)] for n in _ID_FILES)
        for target, text in texts.items():
            (tmp / target).write_text(text.replace(_ID_PLACEHOLDER, identity))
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


def run_vectors(package: Path, target: str = "host") -> dict[str, float]:
    """Build and run the package's test vectors: ``target="host"`` (``make vectors``: the
    key=value lines of ``vectors_main.c``) or ``"qemu"`` (``make vectors-qemu``: a
    Cortex-M4F build under ``qemu-arm``; ``{"failed": n}`` from its exit status).

    Raises :class:`~workbench.codegen.compiler.CompilerError` (one self-contained first
    line) when a tool is missing or the build fails; a failed vector is not an error here
    (the caller reads ``failed``).
    """
    if shutil.which("make") is None:
        raise CompilerError("make not found: install make to run the package's vectors")
    package = Path(package)
    if target == "host":
        return run_demo(build_demo(package, "vectors_run"), allow_failure=True)
    if target != "qemu":
        raise ValueError(f"target must be host or qemu (got {target!r})")
    from workbench.codegen.firmware_build import cross_compiler, qemu
    compiler, emulator = cross_compiler(), qemu()
    if compiler is None or emulator is None:
        raise CompilerError("the vectors on the Cortex-M4F need arm-none-eabi-gcc and "
                            "qemu-arm (Debian's gcc-arm-none-eabi, libnewlib-arm-none-eabi, "
                            "qemu-user)")
    env = {**os.environ, "ARM_CC": compiler, "QEMU": emulator}
    done = subprocess.run(["make", "-s", "-C", str(package), "firmware/vectors.elf"],
                          capture_output=True, text=True, env=env)
    elf = package / "firmware" / "vectors.elf"
    if done.returncode != 0 or not elf.is_file():
        raise CompilerError(f"building the vectors for the Cortex-M4F failed: "
                            f"{first_error_line(done.stderr + done.stdout)}\n"
                            f"{done.stdout}{done.stderr}")
    ran = subprocess.run([emulator, str(elf)], capture_output=True, text=True)
    if ran.returncode == 255:
        raise CompilerError("the vectors on the Cortex-M4F: the controller could not be "
                            "initialised")
    return {"failed": float(ran.returncode)}


def run_demo(executable: Path, wrapper: tuple[str, ...] = (),
             allow_failure: bool = False) -> dict[str, float]:
    """Run a demo and parse its ``key=value`` lines.

    Raises :class:`~workbench.codegen.compiler.CompilerError` (one self-contained first
    line) when the demo cannot be run, fails or prints something else: what was built
    cannot be used.
    """
    try:
        done = subprocess.run([*wrapper, str(executable)], capture_output=True, text=True,
                              errors="replace")
    except OSError as exc:
        raise CompilerError(f"the demo {executable} cannot be run: {exc.strerror or exc}"
                            ) from None
    if done.returncode != 0 and not allow_failure:
        first = first_error_line(done.stderr + done.stdout) or "no message"
        raise CompilerError(f"the demo {executable} failed (exit status {done.returncode}): "
                            f"{first}\n{done.stdout}{done.stderr}")
    try:
        return {k: float(v) for k, v in (line.split("=", 1)
                                         for line in done.stdout.split())}
    except ValueError:
        raise CompilerError(f"the demo {executable} printed no key=value lines: "
                            f"{' '.join(done.stdout.split())[:200]!r}") from None
