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

from workbench.closed_loop import casadi_functions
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
    return Path(directory) / f"{name}.c"


def _compiler_identity(compiler: str) -> str:
    done = subprocess.run([compiler, "--version"], capture_output=True, text=True)
    return done.stdout.splitlines()[0] if done.stdout else compiler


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
    functions = casadi_functions(controller, vehicle, gains, settings, e2_theta)
    with tempfile.TemporaryDirectory() as tmp:
        path = generate_c([functions[n] for n in ("wb_control", "wb_adapt", "wb_outputs",
                                                  "wb_rk4")], "wb_loop", Path(tmp))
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
