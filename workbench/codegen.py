"""C code generation from the casadi Functions, compilation with a cache, and loading.

* :func:`generate_c` — casadi's ``CodeGenerator`` writes C for chosen Functions of
  :func:`workbench.closed_loop.casadi_functions` (math.h only, no allocation).
* :func:`find_compiler` — ``$CC``, else ``cc``, ``gcc``, ``clang``; a clear error if none.
* :func:`build_library` — the ``c`` backend's shared library: the generated functions and
  the loop template ``workbench/c/simulate.c`` in one translation unit, compiled with
  :data:`SPEED_FLAGS`, cached in :func:`cache_dir` under a hash of the source, the flags and
  the compiler, so that repeated runs do not recompile.

The embedded package of ``workbench codegen --out DIR`` is written by
:mod:`workbench.package`.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from importlib import resources
from pathlib import Path

from workbench.controllers import Controller
from workbench.params import ControllerGains, SimulationSettings, Vehicle

__all__ = [
    "SPEED_FLAGS",
    "CompilerNotFoundError",
    "build_library",
    "cache_dir",
    "find_compiler",
    "generate_c",
    "template",
    "verify_generated_c",
]

#: Flags of the c backend: optimised for this machine. No -ffast-math: the contract
#: needs IEEE semantics (isfinite for divergence, agreement with the other backends).
SPEED_FLAGS = ("-O3", "-march=native", "-std=c99", "-fPIC", "-shared")
#: Warnings every generated or template C file must pass (issue: embedded package).
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wno-unused-parameter", "-Werror")


class CompilerNotFoundError(RuntimeError):
    """No C compiler on this machine."""


def find_compiler() -> str:
    """Path of the C compiler: ``$CC`` if set, else the first of cc, gcc, clang."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    raise CompilerNotFoundError(
        f"no C compiler found (looked for {', '.join(candidates)}); install gcc or clang, "
        "or set CC")


def cache_dir() -> Path:
    """Directory of compiled libraries: ``$WORKBENCH_CACHE`` or ``~/.cache/…``."""
    root = os.environ.get("WORKBENCH_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"),
        "suspension-workbench")
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def template(name: str) -> str:
    """Text of a C template shipped in ``workbench/c/``."""
    return (resources.files("workbench") / "c" / name).read_text()


def generate_c(functions, name: str, directory: Path, real: str | None = None) -> Path:
    """Write ``name.c`` and ``name.h`` for the casadi ``functions`` into ``directory``.

    ``real`` names the floating-point type of the generated code (default ``double``; the
    embedded controller uses a macro, ``wb_ctrl_real``, so one source builds in float
    or double).
    """
    import casadi as ca

    options = {"with_header": True, "prefix": f"{name}_"}
    if real is not None:
        options["casadi_real"] = real
    generator = ca.CodeGenerator(f"{name}.c", options)
    for function in functions:
        generator.add(function)
    generator.generate(str(directory) + os.sep)
    if real is not None:
        # casadi writes `#define casadi_real <real>`: give <real> its default (double) in the
        # generated files themselves, so they build without -D (float: -D<real>=float).
        default = f"#ifndef {real}\n#define {real} double\n#endif\n"
        for suffix in (".c", ".h"):
            path = Path(directory) / f"{name}{suffix}"
            path.write_text(default + path.read_text())
    return Path(directory) / f"{name}.c"


def _compiler_identity(compiler: str) -> str:
    """Compiler version and the machine: -march=native code must not load on another CPU
    from a shared cache."""
    import platform
    done = subprocess.run([compiler, "--version"], capture_output=True, text=True)
    cpu = ""
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next((line for line in handle if line.startswith(("model name", "flags"))),
                       "")
    except OSError:
        pass
    version = done.stdout.splitlines()[0] if done.stdout else compiler
    return "|".join([version, platform.machine(), platform.processor(), cpu])


def compile_shared(source: str, stem: str, flags=SPEED_FLAGS) -> Path:
    """Compile C ``source`` to a shared library in the cache (reused when unchanged)."""
    compiler = find_compiler()
    key = hashlib.sha256("\0".join([source, *flags, _compiler_identity(compiler)])
                         .encode()).hexdigest()[:24]
    target = cache_dir() / f"{stem}-{key}.so"
    if target.exists():
        return target
    with tempfile.TemporaryDirectory(dir=cache_dir()) as tmp:
        c_file = Path(tmp) / f"{stem}.c"
        c_file.write_text(source)
        out = Path(tmp) / "lib.so"
        done = subprocess.run([compiler, *flags, "-o", str(out), str(c_file), "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"C compilation failed:\n{done.stderr[-4000:]}")
        os.replace(out, target)  # atomic: a concurrent build sees all or nothing
    return target


@lru_cache(maxsize=32)
def build_library(controller: Controller, vehicle: Vehicle, gains: ControllerGains,
                  settings: SimulationSettings, e2_theta: str = "estimate") -> ctypes.CDLL:
    """The ``c`` backend's compiled library for one parameter set (``wb_simulate``)."""
    from workbench.closed_loop import casadi_functions  # casadi and sympy: only when needed
    functions = casadi_functions(controller, vehicle, gains, settings, e2_theta)
    with tempfile.TemporaryDirectory() as tmp:
        path = generate_c([functions[n] for n in ("wb_control", "wb_adapt", "wb_step")],
                          "wb_loop", Path(tmp))
        # The header carries the work-size macros (…_SZ_ARG, …) the loop needs.
        generated = path.with_suffix(".h").read_text() + "\n" + path.read_text()
    source = generated + "\n" + template("simulate.c")
    library = ctypes.CDLL(str(compile_shared(source, "wb_loop")))
    double_p = ctypes.POINTER(ctypes.c_double)
    library.wb_simulate.restype = ctypes.c_int
    library.wb_simulate.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_double,
                                    ctypes.c_double, double_p, double_p, double_p, double_p,
                                    double_p]
    return library


def verify_generated_c(points: int = 1000, seed: int = 8, controller: str = "adaptive",
                       vehicle: Vehicle | None = None, gains: ControllerGains | None = None,
                       settings: SimulationSettings | None = None) -> dict[str, float]:
    """Largest relative error of the compiled generated C against the sympy model.

    ``wb_plant``, ``wb_outputs``, ``wb_control`` and ``wb_adapt`` are generated, compiled
    and loaded back (``casadi.external``); the reference is the model's sympy expressions
    evaluated by mpmath at 30 digits, at ``points`` random states, commands, integrals,
    estimates (a third of them on the projection bounds) and references. The error of a
    value is ``|c − ref| / max(|ref|, 1e-3)``.
    """
    import casadi as ca
    import mpmath
    import numpy as np
    import sympy as sp

    from workbench import model
    from workbench.closed_loop import casadi_functions
    from workbench.controllers import get_controller
    from workbench.lowering import exact_values, parameter_values

    vehicle, settings = vehicle or Vehicle(), settings or SimulationSettings()
    gains = gains or ControllerGains(r=1e-3)  # a visible adaptive rate
    c = get_controller(controller)
    functions = casadi_functions(c, vehicle, gains, settings)
    names = ("wb_plant", "wb_outputs", "wb_control", "wb_adapt")
    with tempfile.TemporaryDirectory() as tmp:
        source = generate_c([functions[n] for n in names], "wb_check", Path(tmp)).read_text()
    library = str(compile_shared(source, "wb_check", flags=("-O2", "-std=c99", "-fPIC",
                                                            "-shared")))
    compiled = {n: ca.external(n, library) for n in names}
    values = {**parameter_values(vehicle, gains), model.T_c: settings.control_period}

    def reference(exprs, args):
        numeric = [sp.sympify(e).xreplace(exact_values(values)) for e in exprs]
        return sp.lambdify(args, numeric, modules="mpmath")

    plant_args = (*model.STATES, model.u_delayed, model.q, model.qdot)
    exprs = model.control_expressions(c.active, c.compensation)
    refs = {
        "wb_plant": reference(list(model.plant_rhs()), plant_args),
        "wb_outputs": reference([model.plant_rhs()[1], model.dynamic_tire_force()],
                                plant_args),
        "wb_control": reference([exprs.u, exprs.theta_hat_rate, exprs.e1, exprs.e2],
                                (*model.STATES, model.I, model.theta_hat, model.x1r,
                                 model.x1r_dot, model.x1r_ddot)),
        "wb_adapt": reference([model.discrete_adaptive_update()],
                              (model.theta_hat, model.theta_hat_rate)),
    }
    rng = np.random.default_rng(seed)
    worst = dict.fromkeys(names, 0.0)
    with mpmath.workdps(30):
        for _ in range(points):
            x = rng.normal(0, [0.05, 0.5, 0.02, 1.0])
            u_app, q, qd = rng.normal(0, [500, 0.05, 1.0])
            th = rng.choice([gains.theta_min, gains.theta_max,
                             rng.uniform(gains.theta_min, gains.theta_max)])
            integral, rate = rng.normal(0, 5.0), rng.normal(0, 1.0)
            ref = rng.normal(0, [0.01, 0.1, 1.0])
            cases = {"wb_plant": ((x, u_app, q, qd), (*x, u_app, q, qd)),
                     "wb_outputs": ((x, u_app, q, qd), (*x, u_app, q, qd)),
                     "wb_control": ((x, integral, th, ref), (*x, integral, th, *ref)),
                     "wb_adapt": ((th, rate), (th, rate))}
            for name, (c_args, sym_args) in cases.items():
                out = compiled[name](*c_args)
                out = out if isinstance(out, tuple | list) else [out]
                got = [v for g in out for v in np.asarray(g, dtype=float).ravel()]
                for g, e in zip(got, refs[name](*sym_args), strict=True):
                    e = float(e)
                    worst[name] = max(worst[name], abs(g - e) / max(abs(e), 1e-3))
    return worst
