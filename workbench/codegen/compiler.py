"""C code generation from the casadi Functions, compilation with a cache, and loading.

* :func:`generate_c` — casadi's ``CodeGenerator`` writes C for chosen Functions of
  :func:`workbench.codegen.casadi_loop.casadi_functions` (math.h only, no allocation).
* :func:`compiler_command` — the C compiler as a command: ``$CC`` split into shell words
  (:func:`shlex.split`, as make and the shell split it: ``CC="ccache gcc"`` or
  ``CC="gcc -m64"`` use every word), else ``cc``, ``gcc``, ``clang``; a clear error if none.
  :func:`find_compiler` is the same as one string.
* :func:`library_source` — the full C source of the ``c`` backend's library for one
  structure of loop: the generated functions, which take the parameters at run time, and
  the loop template ``workbench/codegen/c/simulate.c`` in one translation unit. It does not
  depend on the numbers, so loops that differ only in them share it.
* :func:`build_library` — that source compiled with :data:`SPEED_FLAGS` and loaded
  (:func:`load_shared`), cached in memory per structure
  (:func:`workbench.codegen.casadi_loop.structure`) and in :func:`cache_dir` under a hash of
  the source, the flags and the compiler, so that repeated runs, and runs of other
  parameter sets, do not recompile.

The compile cache heals itself. Next to every library ``<stem>-<key>.so`` a JSON record
``<stem>-<key>.json`` (written after the library) holds the build key and the size and
sha256 of the library's bytes; the key is also compiled into the library
(``const char wb_build_key[]``). An entry is read only if both paths are regular files
(``lstat``, then opened without following a link and without blocking: a directory,
FIFO, socket, device or symbolic link there is a bad entry, never a hang), no larger than
a library of ours can be, and the bytes match the record. The library is then loaded
**from those very bytes** (an anonymous ``memfd``, else a private copy), so a library or
record replaced, truncated or removed between the check and the load cannot change what
is loaded; its embedded key is checked after loading. A bad entry of any kind is rebuilt,
once, and replaced: new files are written beside it and renamed over it with the signals
held back (:func:`workbench.core.interruption.deferred_signals`); a symbolic link, FIFO or
file there is replaced (its target is untouched), an empty directory removed. What cannot
be replaced without deleting something (a directory that is not empty) or a cache that
has become unwritable or vanished meanwhile leaves the library in the process's temporary
cache instead, with one ``warning:`` line. A second failure is a :class:`CompilerError`.

The cache directory is the workbench's cache root (:mod:`workbench.core.cache`, whose
other stores are subdirectories of it). An unusable one (not a directory, a FIFO, a
symbolic link loop, not creatable, not writable) falls back to a temporary one for the
process (removed at exit), with one warning on stderr; with no usable temporary directory
either, a :class:`CompilerError` names ``$WORKBENCH_CACHE`` and ``$TMPDIR``.

The compiler runs in a process group of its own, which is killed (every process of it,
e.g. ``cc1`` and ``as`` under a killed ``gcc`` driver) on every way out: an interrupt, an
error, the driver killed by a signal, or :data:`COMPILE_TIMEOUT` (a hanging compiler).
Builds happen in a temporary directory inside the cache (the compiler's own temporary files
too: ``TMPDIR`` points there), removed on every exit path once nothing of the compiler
runs. Compiler failures are one :class:`CompilerError` whose first line names the compiler
and its first error line.

The embedded package of ``workbench codegen --out DIR`` is written by
:mod:`workbench.codegen.package`; the generated C is checked against the sympy expressions
by :mod:`workbench.sim.package_verification`.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import json
import os
import secrets
import shlex
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from functools import lru_cache
from importlib import resources
from pathlib import Path

from workbench.core.cache import cache_root, configured_root, read_regular, unusable_reason
from workbench.core.interruption import deferred_signals
from workbench.core.output_file import discard

__all__ = [
    "COMPILE_TIMEOUT",
    "SPEED_FLAGS",
    "CompilerError",
    "CompilerNotFoundError",
    "build_library",
    "cache_dir",
    "compile_derived",
    "compile_library",
    "compile_shared",
    "compiler_command",
    "find_compiler",
    "first_error_line",
    "generate_c",
    "library_identity",
    "library_source",
    "load_derived",
    "load_shared",
    "template",
]

#: Flags of the c backend: optimised for this machine. No -ffast-math: the contract
#: needs IEEE semantics (isfinite for divergence, agreement with the other backends).
#: -ffp-contract=off: no fused multiply-add (the results must be the other backends'
#: IEEE operations; -std=c99 implies it, stated to be sure); -fno-trapping-math: no
#: floating-point trap is ever enabled, so gcc may if-convert the lanes' selects into
#: vector blends (the same operations, the same results).
SPEED_FLAGS = ("-O3", "-march=native", "-std=c99", "-ffp-contract=off", "-fno-trapping-math",
               "-fPIC", "-shared")
#: Warnings every generated or template C file must pass (issue: embedded package).
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wdouble-promotion", "-Wfloat-conversion",
                "-Wmissing-prototypes", "-Werror")
#: Seconds one compilation may take before the compiler is killed (a hanging compiler):
#: the c backend's library compiles in about a second; ten minutes leave room for a large
#: plug-in on a loaded machine.
COMPILE_TIMEOUT = 600.0
#: Seconds ``$CC --version`` may take (it is asked for the cache key).
VERSION_TIMEOUT = 120.0


class CompilerError(RuntimeError):
    """The C compiler failed, or what it built cannot be used.

    The first line of the message is self-contained (the command line prints only it):
    it names the compiler and, when there is one, the compiler's first error line; the
    following lines, if any, are the end of the compiler's output.
    """


class CompilerNotFoundError(CompilerError):
    """No C compiler on this machine."""


def compiler_command() -> list[str]:
    """The C compiler as command words: ``$CC`` if set, else the first of cc, gcc, clang.

    ``$CC`` is split into shell words (:func:`shlex.split`: quotes are honoured, nothing
    is expanded), as make does, and every word is used: ``CC="ccache gcc"``,
    ``CC="gcc -m64"``. The first word is looked up on ``PATH``.
    """
    text = os.environ.get("CC", "")
    if text.strip():
        try:
            words = shlex.split(text)
        except ValueError as exc:
            raise CompilerNotFoundError(f"no C compiler found: $CC ({text!r}) is not a list "
                                        f"of shell words ({exc})") from None
        path = shutil.which(words[0])
        if path is None:
            raise CompilerNotFoundError(
                f"no C compiler found (looked for {words[0]}, the first word of $CC "
                f"{text!r}); install gcc or clang, or set CC")
        return [path, *words[1:]]
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    raise CompilerNotFoundError("no C compiler found (looked for cc, gcc, clang); install "
                                "gcc or clang, or set CC")


def find_compiler() -> str:
    """:func:`compiler_command` as one string: the compiler's path, or, when ``$CC`` has
    several words, the words joined as a shell would read them (for make's ``CC``)."""
    command = compiler_command()
    return command[0] if len(command) == 1 else shlex.join(command)


#: Prefix of the temporary entries a build makes in the cache (all removed on any exit).
_TMP_PREFIX = ".tmp-"
#: Format version of the JSON record next to each library.
_RECORD_FORMAT = 1
#: Symbol of the build key compiled into every library of :func:`compile_shared`.
_KEY_SYMBOL = "wb_build_key"
#: Largest library [B] read from the cache (ours are well below 10 MB): a larger file at
#: a library's path is a bad entry, not read into memory.
_MAX_LIBRARY_BYTES = 256 << 20
#: Largest record [B] (a record is ~200 B).
_MAX_RECORD_BYTES = 4096

#: The process's temporary cache for what the cache root cannot take (an entry that cannot
#: be replaced, a root that vanished or turned read-only during a command), created once.
_fallback_cache: Path | None = None
_warned_caches: set[str] = set()  # unusable caches and entries already reported on stderr
#: Descriptors of the memfds libraries were loaded from, kept open while the process
#: lives (a loaded library is never unloaded): glibc finds a library already loaded by its
#: path name, so a descriptor number, and with it ``/proc/self/fd/N``, must not be reused.
_library_descriptors: list[int] = []


def _configured_cache() -> Path:
    return configured_root()


def _unusable_reason(path: Path) -> str | None:
    """Why ``path`` cannot hold the cache (None: it can; it is created if missing):
    :func:`workbench.core.cache.unusable_reason`."""
    return unusable_reason(path)


def _temporary_cache() -> Path:
    """The process's temporary cache: created once, removed at interpreter exit; a
    :class:`CompilerError` if no temporary directory can be made."""
    global _fallback_cache
    if _fallback_cache is None or not _fallback_cache.is_dir():
        try:
            _fallback_cache = Path(tempfile.mkdtemp(prefix="workbench-cache-"))
        except OSError as exc:
            raise CompilerError(
                f"no directory for the compile cache: {_configured_cache()} ($WORKBENCH_CACHE) "
                f"is not usable and no temporary directory can be made ($TMPDIR: "
                f"{exc.strerror or exc})") from None
        atexit.register(shutil.rmtree, str(_fallback_cache), ignore_errors=True)
    return _fallback_cache


def _warn_once(key: str, message: str) -> None:
    if key not in _warned_caches:
        _warned_caches.add(key)
        print(f"warning: {message}", file=sys.stderr)


def cache_dir() -> Path:
    """Directory of compiled libraries: the workbench's cache root, ``$WORKBENCH_CACHE`` or
    ``~/.cache/…`` (:func:`workbench.core.cache.cache_root`, shared with the other stores).

    If that directory cannot be used (not a directory, cannot be created or written), a
    temporary directory (one per process, removed at exit) is used instead and
    ``warning: compile cache <path> is not usable (<reason>); using a temporary one`` is
    printed on stderr, once per process for each unusable path; a :class:`CompilerError`
    naming ``$WORKBENCH_CACHE`` and ``$TMPDIR`` if no temporary directory can be made.
    """
    try:
        return cache_root()
    except (OSError, ValueError) as exc:  # core.cache says ValueError, with the reason
        reason = (str(exc).rpartition("($TMPDIR: ")[2].rstrip(")")
                  if isinstance(exc, ValueError) else exc.strerror or exc)
        raise CompilerError(
            f"no directory for the compile cache: {_configured_cache()} ($WORKBENCH_CACHE) is "
            f"not usable and no temporary directory can be made ($TMPDIR: {reason})"
        ) from None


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


# --- running the compiler ----------------------------------------------------------------

def _live_members(group: int) -> bool:
    """Whether a process of the process group ``group`` still runs (zombies do not:
    they write nothing). ``False`` where ``/proc`` cannot tell."""
    try:
        entries = os.listdir("/proc")
    except OSError:
        return False
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as handle:
                fields = handle.read().rpartition(b")")[2].split()
        except OSError:  # gone meanwhile
            continue
        if len(fields) > 2 and int(fields[2]) == group and fields[0] not in (b"Z", b"X"):
            return True
    return False


def _stop(process: subprocess.Popen) -> None:
    """Kill every process of ``process``'s group, wait until none runs, reap ``process``.

    SIGKILL reaches every member at once (a ``cc1`` whose ``gcc`` died runs on in the
    group); the wait is bounded (a killed process dies at its next scheduling), so that
    the build directory is removed only when nothing can write into it any more.
    """
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass  # the group is empty: the compiler and all it started have exited
    else:
        for _ in range(5000):
            if not _live_members(process.pid):
                break
            time.sleep(0.001)
    if process.poll() is None:  # it left the group (setsid): not reaped, so still ours
        process.kill()
    process.wait()


#: Bytes of a compiler's output kept: its beginning (where the first error is) and end.
_OUTPUT_HEAD, _OUTPUT_TAIL = 1 << 20, 8192


def _output_file() -> int:
    """A descriptor for the compiler's output: an anonymous memfd, else an unnamed
    temporary file. A file, not a pipe: a child of a killed compiler holding a pipe's
    end open would keep its reader waiting for an end of file."""
    try:
        return os.memfd_create("compiler-output")
    except (AttributeError, OSError):
        pass
    try:
        with tempfile.TemporaryFile() as stream:
            return os.dup(stream.fileno())
    except OSError as exc:
        raise CompilerError(f"no file for the C compiler's output: no memfd and no "
                            f"temporary file ($TMPDIR: {exc.strerror or exc})") from None


def _read_output(handle: int) -> str:
    """The output written to ``handle``: at most its first and last bytes
    (:data:`_OUTPUT_HEAD`, :data:`_OUTPUT_TAIL`)."""
    size = os.lseek(handle, 0, os.SEEK_END)
    os.lseek(handle, 0, os.SEEK_SET)
    head = os.read(handle, min(size, _OUTPUT_HEAD))
    if size > _OUTPUT_HEAD:
        os.lseek(handle, max(_OUTPUT_HEAD, size - _OUTPUT_TAIL), os.SEEK_SET)
        head += b"\n...\n" + os.read(handle, _OUTPUT_TAIL)
    return head.decode(errors="replace")


def _run(command: list[str], compiler: list[str], what: str, timeout: float,
         env: dict | None = None) -> tuple[int, str]:
    """Run ``command`` (a call of ``compiler``) in a process group of its own: (status,
    output).

    stdin is ``/dev/null``, stdout and stderr one file (:func:`_output_file`). Only the
    compiler itself is waited for; then, and on every other way out — an error, an
    interrupt, ``timeout`` seconds passed — the whole group is killed and the compiler
    reaped (:func:`_stop`): nothing of it runs on when this returns or raises. ``what``
    names the call in the messages ("building wb_loop").
    """
    handle = _output_file()
    try:
        process = None
        try:
            # Held back until `process` is bound: an interrupt between the fork and the
            # assignment would leave a compiler nobody kills.
            with deferred_signals():
                process = subprocess.Popen(command, stdin=subprocess.DEVNULL,
                                           stdout=handle, stderr=subprocess.STDOUT,
                                           env=env, process_group=0)
            try:
                status = process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                raise CompilerError(f"C compiler {_display(compiler)} did not finish {what} "
                                    f"within {timeout:g} s: killed") from None
        except OSError as exc:
            raise CompilerError(f"C compiler {_display(compiler)} cannot be run ({what}): "
                                f"{exc.strerror or exc}") from None
        finally:
            if process is not None:
                _stop(process)
        return status, _read_output(handle)
    finally:
        os.close(handle)


def _display(command: list[str]) -> str:
    """The compiler as :func:`find_compiler` shows it (without the arguments of a call)."""
    return command[0] if len(command) == 1 else shlex.join(command)


def _compiler_identity(command: list[str]) -> str:
    """Compiler version and the machine: -march=native code must not load on another CPU
    from a shared cache. Once per process and compiler (``cc --version`` is a process)."""
    return _identity(tuple(command))


@lru_cache(maxsize=8)
def _identity(command: tuple[str, ...]) -> str:
    command = list(command)
    import platform
    _, output = _run([*command, "--version"], command, "printing its version",
                     VERSION_TIMEOUT)
    version = output.splitlines()[0] if output else command[0]
    return "|".join([version, platform.machine(), platform.processor(), _cpu()])


def _cpu() -> str:
    """The CPU's model name and its feature flags (what -march=native compiles for: two
    machines of one model name may differ in their flags, e.g. AVX-512 on one VM and not
    on another), from the first processor of /proc/cpuinfo."""
    found: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                for prefix in ("model name", "flags"):
                    if line.startswith(prefix) and prefix not in found:
                        found[prefix] = line.strip()
                if len(found) == 2:
                    break
    except OSError:
        pass
    return "|".join(found.get(prefix, "") for prefix in ("model name", "flags"))


def _build_key(source: str, flags, command: list[str]) -> str:
    """The cache key: the source, the flags, the compiler's words (``$CC``'s flags change
    the library too) and its identity (incl. the CPU)."""
    return hashlib.sha256("\0".join([source, *flags, *command, _compiler_identity(command)])
                          .encode()).hexdigest()[:24]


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


# --- the cache's entries -------------------------------------------------------------------

def _record_path(target: Path) -> Path:
    return target.with_suffix(".json")


def _record(target: Path, key: str, data: bytes) -> bytes:
    return (json.dumps({"format": _RECORD_FORMAT, "key": key, "library": target.name,
                        "size": len(data), "sha256": hashlib.sha256(data).hexdigest()},
                       indent=1) + "\n").encode()


def _cached_library(target: Path, key: str) -> tuple[bytes | None, str]:
    """``(bytes, "")`` of the cached library if its entry vouches for it, else ``(None,
    why not)`` (``"not built"`` when neither file is there)."""
    data, library_problem = read_regular(target, _MAX_LIBRARY_BYTES)
    text, record_problem = read_regular(_record_path(target), _MAX_RECORD_BYTES)
    if library_problem == "absent" and record_problem == "absent":
        return None, "not built"
    if library_problem is not None:
        return None, f"library {library_problem}"
    if record_problem is not None:
        return None, "no record" if record_problem == "absent" else f"record {record_problem}"
    try:
        record = json.loads(text)
    except ValueError as exc:
        return None, f"unreadable record ({exc})"
    if not isinstance(record, dict) or record.get("format") != _RECORD_FORMAT:
        return None, "record of another format"
    if record.get("key") != key:
        return None, "record of another build key"
    if record.get("size") != len(data) or \
            record.get("sha256") != hashlib.sha256(data).hexdigest():
        return None, "library bytes do not match the record"
    return data, ""


class _NotStored(Exception):
    """An entry could not be written in a cache directory (the reason)."""


def _new_file(directory: Path, content: bytes, mode: int) -> str:
    """A new file of ``content`` in ``directory`` under a fresh temporary name, created
    with ``mode`` (the umask applies, as to any new file); returns its path."""
    while True:
        path = os.path.join(directory, f"{_TMP_PREFIX}{secrets.token_hex(8)}.part")
        try:
            handle = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL
                             | getattr(os, "O_NOFOLLOW", 0), mode)
        except FileExistsError:
            continue
        break
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(content)
    except BaseException:
        discard(path)
        raise
    return path


def _make_room(path: Path) -> None:
    """Let a rename put a file at ``path``: an empty directory there is removed; one that
    is not empty belongs to someone (``_NotStored``). A file, link, FIFO, socket or device
    there is replaced by the rename itself (a link's target is untouched)."""
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISDIR(info.st_mode):
        try:
            os.rmdir(path)
        except OSError as exc:
            raise _NotStored(f"{path} is a directory that is not empty") from exc


def _store(directory: Path, target_name: str, data: bytes, key: str) -> Path:
    """Write the library ``data`` and its record into ``directory`` (library first, then
    the record, both renamed into place with the signals held back); its path, or
    ``_NotStored``."""
    target = directory / target_name
    entries = ((target, data, 0o777), (_record_path(target), _record(target, key, data),
                                       0o666))
    written: list[str] = []
    try:
        for path, content, mode in entries:
            _make_room(path)
            written.append(_new_file(directory, content, mode))
        with deferred_signals():
            for (path, _, _), tmp in zip(entries, written, strict=True):
                os.replace(tmp, path)
        written.clear()
    except OSError as exc:
        raise _NotStored(f"cannot write in {directory}: {exc.strerror or exc}") from exc
    finally:
        for tmp in written:
            discard(tmp)
    return target


def _install(target: Path, data: bytes, key: str) -> Path | None:
    """Store a freshly built library at ``target`` (healing whatever bad entry is there),
    or, if the cache cannot take it, in the process's temporary cache with one warning.
    Its path, or ``None`` if no directory could take it."""
    try:
        return _store(target.parent, target.name, data, key)
    except _NotStored as exc:
        reason = str(exc)
    if _unusable_reason(target.parent) is None:  # e.g. the cache was removed: made again
        try:
            return _store(target.parent, target.name, data, key)
        except _NotStored as exc:
            reason = str(exc)
    try:
        fallback = _temporary_cache()
    except CompilerError:
        fallback = None
    if fallback is None or fallback == target.parent:
        _warn_once(str(target), f"compile cache: the library {target.name} is not cached "
                   f"({reason})")
        return None
    _warn_once(str(target), f"compile cache entry {target} cannot be written ({reason}); "
               "using a temporary one")
    try:
        return _store(fallback, target.name, data, key)
    except _NotStored:
        return None


# --- building -------------------------------------------------------------------------------

class _DirectoryLost(Exception):
    """The build directory could not be made, or vanished under the compiler."""


def _remove_tree(path: Path) -> None:
    """Remove a build directory (nothing writes into it any more: the compiler's group is
    gone); gone already is fine, and so is a cache made read-only meanwhile (nothing more
    can be done there)."""
    shutil.rmtree(path, ignore_errors=True)


def _build_in(directory: Path, source: str, stem: str, flags, command: list[str],
              key: str) -> bytes:
    """Compile ``source`` in a temporary directory of ``directory``: the library's bytes;
    a :class:`CompilerError` if the compiler fails, ``_DirectoryLost`` if the directory
    does not hold the build."""
    try:
        build = Path(tempfile.mkdtemp(prefix=_TMP_PREFIX, dir=directory))
    except OSError as exc:
        raise _DirectoryLost(f"{directory}: {exc.strerror or exc}") from None
    try:
        c_file = build / f"{stem}.c"
        out = build / "lib.so"
        try:
            c_file.write_text(_keyed_source(source, key))
        except OSError as exc:
            raise _DirectoryLost(f"{directory}: {exc.strerror or exc}") from None
        # TMPDIR inside the build directory: the compiler's own temporary files (.s, .o)
        # go where the clean-up reaches them.
        status, output = _run([*command, *flags, "-o", str(out), str(c_file), "-lm"],
                              command, f"building {stem}", COMPILE_TIMEOUT,
                              env={**os.environ, "TMPDIR": str(build)})
        if not build.is_dir():
            raise _DirectoryLost(f"{directory}: removed while the compiler ran")
        data, problem = read_regular(out, _MAX_LIBRARY_BYTES)
        if status != 0:
            why = (f"killed by signal {-status}" if status < 0 else f"exit status {status}")
        elif problem == "absent":
            why = "exit status 0 but no library written"
        elif problem is not None:
            why = f"exit status 0 but the library is {problem}"
        elif not data:
            why = "exit status 0 but an empty library written"
        else:
            return data
        tail = output[-4000:].replace(str(build) + os.sep, "").rstrip()
        raise CompilerError(f"C compiler {_display(command)} failed to build {stem} ({why}): "
                            f"{first_error_line(output, str(build))}"
                            + (f"\n{tail}" if tail else ""))
    finally:
        _remove_tree(build)


def _build(source: str, stem: str, flags, command: list[str], key: str, directory: Path
           ) -> bytes:
    """:func:`_build_in` the cache ``directory``, else (it vanished, or became read-only)
    in the process's temporary cache."""
    try:
        return _build_in(directory, source, stem, flags, command, key)
    except _DirectoryLost as exc:
        fallback = _temporary_cache()
        if fallback == directory:
            raise CompilerError(f"C compiler {_display(command)} cannot build {stem}: no "
                                f"usable directory ({exc})") from None
        _warn_once(str(directory), f"compile cache {directory} is not usable ({exc}); "
                   "using a temporary one")
    try:
        return _build_in(fallback, source, stem, flags, command, key)
    except _DirectoryLost as exc:
        raise CompilerError(f"C compiler {_display(command)} cannot build {stem}: no "
                            f"usable directory ({exc})") from None


# --- loading --------------------------------------------------------------------------------

def _embedded_key_problem(library: ctypes.CDLL, key: str) -> str | None:
    try:
        embedded = (ctypes.c_char * (len(key) + 1)).in_dll(library, _KEY_SYMBOL).value
    except ValueError:  # symbol not found
        return f"no {_KEY_SYMBOL} in the library"
    if embedded != key.encode():
        return f"the library is another build ({embedded.decode(errors='replace')[:40]})"
    return None


def _load_checked(path: str, key: str, name: str) -> tuple[ctypes.CDLL | None, str | None]:
    """(library, None), or (None, why not): loaded, and its embedded key is ``key``."""
    try:
        library = ctypes.CDLL(path)
    except OSError as exc:  # the message without the (private) path
        message = (str(exc).splitlines() or [type(exc).__name__])[0]
        return None, f"cannot be loaded ({message.replace(path, name)})"
    problem = _embedded_key_problem(library, key)
    if problem is None:
        return library, None
    # Unload it: glibc's dlopen would hand this handle out again for the same path.
    import _ctypes
    _ctypes.dlclose(library._handle)
    return None, problem


def _load_from_memory(data: bytes, name: str, key: str
                      ) -> tuple[ctypes.CDLL | None, str | None]:
    """:func:`_load_checked` of ``data`` through an anonymous memfd (no file anyone else
    can change); ``(None, None)`` where memfds are not available."""
    try:
        handle = os.memfd_create(name)
    except (AttributeError, OSError):
        return None, None
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(handle, view):]
        library, problem = _load_checked(f"/proc/self/fd/{handle}", key, name)
    except BaseException:
        os.close(handle)
        raise
    if library is None:
        os.close(handle)
    else:
        _library_descriptors.append(handle)  # see its comment: never reused
    return library, problem


def _load_from_copy(data: bytes, name: str, key: str
                    ) -> tuple[ctypes.CDLL | None, str | None]:
    """:func:`_load_checked` of ``data`` written to a private directory (of the cache, else
    of the temporary cache), removed at once: a new path, so a library loaded earlier in
    this process is never handed out instead."""
    for directory in (cache_dir, _temporary_cache):
        try:
            private = Path(tempfile.mkdtemp(prefix=_TMP_PREFIX, dir=directory()))
        except (OSError, CompilerError):
            continue
        try:
            path = private / name
            path.write_bytes(data)
            return _load_checked(str(path), key, name)
        except OSError:
            continue
        finally:
            shutil.rmtree(private, ignore_errors=True)
    return None, "no directory to load it from"


def _load_bytes(data: bytes, name: str, key: str) -> tuple[ctypes.CDLL | None, str | None]:
    """The library of ``data``, checked (:func:`_load_checked`): from memory, else (no
    memfd, or a system that maps no code from one) from a private copy."""
    library, problem = _load_from_memory(data, name, key)
    if library is not None:
        return library, None
    library, second = _load_from_copy(data, name, key)
    if library is not None:
        return library, None
    return None, problem or second


def _compile(source: str, stem: str, flags, key: str | None = None
             ) -> tuple[Path, str, list[str], bytes | None, str]:
    """(the library's path in the cache, key, compiler, its verified bytes or None, why
    not); ``key`` given: the caller's, already covering the source."""
    command = compiler_command()
    key = key or _build_key(source, flags, command)
    target = cache_dir() / f"{stem}-{key}.so"
    data, problem = _cached_library(target, key)
    return target, key, command, data, problem


def compile_shared(source: str, stem: str, flags=SPEED_FLAGS) -> Path:
    """Compile C ``source`` to a shared library in the cache (reused when unchanged).

    A cached library is reused only if its entry is sound and its bytes match its record
    (else it is rebuilt and its entry replaced). The library also defines ``const char
    wb_build_key[]``, checked by :func:`load_shared`, which also rebuilds a library that
    does not load. Raises :class:`CompilerError` (or :class:`CompilerNotFoundError`).
    """
    target, key, command, data, _ = _compile(source, stem, flags)
    if data is not None:
        return target
    data = _build(source, stem, flags, command, key, target.parent)
    path = _install(target, data, key)
    if path is None:
        raise CompilerError(f"the library {target.name} built by C compiler "
                            f"{_display(command)} cannot be stored in any directory")
    return path


def load_shared(source: str, stem: str, flags=SPEED_FLAGS) -> ctypes.CDLL:
    """:func:`compile_shared` and load the library with ctypes, checked.

    The library is loaded from the bytes that were checked against the record (not from
    its path again). A cached library that has no matching record, does not load or
    whose embedded build key is not the expected one is rebuilt once; if the new build
    does not load either, a :class:`CompilerError`.
    """
    return _load(lambda: source, stem, flags, None)


def _derived_key(identity: str, flags, command: list[str]) -> str:
    """The cache key of :func:`load_derived`: the identity (not the source), the flags,
    the compiler's words and its identity (incl. the CPU)."""
    return hashlib.sha256("\0".join(["derived", identity, *flags, *command,
                                     _compiler_identity(command)]).encode()).hexdigest()[:24]


def load_derived(identity: str, make_source, stem: str, flags=SPEED_FLAGS) -> ctypes.CDLL:
    """:func:`load_shared` of the source ``make_source()`` makes, keyed by ``identity``
    instead of the source: a string that determines the source (a
    :class:`~workbench.loop_structure.LoopStructure` key covers the workbench's sources,
    the tools' versions and the structure), so that a cached library is found without
    generating its source (no sympy, no casadi) and the source is generated only to build
    one. The flags, the compiler and the machine are in the key too, as for
    :func:`load_shared`. When the workbench's sources changed on disk during this process
    (:func:`~workbench.core.source_digest.sources_changed`), the identity may not name the
    code running: the library is then keyed by its generated source, as
    :func:`load_shared` keys one."""
    from workbench.core.source_digest import sources_changed
    if sources_changed():
        return load_shared(make_source(), stem, flags)
    return _load(make_source, stem, flags, _derived_key(identity, flags, compiler_command()))


def compile_derived(identity: str, make_source, stem: str, flags=SPEED_FLAGS) -> Path:
    """:func:`compile_shared` keyed as :func:`load_derived`: the library's path in the
    cache, built if its entry is not sound (keyed by the source when the sources changed
    during this process, as :func:`load_derived`)."""
    from workbench.core.source_digest import sources_changed
    if sources_changed():
        return compile_shared(make_source(), stem, flags)
    command = compiler_command()
    key = _derived_key(identity, flags, command)
    target, key, command, data, _ = _compile(None, stem, flags, key)
    if data is not None:
        return target
    data = _build(make_source(), stem, flags, command, key, target.parent)
    path = _install(target, data, key)
    if path is None:
        raise CompilerError(f"the library {target.name} built by C compiler "
                            f"{_display(command)} cannot be stored in any directory")
    return path


def _load(make_source, stem: str, flags, key: str | None) -> ctypes.CDLL:
    source = make_source() if key is None else None
    target, key, command, data, problem = _compile(source, stem, flags, key)
    if data is not None:
        library, problem = _load_bytes(data, target.name, key)
        if library is not None:
            return library
    source = make_source() if source is None else source
    data = _build(source, stem, flags, command, key, target.parent)
    _install(target, data, key)
    library, second = _load_bytes(data, target.name, key)
    if library is not None:
        return library
    raise CompilerError(f"the library {target.name} built by C compiler {_display(command)} "
                        f"is not usable: {second} (first attempt: {problem})")


def _scratch_directory() -> tempfile.TemporaryDirectory:
    """A temporary directory for casadi's generated files: in ``$TMPDIR`` (or the other
    places :mod:`tempfile` tries), else in the cache."""
    try:
        return tempfile.TemporaryDirectory(prefix=_TMP_PREFIX)
    except OSError:  # no usable temporary directory at all
        return tempfile.TemporaryDirectory(prefix=_TMP_PREFIX, dir=cache_dir())


def library_source(loop) -> str:
    """Full C source of the ``c`` backend's library for one closed loop's structure.

    The sizes (``WB_NX``, ``WB_NM``, ``WB_NS``, ``WB_NY``, ``WB_NP_ALL``: the parameters and
    the numbers derived from them), the casadi-generated ``wb_parameters``, ``wb_control``
    and ``wb_step`` of the runtime-parameter form (header first: it carries the work-size
    macros), the delay line of ``workbench/codegen/c/wb_delay_line.h`` and
    the loop of ``workbench/codegen/c/simulate.c``, which defines ``wb_simulate`` (its
    ``p`` in the order of :func:`workbench.codegen.casadi_loop.parameter_symbols`): what
    :func:`build_library` compiles (plus the build key that :func:`compile_shared`
    appends). No number of the loop's parameters is in it.
    """
    from workbench.codegen.casadi_loop import casadi_functions, sizes  # casadi: when needed
    functions = casadi_functions(loop, runtime_parameters=True)
    n = sizes(loop)
    with _scratch_directory() as tmp:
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
    # A lane keeps no samples, but the law's logged signals (wb_control's output 2) are
    # computed all the same: the contract's finiteness check covers them in a lane as in a
    # single run.
    written = {"wb_parameters": None, "wb_control": None, "wb_step": None}
    lanes = "\n".join(lane_function(functions[name], f"{name}_lanes", common, written[name])
                      for name, common in shared.items())
    return lanes + "\n" + template("simulate_lanes.c")


def library_identity(loop) -> str:
    """What the ``c`` backend's library of ``loop`` is derived from: its structure's key
    (the workbench's sources, the tools' versions, the structure) and ``dt``."""
    return f"{loop.structure.key}|dt={loop.settings.dt!r}"


def compile_library(loop) -> Path:
    """The path of the ``c`` backend's library of ``loop`` in the cache (built if needed;
    :func:`build_library` loads it)."""
    core = loop.core
    return compile_derived(library_identity(loop), lambda: library_source(core), "wb_loop")


def build_library(loop) -> ctypes.CDLL:
    """The ``c`` backend's compiled library for one closed loop (``wb_simulate``).

    Shared by every loop of the same structure (the numbers are ``wb_simulate``'s ``p``):
    keyed by :func:`library_identity` (without the control period and the delay, which
    ``wb_simulate`` takes as arguments), in memory and on disk (:func:`load_derived`: a
    cached library is loaded without sympy or casadi; its source is generated only to
    build it). ``build_library.cache_clear()`` empties the memory cache. Raises
    :class:`CompilerError` if it cannot be built or loaded.
    """
    identity = library_identity(loop)
    library = _LIBRARIES.get(identity)
    if library is None:
        core = loop.core
        library = _library(identity, lambda: library_source(core))
        if len(_LIBRARIES) >= 32:
            _LIBRARIES.clear()
        _LIBRARIES[identity] = library
    return library


#: Loaded libraries by the identity of their structure (:func:`build_library`).
_LIBRARIES: dict[str, ctypes.CDLL] = {}


def _library(identity: str, make_source) -> ctypes.CDLL:
    library = load_derived(identity, make_source, "wb_loop")
    double_p, int_p = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    library.wb_simulate.restype = ctypes.c_int
    library.wb_simulate.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_double,
                                    double_p, double_p, double_p, double_p, double_p, int_p,
                                    double_p, double_p, double_p]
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
build_library.cache_clear = _LIBRARIES.clear
