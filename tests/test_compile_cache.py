"""The compile cache of the c backend: compiler failures, unusable caches, healing, sanitizers."""

import contextlib
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from conftest import needs_compiler

from workbench.closed_loop import ClosedLoop
from workbench.codegen import compiler as codegen
from workbench.codegen.casadi_loop import parameter_vector
from workbench.codegen.compiler import (
    CompilerError,
    CompilerNotFoundError,
    build_library,
    cache_dir,
    compile_shared,
    find_compiler,
    library_source,
    load_shared,
)
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.params import SimulationSettings, delay_steps
from workbench.roads.profiles import Bump
from workbench.sim.simulation import RoadSamples, simulate

pytestmark = needs_compiler

SETTINGS = SimulationSettings(duration=0.1)
ROAD = Bump(start=0.01)  # a bump within the short horizon: runs that are not all zeros
OTHER_GAINS = AdaptiveParameters(k1=11.0)  # another parameter set: the same library
#: Another structure (the true θ in e2: other expressions, one more parameter): another library.
OTHER_STRUCTURE = AdaptiveParameters(e2_theta="true")


@pytest.fixture(autouse=True)
def _fresh_library_cache():
    # build_library is lru-cached: every test starts (and leaves) with an empty one.
    build_library.cache_clear()
    yield
    build_library.cache_clear()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    path = tmp_path / "cache"
    monkeypatch.setenv("WORKBENCH_CACHE", str(path))
    return path


def other_store(entry: Path) -> bool:
    """A subdirectory of another store of the workbench's cache (``forms``, …:
    :mod:`workbench.core.cache`), not the compiler's."""
    return entry.is_dir() and not entry.is_symlink() and "." not in entry.name


def entries(path: Path) -> list[str]:
    """The compiler's entries in the cache: its libraries, records and anything
    temporary (other stores' subdirectories aside)."""
    if not path.is_dir():
        return []
    return sorted(p.name for p in path.iterdir() if not other_store(p))


def leftovers(path: Path) -> list[str]:
    """Entries of the cache that are not a library or its record."""
    return [name for name in entries(path) if Path(name).suffix not in (".so", ".json")
            or name.startswith(".")]


def compile_calls(monkeypatch) -> list:
    """Spy on the compiler's runs: the compilations (``-shared``) it was asked for."""
    calls, real_run = [], codegen._run

    def spy(cmd, *a, **k):
        if "-shared" in cmd:
            calls.append(cmd)
        return real_run(cmd, *a, **k)

    monkeypatch.setattr(codegen, "_run", spy)
    return calls


def running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (a zombie writes nothing)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as handle:
            state = handle.read().rpartition(b")")[2].split()[0]
    except (OSError, IndexError):
        return False
    return state not in (b"Z", b"X")


def sound_entry(library: Path, key: str) -> bool:
    """The cache entry of ``library`` is two regular files whose record vouches for it."""
    return codegen._cached_library(library, key)[0] is not None


def loop_for(name="adaptive", gains=None, settings=SETTINGS):
    return ClosedLoop.build(name, controller_params=gains or AdaptiveParameters(),
                            settings=settings)


def source_for(gains=None, settings=SETTINGS) -> str:
    return library_source(loop_for("adaptive", gains, settings))


def run_c(gains=None):
    return simulate("adaptive", ROAD, controller_params=gains, settings=SETTINGS, backend="c")


def run_python():
    return simulate("adaptive", ROAD, settings=SETTINGS)


def assert_same_run(a, b):
    assert a.t.size == b.t.size and np.max(np.abs(a.sprung_acc)) > 0.1
    for name in ("z_s", "zdot_s", "z_u", "zdot_u", "u", "theta_hat", "sprung_acc"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.max(np.abs(x - y)) <= 1e-9 * max(np.max(np.abs(x)), 1e-300), name


def replace_file(path: Path, data: bytes) -> None:
    """New bytes under ``path`` through a new inode: a library mapped in this process
    (from an earlier test) must never be modified in place (SIGBUS)."""
    tmp = path.with_name("replacement.part")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_record(library: Path, key: str) -> None:
    data = library.read_bytes()
    record = {"format": 1, "key": key, "library": library.name, "size": len(data),
              "sha256": hashlib.sha256(data).hexdigest()}
    library.with_suffix(".json").write_text(json.dumps(record))


# --- compiler failures ----------------------------------------------------------------------

@pytest.mark.parametrize("name, status", [("false", "exit status 1"),
                                          ("true", "no library written")])
def test_failing_compiler_is_one_clear_error(name, status, cache, monkeypatch):
    compiler = shutil.which(name)
    monkeypatch.setenv("CC", compiler)
    with pytest.raises(CompilerError) as info:
        run_c()
    first = str(info.value).splitlines()[0]
    assert first.startswith(f"C compiler {compiler} failed to build wb_loop (")
    assert status in first and first.endswith("no error output")
    assert leftovers(cache) == [] and not list(cache.glob("*.so"))


def test_compiler_error_names_the_first_error_line(cache):
    with pytest.raises(CompilerError) as info:
        compile_shared("int f(void) { return undeclared_name; }\n", "broken")
    first = str(info.value).splitlines()[0]
    assert first.startswith(f"C compiler {find_compiler()} failed to build broken (exit status")
    assert re.search(r"broken\.c:1:\d+: error: .*undeclared_name", first), first
    assert str(cache) not in first  # the temporary build directory is not in the message
    assert leftovers(cache) == [] and entries(cache) == []


def test_compiler_not_found_is_a_compiler_error(monkeypatch):
    assert issubclass(CompilerNotFoundError, CompilerError)
    assert issubclass(CompilerError, RuntimeError)
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(CompilerError, match="no C compiler found"):
        find_compiler()


@pytest.mark.parametrize("kind", ["a wrapper first", "flags", "a quoted path"])
def test_cc_is_split_into_shell_words(kind, cache, tmp_path, monkeypatch):
    # CC="ccache gcc", CC="gcc -m64": split as the shell (and make) split it, every word
    # used; the flag defines the answer, so the library proves it was built with it.
    real = shlex.quote(find_compiler())
    log = tmp_path / "wrapper.log"
    if kind == "a wrapper first":  # like ccache: runs the command it is given
        wrapper = tmp_path / "wrap"
        wrapper.write_text(f'#!/bin/sh\necho "$@" >> {log}\nexec "$@"\n')
        wrapper.chmod(0o755)
        cc = f"{wrapper} {real} -DWB_ANSWER=42"
    elif kind == "flags":
        cc = f"{real} -DWB_ANSWER=42"
    else:  # a compiler whose path has spaces, quoted as the shell wants it
        folder = tmp_path / "my tools"
        folder.mkdir()
        (folder / "my cc").write_text(f'#!/bin/sh\nexec {real} "$@"\n')
        (folder / "my cc").chmod(0o755)
        cc = f"'{folder}/my cc' -DWB_ANSWER=42"
    monkeypatch.setenv("CC", cc)
    assert shlex.split(find_compiler()) == codegen.compiler_command()
    assert codegen.compiler_command()[1:] == shlex.split(cc)[1:]
    library = load_shared("int wb_answer(void) { return WB_ANSWER; }\n", "answer")
    assert library.wb_answer() == 42
    if kind == "a wrapper first":
        assert "-DWB_ANSWER=42" in log.read_text() and "-shared" in log.read_text()
    assert leftovers(cache) == []


@pytest.mark.parametrize("cc, words", [("gcc 'unclosed", "is not a list of shell words"),
                                       ("no-such-cc-here -O2", "looked for no-such-cc-here")])
def test_a_bad_cc_is_one_error_line(cc, words, monkeypatch, capsys):
    from workbench.cli import main
    monkeypatch.setenv("CC", cc)
    assert main(["simulate", "--backend", "c", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no C compiler found") and "$CC" in err[0]
    with pytest.raises(CompilerNotFoundError, match=re.escape(words)):
        codegen.compiler_command()


def test_cli_prints_one_error_line(cache, monkeypatch, capsys):
    from workbench.cli import main
    monkeypatch.setenv("CC", shutil.which("false"))
    assert main(["simulate", "--backend", "c", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"error: C compiler {shutil.which('false')} failed to build")


# --- no leftovers ---------------------------------------------------------------------------

def test_keyboard_interrupt_during_compilation_leaves_nothing(cache, monkeypatch):
    real_run = codegen._run

    def interrupted(cmd, *a, **k):
        if "-shared" in cmd:
            assert any(Path(c).parent.parent == cache for c in cmd if c.endswith(".c"))
            raise KeyboardInterrupt
        return real_run(cmd, *a, **k)

    monkeypatch.setattr(codegen, "_run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_c()
    assert entries(cache) == []


def fake_compiler(tmp_path: Path, name: str, build: str) -> Path:
    """A "compiler" script: ``--version`` answers at once; a build runs the shell lines
    ``build`` with ``$out`` the -o path (its TMPDIR is the build directory)."""
    fake = tmp_path / name
    fake.write_text("#!/bin/sh\n"
                    f'if [ "$1" = --version ]; then echo {name} 1.0; exit 0; fi\n'
                    'while [ $# -gt 0 ]; do [ "$1" = -o ] && out=$2; shift; done\n'
                    + textwrap.dedent(build))
    fake.chmod(0o755)
    return fake


def straggler(tmp_path: Path) -> str:
    """Shell lines of a fake compiler: a child like gcc's cc1, writing into the build
    directory for a minute unless it is killed (it ignores SIGINT and SIGTERM: only SIGKILL
    to the whole group stops it); one that was not killed writes ``tmp_path/survived``.
    Bounded, so that a test of a compiler that does not kill it still ends."""
    return f"""\
        ( trap '' INT TERM; i=0
          while [ $i -lt 1200 ]; do echo x >> "$TMPDIR/cc1.s"; sleep 0.05; i=$((i+1)); done
          echo survived > {tmp_path / "survived"} ) &
        straggler=$!
        """


def test_ctrl_c_kills_the_compiler_and_leaves_nothing(cache, tmp_path, monkeypatch):
    # A compiler that writes part of its output, starts a child that keeps writing, then
    # hangs: Ctrl-C (SIGINT to the main thread) must kill both and remove the partial
    # build. The interrupt is sent when the compiler has told (through a FIFO) that it
    # runs: nothing here depends on how fast the machine is.
    started = tmp_path / "started"
    os.mkfifo(started)
    monkeypatch.setenv("CC", str(fake_compiler(tmp_path, "slowcc", straggler(tmp_path) + f"""\
        echo partial > "$out"
        echo "$$ $straggler" > {started}
        exec sleep 3600
        """)))
    main_thread = threading.main_thread().ident
    pids: list[int] = []

    def interrupt_when_started():
        with open(started) as fifo:  # blocks until the compiler has written its pids
            pids.extend(int(p) for p in fifo.read().split())
        signal.pthread_kill(main_thread, signal.SIGINT)

    watcher = threading.Thread(target=interrupt_when_started, daemon=True)
    watcher.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            compile_shared("int f(void) { return 1; }\n", "slow")
    finally:
        with contextlib.suppress(OSError):  # unblock the watcher if no compiler started
            os.close(os.open(started, os.O_WRONLY | os.O_NONBLOCK))
        watcher.join(timeout=600)  # a guard against hanging only
    alive = [pid for pid in pids if running(pid)]
    for pid in alive:  # before the fix the child ran on: do not leave it to the machine
        os.kill(pid, signal.SIGKILL)
    assert len(pids) == 2 and alive == []  # the compiler and its child: killed and gone
    assert entries(cache) == [] and not (tmp_path / "survived").exists()


def test_a_killed_compiler_takes_its_children_along(cache, tmp_path, monkeypatch):
    # gcc killed (the OOM killer, a user's kill) while its cc1 runs on: one error line,
    # and nothing of the compiler survives to write into the cache.
    pid_file = tmp_path / "pids"
    monkeypatch.setenv("CC", str(fake_compiler(tmp_path, "killedcc", straggler(tmp_path) + f"""\
        echo "$$ $straggler" > {pid_file}
        kill -9 $$
        """)))
    try:
        with pytest.raises(CompilerError) as info:
            compile_shared("int f(void) { return 1; }\n", "killed")
        assert "failed to build killed (killed by signal 9)" in str(info.value)
        pids = [int(p) for p in pid_file.read_text().split()]
        assert len(pids) == 2 and not any(running(p) for p in pids)
        assert leftovers(cache) == [] and entries(cache) == []
        assert not (tmp_path / "survived").exists()
    finally:  # before the fix the child ran on: do not leave it to the machine
        for pid in (int(p) for p in pid_file.read_text().split()[1:]) \
                if pid_file.exists() else ():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_a_hanging_compiler_is_killed_after_the_timeout(cache, tmp_path, monkeypatch):
    # A compiler that never finishes (it waits for a FIFO nobody writes): after
    # COMPILE_TIMEOUT one error line, the compiler's group killed, nothing left.
    never = tmp_path / "never"
    os.mkfifo(never)
    pid_file = tmp_path / "pids"
    monkeypatch.setenv("CC", str(fake_compiler(tmp_path, "hangcc", straggler(tmp_path) + f"""\
        echo "$$ $straggler" > {pid_file}
        exec cat {never}
        """)))
    monkeypatch.setattr(codegen, "COMPILE_TIMEOUT", 1.0, raising=False)

    def release():  # a guard against hanging only: lets the compiler finish (and fail)
        with contextlib.suppress(OSError):
            os.close(os.open(never, os.O_WRONLY | os.O_NONBLOCK))
    guard = threading.Timer(300, release)
    guard.start()
    try:
        with pytest.raises(CompilerError) as info:
            compile_shared("int f(void) { return 1; }\n", "hang")
        first = str(info.value).splitlines()[0]
        assert first == f"C compiler {tmp_path / 'hangcc'} did not finish building hang " \
            "within 1 s: killed", first
        pids = [int(p) for p in pid_file.read_text().split()]
        assert len(pids) == 2 and not any(running(p) for p in pids)
        assert entries(cache) == [] and not (tmp_path / "survived").exists()
    finally:
        guard.cancel()
        release()  # a compiler the fix did not kill
        for pid in (int(p) for p in pid_file.read_text().split()[1:]) \
                if pid_file.exists() else ():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_concurrent_builds_of_one_key_are_safe(cache):
    source = "int wb_answer(void) { return 42; }\n"
    with ThreadPoolExecutor(4) as pool:
        paths = list(pool.map(lambda _: compile_shared(source, "answer"), range(4)))
    assert len(set(paths)) == 1
    assert leftovers(cache) == []
    library = load_shared(source, "answer")
    assert library.wb_answer() == 42
    record = json.loads(paths[0].with_suffix(".json").read_text())
    assert record["library"] == paths[0].name and record["size"] == paths[0].stat().st_size


# --- a cache that heals -----------------------------------------------------------------------

def test_record_sits_next_to_the_library_and_a_cached_build_is_reused(cache, monkeypatch):
    reference = run_c()
    (library,) = cache.glob("wb_loop-*.so")
    record = json.loads(library.with_suffix(".json").read_text())
    key = library.stem.split("-", 1)[1]
    data = library.read_bytes()
    assert record == {"format": 1, "key": key, "library": library.name, "size": len(data),
                      "sha256": hashlib.sha256(data).hexdigest()}
    build_library.cache_clear()
    calls = compile_calls(monkeypatch)
    assert_same_run(reference, run_c())
    assert calls == []


@pytest.mark.parametrize("damage", ["truncated", "empty", "no record", "garbage record",
                                    "not ELF, record rewritten to match"])
def test_damaged_library_is_rebuilt_once(damage, cache, monkeypatch):
    # Built (not loaded: compile_shared) in this cache, then damaged as another process or
    # a full disk could leave it.
    library = codegen.compile_library(loop_for())
    good = library.read_bytes()
    key = library.stem.split("-", 1)[1]
    if damage == "truncated":  # dlopen of a truncated ELF may even crash (SIGBUS): the
        replace_file(library, good[:len(good) // 2])  # hash check must catch it before
    elif damage == "empty":
        replace_file(library, b"")
    elif damage == "no record":
        library.with_suffix(".json").unlink()
    elif damage == "garbage record":
        library.with_suffix(".json").write_text("{not json")
    else:  # the record vouches for the bad bytes: only the load fails (OSError)
        replace_file(library, b"not an ELF file\n" * 100)
        write_record(library, key)
    calls = compile_calls(monkeypatch)
    result = run_c()
    assert len(calls) == 1, "rebuilt exactly once"
    assert library.read_bytes() == good  # the same build again (gcc is deterministic)
    assert sound_entry(library, key)
    assert_same_run(run_python(), result)
    assert leftovers(cache) == []


@pytest.mark.parametrize("forgery", ["library only", "library and record",
                                     "library, record rewritten to match"])
def test_library_of_another_structure_is_detected(forgery, cache, tmp_path, monkeypatch):
    ours = codegen.compile_library(loop_for())
    theirs = codegen.compile_library(loop_for(gains=OTHER_STRUCTURE))
    assert ours != theirs
    key = ours.stem.split("-", 1)[1]
    replace_file(ours, theirs.read_bytes())
    if forgery == "library and record":
        shutil.copyfile(theirs.with_suffix(".json"), ours.with_suffix(".json"))
    elif forgery.endswith("rewritten to match"):  # passes the record: the embedded key
        write_record(ours, key)                    # must catch it after loading
    calls = compile_calls(monkeypatch)
    result = run_c()
    assert len(calls) == 1, "rebuilt exactly once"
    assert sound_entry(ours, key)
    assert leftovers(cache) == []
    # The results are those of a fresh build (another cache) and not the other set's.
    build_library.cache_clear()
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "fresh"))
    assert_same_run(run_c(), result)
    other = run_c(OTHER_STRUCTURE)
    assert np.max(np.abs(other.sprung_acc - result.sprung_acc)) > 1e-6


def test_a_library_that_never_loads_is_a_compiler_error(cache, tmp_path, monkeypatch):
    # A "compiler" that writes garbage: built, does not load, rebuilt ... still does not.
    fake = tmp_path / "junkcc"
    fake.write_text("#!/bin/sh\n"
                    'if [ "$1" = --version ]; then echo junkcc 1.0; exit 0; fi\n'
                    'while [ $# -gt 0 ]; do [ "$1" = -o ] && out=$2; shift; done\n'
                    'echo "not an ELF file" > "$out"\n')
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    calls = compile_calls(monkeypatch)
    with pytest.raises(CompilerError) as info:
        load_shared("int f(void) { return 1; }\n", "junk")
    first = str(info.value).splitlines()[0]
    assert str(fake) in first and "is not usable" in first and "cannot be loaded" in first
    assert len(calls) == 1  # built now: the retry loads from a fresh path, no recompilation
    assert leftovers(cache) == []
    calls.clear()
    with pytest.raises(CompilerError, match="is not usable"):  # cached: rebuilt once
        load_shared("int f(void) { return 1; }\n", "junk")
    assert len(calls) == 1 and leftovers(cache) == []


# --- unusable caches --------------------------------------------------------------------------

WARNING = re.compile(r"warning: compile cache (.+) is not usable \((.+)\); using a temporary one")


def test_file_as_cache_warns_once_and_works(tmp_path, monkeypatch, capsys):
    path = tmp_path / "cache-file"
    path.write_text("not a directory\n")
    monkeypatch.setenv("WORKBENCH_CACHE", str(path))
    result = run_c()
    build_library.cache_clear()
    run_c()  # a second build in the process: no second warning
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    match = WARNING.fullmatch(err[0])
    assert match and match[1] == str(path) and match[2] == "not a directory"
    assert path.read_text() == "not a directory\n"
    assert_same_run(run_python(), result)
    temporary = cache_dir()
    assert temporary != path and list(temporary.glob("wb_loop-*.so"))


@pytest.mark.parametrize("case", ["under a regular file", "read-only"])
def test_unusable_cache_falls_back_to_a_temporary_one(case, tmp_path, monkeypatch, capsys):
    if case == "under a regular file":
        (tmp_path / "file").write_text("")
        path = tmp_path / "file" / "cache"
        reason = "cannot create it: Not a directory"
    else:
        # chmod 555 does not stop root: make the cache refuse new files instead.
        path = tmp_path / "readonly"
        path.mkdir()
        real_mkstemp = codegen.tempfile.mkstemp

        def refuse(*a, dir=None, **k):
            if dir is not None and Path(dir) == path:
                raise PermissionError(13, "Permission denied")
            return real_mkstemp(*a, dir=dir, **k)

        monkeypatch.setattr(codegen.tempfile, "mkstemp", refuse)
        reason = "cannot write in it: Permission denied"
    monkeypatch.setenv("WORKBENCH_CACHE", str(path))
    first, second = cache_dir(), cache_dir()
    assert first == second != path and first.is_dir()
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"warning: compile cache {path} is not usable ({reason}); "
                   "using a temporary one"]
    if case == "read-only":
        assert entries(path) == []
        assert run_c().t.size == SETTINGS.steps


def test_temporary_cache_is_removed_at_exit(tmp_path):
    (tmp_path / "file").write_text("")
    env = {**os.environ, "WORKBENCH_CACHE": str(tmp_path / "file")}
    done = subprocess.run([sys.executable, "-c",
                           "from workbench.codegen.compiler import cache_dir; "
                           "p = cache_dir(); assert p.is_dir(); print(p)"],
                          capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert WARNING.fullmatch(done.stderr.strip())
    assert not Path(done.stdout.strip()).exists()


def test_library_source_is_what_build_library_compiles(cache, monkeypatch):
    sources = []
    real = codegen._build
    monkeypatch.setattr(codegen, "_build",
                        lambda source, *a: sources.append(source) or real(source, *a))
    build_library(loop_for())
    assert sources == [source_for()]
    assert "int wb_simulate(int n, int per, int d" in sources[0]


def test_one_compilation_serves_every_parameter_set_of_a_structure(cache, monkeypatch):
    calls = compile_calls(monkeypatch)
    first = run_c()
    second = run_c(OTHER_GAINS)  # another k1: the same library, other numbers
    assert len(calls) == 1
    assert np.max(np.abs(second.sprung_acc - first.sprung_acc)) > 1e-6  # p is used
    build_library.cache_clear()
    assert_same_run(first, run_c())  # from the disk cache: no compilation either
    assert len(calls) == 1 and len(list(cache.glob("wb_loop-*.so"))) == 1
    run_c(OTHER_STRUCTURE)  # the control: another structure compiles
    assert len(calls) == 2


# --- the backend library under AddressSanitizer and UndefinedBehaviorSanitizer --------------

SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all",
            "-fno-omit-frame-pointer", "-g", "-O1"]
SANITIZER_ENV = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
                 "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>

int wb_simulate(int n, int per, int d, double control_period, const double* p,
                const double* m0, const double* roads, const double* refs, double* ring,
                const int* bounded, double* samples, double* final_state, double* failure);

static double* read_doubles(const char* name, long count) {
  double* data = malloc((size_t)count * sizeof *data);
  FILE* file = fopen(name, "rb");
  if (!data || !file || fread(data, sizeof *data, (size_t)count, file) != (size_t)count) {
    fprintf(stderr, "cannot read %ld doubles from %s\n", count, name);
    exit(3);
  }
  fclose(file);
  return data;
}

/* driver n per d control_period theta_hat0 roads.bin refs.bin out.bin np p.bin: the
 * paper's loop, 4 states (the positions bounded), one memory value, 13 rows, np
 * parameters (exactly that many: overruns are caught) */
#define NX 4
#define ROWS 13
int main(int argc, char** argv) {
  int n, per, d, steps, ring_size;
  const int bounded[NX] = {1, 0, 1, 0};
  long periods;
  double *roads, *refs, *ring, *samples, *p, final_state[NX], m0[1], failure[2];
  FILE* out;
  if (argc != 11) return 2;
  m0[0] = strtod(argv[5], 0);
  n = atoi(argv[1]); per = atoi(argv[2]); d = atoi(argv[3]);
  periods = (n + per - 1) / per;
  roads = read_doubles(argv[6], 6L * n);
  refs = read_doubles(argv[7], 3L * periods);
  p = read_doubles(argv[10], atol(argv[9]));
  ring_size = d > 0 ? d : 1;
  ring = calloc((size_t)ring_size, sizeof *ring);
#ifndef WB_DRIVER_SHORT
#define WB_DRIVER_SHORT 0
#endif
  /* exactly the size (WB_DRIVER_SHORT: one too few, the control): overruns are caught */
  samples = malloc((ROWS * (size_t)n - WB_DRIVER_SHORT) * sizeof *samples);
  steps = wb_simulate(n, per, d, strtod(argv[4], 0), p, m0, roads, refs, ring, bounded,
                      samples, final_state, failure);
  out = fopen(argv[8], "wb");
  fwrite(&steps, sizeof steps, 1, out);
  fwrite(final_state, sizeof *final_state, NX, out);
  fwrite(samples, sizeof *samples, ROWS * (size_t)n, out);
  fclose(out);
  free(roads); free(refs); free(ring); free(samples); free(p);
  return 0;
}
"""


@pytest.fixture(scope="module")
def sanitizer_compiler(tmp_path_factory):
    """The compiler, if it builds and runs a trivial program with the sanitizers."""
    tmp = tmp_path_factory.mktemp("sanitizer-probe")
    (tmp / "probe.c").write_text("#include <stdlib.h>\nint main(void) {\n"
                                 "  int* p = malloc(sizeof *p); *p = 0; free(p); return 0;\n}\n")
    try:
        cc = find_compiler()
    except CompilerError as exc:
        pytest.skip(str(exc))
    done = subprocess.run([cc, *SANITIZE, str(tmp / "probe.c"), "-o", str(tmp / "probe")],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"{cc} lacks sanitizer support: {done.stderr.strip()[:200]}")
    run = subprocess.run([str(tmp / "probe")], capture_output=True, text=True,
                         env={**os.environ, **SANITIZER_ENV})
    if run.returncode != 0:
        pytest.skip(f"sanitizer runtime does not work here: {run.stderr.strip()[:200]}")
    return cc


SIGNALS = ("z_s", "zdot_s", "z_u", "zdot_u", "u", "u_applied", "theta_hat", "e1", "e2",
           "sprung_acc", "suspension_travel", "tire_load",
           "tire_deflection")  # the rows of wb_simulate's samples (ClosedLoop.rows)


def sanitized_run(cc, tmp_path, name, gains, settings, *defines):
    """Build the backend library's source (library_source) and DRIVER under the
    sanitizers, run it on the bump: (completed process, steps, final state, samples)."""
    n, per, d = settings.steps, settings.steps_per_control, delay_steps(settings)
    loop = loop_for(name, gains, settings)
    assert loop.rows == SIGNALS
    (tmp_path / "lib.c").write_text(library_source(loop))
    (tmp_path / "driver.c").write_text(DRIVER)
    RoadSamples.from_road(Bump(), settings).matrix.astype(np.float64).tofile(
        tmp_path / "roads.bin")
    np.zeros((3, -(-n // per))).tofile(tmp_path / "refs.bin")  # the zero reference
    parameters = parameter_vector(loop)
    parameters.astype(np.float64).tofile(tmp_path / "p.bin")
    exe = tmp_path / "driver"
    done = subprocess.run([cc, "-std=c99", *SANITIZE, *defines, str(tmp_path / "lib.c"),
                           str(tmp_path / "driver.c"), "-o", str(exe), "-lm"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-4000:]
    run = subprocess.run([str(exe), str(n), str(per), str(d), repr(settings.control_period),
                          repr(gains.theta_hat0), str(tmp_path / "roads.bin"),
                          str(tmp_path / "refs.bin"), str(tmp_path / "out.bin"),
                          str(parameters.size), str(tmp_path / "p.bin")],
                         capture_output=True, text=True, env={**os.environ, **SANITIZER_ENV})
    if run.returncode != 0:
        return run, None, None, None
    raw = (tmp_path / "out.bin").read_bytes()
    steps = int(np.frombuffer(raw[:4], dtype=np.intc)[0])
    final_state = np.frombuffer(raw[4:36], dtype=np.float64)
    samples = np.frombuffer(raw[36:], dtype=np.float64).reshape(len(SIGNALS), n)[:, :steps]
    return run, steps, final_state, samples


@pytest.mark.parametrize("case", ["delay", "no delay", "diverging"])
def test_backend_library_under_sanitizers(case, sanitizer_compiler, tmp_path):
    # 1.5 s: the bump at 1 s is in; about a second per case (python backend included).
    name, gains, settings = "adaptive", AdaptiveParameters(), SimulationSettings(duration=1.5)
    if case == "no delay":
        settings = SimulationSettings(tau=0.0, duration=1.5)
    elif case == "diverging":  # diverges at ~1.27 s: wb_simulate's early return
        name, gains = "adaptive-nocomp", AdaptiveParameters(k1=60.0, k2=60.0)
        settings = SimulationSettings(tau=0.05, duration=1.5)
    assert (delay_steps(settings) > 0) == (case != "no delay")
    reference = simulate(name, "bump", controller_params=gains, settings=settings)  # python backend
    assert reference.diverged == (case == "diverging")

    run, steps, final_state, samples = sanitized_run(sanitizer_compiler, tmp_path, name,
                                                     gains, settings)
    assert run.returncode == 0, run.stderr[-4000:]
    for word in ("runtime error", "AddressSanitizer", "LeakSanitizer"):
        assert word not in run.stderr, run.stderr[-4000:]
    assert steps == reference.t.size
    rms = float(np.sqrt(np.mean(samples[9] ** 2)))
    assert rms == pytest.approx(float(np.sqrt(np.mean(reference.sprung_acc ** 2))), rel=1e-9)
    for row, signal_name in enumerate(SIGNALS):
        ref = getattr(reference, signal_name)
        assert np.max(np.abs(samples[row] - ref)) <= 1e-9 * np.max(np.abs(ref)), signal_name
    scale = [np.max(np.abs(getattr(reference, n))) for n in SIGNALS[:4]]
    assert np.all(np.abs(final_state - reference.final_state) <= 1e-9 * np.array(scale))


def test_sanitizers_catch_an_overrun(sanitizer_compiler, tmp_path):
    # The control: one sample too few for wb_simulate is reported (the checks above bite).
    settings = SimulationSettings(duration=0.01)
    run, *_ = sanitized_run(sanitizer_compiler, tmp_path, "adaptive", AdaptiveParameters(),
                            settings, "-DWB_DRIVER_SHORT=1")
    assert run.returncode != 0 and "heap-buffer-overflow" in run.stderr, run.stderr[-2000:]


def test_the_library_key_names_the_cpu_s_flags_not_only_its_model():
    # -march=native code for one VM may not run on another of the same model name (with
    # or without AVX-512): the key of a shared cache must tell them apart.
    from pathlib import Path

    from workbench.codegen import compiler
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").is_file() else ""
    flags = next((line.strip() for line in text.splitlines() if line.startswith("flags")), "")
    if not flags:
        pytest.skip("no CPU flags to read here")
    assert flags in compiler._cpu()
    assert flags in compiler._identity(tuple(compiler.compiler_command()))
