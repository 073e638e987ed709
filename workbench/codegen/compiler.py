"""C code generation from the casadi Functions, compilation with a cache, and loading.

* :func:`generate_c` — casadi's ``CodeGenerator`` writes C for chosen Functions of
  :func:`workbench.sim.casadi_loop.casadi_functions` (math.h only, no allocation).
* :func:`find_compiler` — ``$CC``, else ``cc``, ``gcc``, ``clang``; a clear error if none.
* :func:`library_source` — the full C source of the ``c`` backend's library for one
  structure of loop: the generated functions, which take the parameters at run time, and
  the loop template ``workbench/codegen/c/simulate.c`` in one translation unit. It does not
  depend on the numbers, so loops that differ only in them share it.
* :func:`build_library` — that source compiled with :data:`SPEED_FLAGS` and loaded
  (:func:`load_shared`), cached in memory per structure
  (:func:`workbench.sim.casadi_loop.structure`) and in :func:`cache_dir` under a hash of
  the source, the flags and the compiler, so that repeated runs, and runs of other
  parameter sets, do not recompile.

The compile cache heals itself. Next to every library ``<stem>-<key>.so`` a JSON record
``<stem>-<key>.json`` (written after the library, atomically) holds the build key and the
size and sha256 of the library's bytes; the key is also compiled into the library
(``const char wb_build_key[]``). A library whose bytes do not match its record, that has
no record, that does not load or whose embedded key is not the expected one is rebuilt,
once; a second failure is a :class:`CompilerError`. Builds happen in a temporary
directory inside the cache and are moved into place with ``os.replace`` (atomic: a
concurrent build of the same key sees all or nothing); nothing temporary stays in the
cache on any exit path. An unusable cache directory (not a directory, not creatable, not
writable) falls back to a temporary one for the process, with one warning on stderr.
Compiler failures are one :class:`CompilerError` whose first line names the compiler and
its first error line.

The embedded package of ``workbench codegen --out DIR`` is written by
:mod:`workbench.codegen.package`; the generated C is checked against the sympy expressions
by :mod:`workbench.codegen.verification`.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from functools import lru_cache
from importlib import resources
from pathlib import Path

__all__ = [
    "SPEED_FLAGS",
    "CompilerError",
    "CompilerNotFoundError",
    "build_library",
    "cache_dir",
    "compile_shared",
    "find_compiler",
    "first_error_line",
    "generate_c",
    "library_source",
    "load_shared",
    "template",
]

#: Flags of the c backend: optimised for this machine. No -ffast-math: the contract
#: needs IEEE semantics (isfinite for divergence, agreement with the other backends).
SPEED_FLAGS = ("-O3", "-march=native", "-std=c99", "-fPIC", "-shared")
#: Warnings every generated or template C file must pass (issue: embedded package).
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wdouble-promotion", "-Wfloat-conversion",
                "-Wmissing-prototypes", "-Werror")


class CompilerError(RuntimeError):
    """The C compiler failed, or what it built cannot be used.

    The first line of the message is self-contained (the command line prints only it):
    it names the compiler and, when there is one, the compiler's first error line; the
    following lines, if any, are the end of the compiler's output.
    """


class CompilerNotFoundError(CompilerError):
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


#: Prefix of the temporary entries a build makes in the cache (all removed on any exit).
_TMP_PREFIX = ".tmp-"
#: Format version of the JSON record next to each library.
_RECORD_FORMAT = 1
#: Symbol of the build key compiled into every library of :func:`compile_shared`.
_KEY_SYMBOL = "wb_build_key"

_fallback_cache: Path | None = None  # the process's temporary cache, created once
_warned_caches: set[str] = set()  # unusable caches already reported on stderr


def _configured_cache() -> Path:
    return Path(os.environ.get("WORKBENCH_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"),
        "suspension-workbench"))


def _unusable_reason(path: Path) -> str | None:
    """Why ``path`` cannot hold the cache (None: it can). Creates it if missing, then
    actually creates (and removes) a file in it: permissions alone do not tell (root, a
    read-only mount)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # exists and is not a directory (nor a link to one)
        return "not a directory"
    except OSError as exc:
        return f"cannot create it: {exc.strerror or exc}"
    try:
        handle, probe = tempfile.mkstemp(prefix=_TMP_PREFIX, suffix=".probe", dir=path)
    except OSError as exc:
        return f"cannot write in it: {exc.strerror or exc}"
    try:
        os.close(handle)
    finally:
        os.unlink(probe)
    return None


def _temporary_cache() -> Path:
    """The process's temporary cache: created once, removed at interpreter exit."""
    global _fallback_cache
    if _fallback_cache is None or not _fallback_cache.is_dir():
        _fallback_cache = Path(tempfile.mkdtemp(prefix="workbench-cache-"))
        atexit.register(shutil.rmtree, str(_fallback_cache), ignore_errors=True)
    return _fallback_cache


def cache_dir() -> Path:
    """Directory of compiled libraries: ``$WORKBENCH_CACHE`` or ``~/.cache/…``.

    If that directory cannot be used (not a directory, cannot be created or written), a
    temporary directory (one per process, removed at exit) is used instead and
    ``warning: compile cache <path> is not usable (<reason>); using a temporary one`` is
    printed on stderr, once per process for each unusable path.
    """
    path = _configured_cache()
    reason = _unusable_reason(path)
    if reason is None:
        return path
    if str(path) not in _warned_caches:
        _warned_caches.add(str(path))
        print(f"warning: compile cache {path} is not usable ({reason}); using a temporary one",
              file=sys.stderr)
    return _temporary_cache()


def template(name: str) -> str:
    """Text of a C template shipped in ``workbench/codegen/c/``."""
    return (resources.files("workbench.codegen") / "c" / name).read_text()


def generate_c(functions, name: str, directory: Path, real: str | None = None,
               options: dict | None = None) -> Path:
    """Write ``name.c`` and ``name.h`` for the casadi ``functions`` into ``directory``.

    ``real`` names the floating-point type of the generated code (default ``double``),
    given its default ``double`` in the files. ``options`` are more options of casadi's
    ``CodeGenerator`` (the embedded package: ``casadi_int``, ``casadi_real``,
    ``static_aux``, …; see :mod:`workbench.codegen.firmware_source`), over the defaults
    ``with_header`` and ``prefix``.
    """
    import casadi as ca

    options = {"with_header": True, "prefix": f"{name}_", **(options or {})}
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
    try:
        done = subprocess.run([compiler, "--version"], capture_output=True, text=True,
                              errors="replace")
    except OSError as exc:
        raise CompilerError(f"C compiler {compiler} cannot be run: {exc.strerror or exc}"
                            ) from exc
    cpu = ""
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next((line for line in handle if line.startswith(("model name", "flags"))),
                       "")
    except OSError:
        pass
    version = done.stdout.splitlines()[0] if done.stdout else compiler
    return "|".join([version, platform.machine(), platform.processor(), cpu])


def _build_key(source: str, flags, compiler: str) -> str:
    """The cache key: the source, the flags and the compiler's identity (incl. the CPU)."""
    return hashlib.sha256("\0".join([source, *flags, _compiler_identity(compiler)])
                          .encode()).hexdigest()[:24]


def _digest(path: Path) -> tuple[int, str]:
    """Size and sha256 of a file's bytes."""
    data = path.read_bytes()
    return len(data), hashlib.sha256(data).hexdigest()


def _record_path(target: Path) -> Path:
    return target.with_suffix(".json")


def _record_problem(target: Path, key: str) -> str | None:
    """Why the cached ``target`` cannot be trusted (None: its record vouches for it)."""
    try:
        record = json.loads(_record_path(target).read_text())
    except FileNotFoundError:
        return "no record" if target.exists() else "not built"
    except (OSError, ValueError) as exc:
        return f"unreadable record ({exc})"
    try:
        size, digest = _digest(target)
    except OSError as exc:
        return f"unreadable library ({exc.strerror or exc})"
    if not isinstance(record, dict) or record.get("format") != _RECORD_FORMAT:
        return "record of another format"
    if record.get("key") != key:
        return "record of another build key"
    if record.get("size") != size or record.get("sha256") != digest:
        return "library bytes do not match the record"
    return None


def first_error_line(text: str, tmp: str = "") -> str:
    """The compiler's first error line (else its first line), temporary paths removed."""
    lines = [(line.replace(tmp + os.sep, "") if tmp else line).strip()
             for line in text.splitlines()]
    lines = [line for line in lines if line]
    for line in lines:
        if "error" in line.lower():
            return line
    return lines[0] if lines else "no error output"


def _keyed_source(source: str, key: str) -> str:
    """``source`` with the build key compiled in (read back by :func:`load_shared`)."""
    return (f"{source}\n/* Build key of the workbench's compile cache. */\n"
            f"extern const char {_KEY_SYMBOL}[];\nconst char {_KEY_SYMBOL}[] = \"{key}\";\n")


def _build(source: str, stem: str, flags, compiler: str, key: str, target: Path) -> None:
    """Compile ``source`` to ``target`` and write its record; a :class:`CompilerError` if
    the compiler fails. Temporary files live in a temporary directory of the cache,
    removed on every exit path (the compiler is killed on an exception, e.g. Ctrl-C)."""
    with tempfile.TemporaryDirectory(prefix=_TMP_PREFIX, dir=target.parent) as tmp:
        c_file = Path(tmp) / f"{stem}.c"
        c_file.write_text(_keyed_source(source, key))
        out = Path(tmp) / "lib.so"
        try:
            # TMPDIR inside the build directory: the compiler's own temporary files (.s,
            # .o) go where the clean-up reaches them, even if it is killed half-way.
            done = subprocess.run([compiler, *flags, "-o", str(out), str(c_file), "-lm"],
                                  capture_output=True, text=True, errors="replace",
                                  env={**os.environ, "TMPDIR": str(tmp)})
        except OSError as exc:
            raise CompilerError(f"C compiler {compiler} cannot be run to build {stem}: "
                                f"{exc.strerror or exc}") from exc
        output = (done.stderr or "") + (done.stdout or "")
        if done.returncode != 0:
            status = (f"killed by signal {-done.returncode}" if done.returncode < 0
                      else f"exit status {done.returncode}")
        elif not out.is_file():
            status = "exit status 0 but no library written"
        elif out.stat().st_size == 0:
            status = "exit status 0 but an empty library written"
        else:
            status = None
        if status is not None:
            tail = output[-4000:].replace(tmp + os.sep, "").rstrip()
            raise CompilerError(f"C compiler {compiler} failed to build {stem} ({status}): "
                                f"{first_error_line(output, tmp)}"
                                + (f"\n{tail}" if tail else ""))
        size, digest = _digest(out)
        os.replace(out, target)  # atomic: a concurrent build sees all or nothing
    # The record last: a library without a (matching) record is never trusted.
    record = {"format": _RECORD_FORMAT, "key": key, "library": target.name, "size": size,
              "sha256": digest}
    from workbench.core.output_file import write_file
    text = json.dumps(record, indent=1) + "\n"
    write_file(_record_path(target), lambda handle: handle.write(text), name="compile cache")
    os.chmod(_record_path(target), target.stat().st_mode & 0o666)  # shared like the library


def _compile(source: str, stem: str, flags, force: bool = False
             ) -> tuple[Path, str, str, bool]:
    """(library path, key, compiler, whether it was built now)."""
    compiler = find_compiler()
    key = _build_key(source, flags, compiler)
    target = cache_dir() / f"{stem}-{key}.so"
    if not force and _record_problem(target, key) is None:
        return target, key, compiler, False
    _build(source, stem, flags, compiler, key, target)
    return target, key, compiler, True


def compile_shared(source: str, stem: str, flags=SPEED_FLAGS) -> Path:
    """Compile C ``source`` to a shared library in the cache (reused when unchanged).

    A cached library is reused only if its bytes match its record (else it is rebuilt).
    The library also defines ``const char wb_build_key[]``, checked by
    :func:`load_shared`, which also rebuilds a library that does not load. Raises
    :class:`CompilerError` (or :class:`CompilerNotFoundError`).
    """
    return _compile(source, stem, flags)[0]


def _embedded_key_problem(library: ctypes.CDLL, key: str) -> str | None:
    try:
        embedded = (ctypes.c_char * (len(key) + 1)).in_dll(library, _KEY_SYMBOL).value
    except ValueError:  # symbol not found
        return f"no {_KEY_SYMBOL} in the library"
    if embedded != key.encode():
        return f"the library is another build ({embedded.decode(errors='replace')[:40]})"
    return None


def _load_checked(path: Path, key: str) -> tuple[ctypes.CDLL | None, str | None]:
    """(library, None), or (None, why not): loaded, and its embedded key is ``key``."""
    try:
        library = ctypes.CDLL(str(path))
    except OSError as exc:  # the message without the (maybe temporary) directory
        message = (str(exc).splitlines() or [type(exc).__name__])[0]
        return None, f"cannot be loaded ({message.replace(str(path), path.name)})"
    problem = _embedded_key_problem(library, key)
    if problem is None:
        return library, None
    # Unload it: glibc's dlopen would hand this handle out again for the same path.
    import _ctypes
    _ctypes.dlclose(library._handle)
    return None, problem


def _load_fresh(path: Path, key: str) -> tuple[ctypes.CDLL | None, str | None]:
    """:func:`_load_checked` from a new path (a link or copy in a temporary directory of
    the cache, removed at once): a library already loaded from ``path`` in this process
    cannot be handed out instead."""
    with tempfile.TemporaryDirectory(prefix=_TMP_PREFIX, dir=path.parent) as tmp:
        fresh = Path(tmp) / path.name
        try:
            os.link(path, fresh)
        except OSError:
            shutil.copyfile(path, fresh)
        return _load_checked(fresh, key)


def load_shared(source: str, stem: str, flags=SPEED_FLAGS) -> ctypes.CDLL:
    """:func:`compile_shared` and load the library with ctypes, checked.

    A cached library that has no matching record, does not load or whose embedded build
    key is not the expected one is rebuilt once and loaded from a fresh path; if that
    one fails too (or the first attempt was already a fresh build and the library does
    not load from a fresh path either), a :class:`CompilerError`.
    """
    target, key, compiler, built = _compile(source, stem, flags)
    library, problem = _load_checked(target, key)
    if library is not None:
        return library
    if not built:
        target, key, compiler, built = _compile(source, stem, flags, force=True)
    library, second = _load_fresh(target, key)
    if library is not None:
        return library
    raise CompilerError(f"the library {target.name} built by C compiler {compiler} is not "
                        f"usable: {second} (first attempt: {problem})")


def library_source(loop) -> str:
    """Full C source of the ``c`` backend's library for one closed loop's structure.

    The sizes (``WB_NX``, ``WB_NM``, ``WB_NS``, ``WB_NY``, ``WB_NP_ALL``: the parameters and
    the numbers derived from them), the casadi-generated ``wb_parameters``, ``wb_control``
    and ``wb_step`` of the runtime-parameter form (header first: it carries the work-size
    macros), the delay line of ``workbench/codegen/c/wb_delay_line.h`` and
    the loop of ``workbench/codegen/c/simulate.c``, which defines ``wb_simulate`` (its
    ``p`` in the order of :func:`workbench.sim.casadi_loop.parameter_symbols`): what
    :func:`build_library` compiles (plus the build key that :func:`compile_shared`
    appends). No number of the loop's parameters is in it.
    """
    from workbench.sim.casadi_loop import casadi_functions, sizes  # casadi: when needed
    functions = casadi_functions(loop, runtime_parameters=True)
    n = sizes(loop)
    with tempfile.TemporaryDirectory() as tmp:
        path = generate_c([functions[name] for name in
                           ("wb_parameters", "wb_control", "wb_step")], "wb_loop", Path(tmp))
        # The header carries the work-size macros (…_SZ_ARG, …) the loop needs.
        generated = path.with_suffix(".h").read_text() + "\n" + path.read_text()
    n["np_all"] = functions["wb_parameters"].numel_out(0)
    defines = "".join(f"#define WB_{k.upper()} {n[k]}\n"
                      for k in ("nx", "nm", "ns", "ny", "np_all"))
    loop_c = template("simulate.c").replace('#include "wb_delay_line.h"',
                                            template("wb_delay_line.h"))
    return defines + generated + "\n" + loop_c + "\n" + _lanes_source(functions)


def _lanes_source(functions) -> str:
    """The batched loop ``wb_simulate_lanes`` (``workbench/codegen/c/simulate_lanes.c``)
    with the lane forms of the same three Functions (:mod:`workbench.codegen.lane_code`);
    the road (``wb_step``'s input 2) and the reference (``wb_control``'s input 1) are
    common to the lanes of a call."""
    from workbench.codegen.lane_code import lane_function
    shared = {"wb_parameters": (), "wb_control": (1,), "wb_step": (2,)}
    # A lane keeps no samples: the law's logged signals (wb_control's output 2) are not
    # computed.
    written = {"wb_parameters": None, "wb_control": (0, 1), "wb_step": None}
    lanes = "\n".join(lane_function(functions[name], f"{name}_lanes", common, written[name])
                      for name, common in shared.items())
    return lanes + "\n" + template("simulate_lanes.c")


def build_library(loop) -> ctypes.CDLL:
    """The ``c`` backend's compiled library for one closed loop (``wb_simulate``).

    Shared by every loop of the same structure (the numbers are ``wb_simulate``'s ``p``):
    cached in memory per :func:`workbench.sim.casadi_loop.structure` (without the control
    period and the delay, which ``wb_simulate`` takes as arguments) and on disk per
    source. ``build_library.cache_clear()`` empties the memory cache. Raises
    :class:`CompilerError` if it cannot be built or loaded.
    """
    from workbench.sim.casadi_loop import structure  # casadi: when needed
    return _library(structure(loop, period=False))


@lru_cache(maxsize=32)
def _library(key) -> ctypes.CDLL:
    library = load_shared(library_source(key.loop), "wb_loop")
    double_p, int_p = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    library.wb_simulate.restype = ctypes.c_int
    library.wb_simulate.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_double,
                                    double_p, double_p, double_p, double_p, double_p, int_p,
                                    double_p, double_p]
    library.wb_lanes_work_size.restype = ctypes.c_int
    library.wb_lanes_work_size.argtypes = [ctypes.c_int]
    library.wb_simulate_lanes.restype = ctypes.c_int
    library.wb_simulate_lanes.argtypes = [
        ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_double, int_p, double_p, double_p,
        double_p, double_p, double_p, ctypes.c_int, int_p, ctypes.c_int, ctypes.c_int,
        ctypes.c_double, ctypes.c_int, double_p, ctypes.c_int, double_p, double_p, double_p,
        int_p, double_p]
    return library


# The memory cache is per structure, not per loop: its cache_clear is build_library's.
build_library.cache_clear = _library.cache_clear
