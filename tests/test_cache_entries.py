"""The compile cache's entries: every kind of bad entry heals (or the library goes to the
temporary cache), never a hang, a traceback or something of the user's deleted; a cache
changed under a running command; no usable temporary directory.

A tiny library (``wb_answer``) stands for the backend's, so that each case compiles in
well under a second. Compilations are counted by a wrapper compiler (``$CC``) that logs
every build and runs the real one.
"""

import hashlib
import json
import os
import shutil
import socket
import stat
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest
from conftest import needs_compiler

from workbench.codegen import compiler as codegen
from workbench.codegen.compiler import CompilerError, build_library, find_compiler, load_shared

pytestmark = needs_compiler

SOURCE = "int wb_answer(void) { return 42; }\n"
STEM = "answer"


@pytest.fixture(autouse=True)
def _fresh_state(monkeypatch):
    build_library.cache_clear()
    monkeypatch.setattr(codegen, "_warned_caches", set())
    yield
    build_library.cache_clear()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    path = tmp_path / "cache"
    monkeypatch.setenv("WORKBENCH_CACHE", str(path))
    return path


@pytest.fixture
def builds(tmp_path, monkeypatch):
    """The log of a wrapper compiler (``$CC``): one line per build (``-shared``)."""
    log = tmp_path / "builds.log"
    log.write_text("")
    wrapper = tmp_path / "countingcc"
    wrapper.write_text(textwrap.dedent(f"""\
        #!/bin/sh
        case " $* " in *" -shared "*) echo build >> {log};; esac
        exec {find_compiler()} "$@"
        """))
    wrapper.chmod(0o755)
    monkeypatch.setenv("CC", str(wrapper))
    return log


def count(log: Path) -> int:
    return len(log.read_text().splitlines())


def entry(cache: Path) -> tuple[Path, Path]:
    """The library and record paths of SOURCE's entry (built once to learn its name)."""
    (library,) = cache.glob(f"{STEM}-*.so")
    return library, library.with_suffix(".json")


def sound(library: Path) -> bool:
    """Two regular files (not links), the record vouching for the library's bytes."""
    record = library.with_suffix(".json")
    if not all(stat.S_ISREG(os.lstat(p).st_mode) for p in (library, record)
               if os.path.lexists(p)) or not (library.exists() and record.exists()):
        return False
    data = library.read_bytes()
    fields = json.loads(record.read_text())
    return (fields.get("key") == library.stem.split("-", 1)[1]
            and fields.get("size") == len(data)
            and fields.get("sha256") == hashlib.sha256(data).hexdigest())


def leftovers(path: Path) -> list[str]:
    return sorted(p.name for p in path.iterdir() if p.name.startswith(".tmp-"))


def make_bad(path: Path, kind: str, elsewhere: Path) -> None:
    """Put a bad entry of ``kind`` at ``path`` (whatever was there removed first)."""
    saved = path.read_bytes() if path.is_file() else b""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif os.path.lexists(path):
        path.unlink()
    if kind == "empty directory":
        path.mkdir()
    elif kind == "FIFO":
        os.mkfifo(path)
    elif kind == "socket":
        # Bound by a name relative to its directory: an AF_UNIX path holds ~107 bytes,
        # less than a test's temporary path under pytest-xdist.
        here = os.getcwd()
        with socket.socket(socket.AF_UNIX) as server:
            os.chdir(path.parent)
            try:
                server.bind(path.name)
            finally:
                os.chdir(here)
    elif kind == "symbolic link to a copy":
        elsewhere.write_bytes(saved)
        path.symlink_to(elsewhere)
    elif kind == "dangling symbolic link":
        path.symlink_to(elsewhere.with_name("nothing-here"))
    elif kind == "symbolic link loop":
        path.symlink_to(path.with_name(path.name + ".loop"))
        path.with_name(path.name + ".loop").symlink_to(path)
    elif kind == "unreadable file":
        path.write_bytes(saved)
        path.chmod(0)
    else:
        raise AssertionError(kind)


KINDS = ["empty directory", "FIFO", "socket", "symbolic link to a copy",
         "dangling symbolic link", "symbolic link loop", "unreadable file"]


@pytest.mark.parametrize("where", ["library", "record"])
@pytest.mark.parametrize("kind", KINDS)
def test_every_bad_entry_heals(kind, where, cache, builds, tmp_path, capsys):
    if kind == "unreadable file" and os.geteuid() == 0:
        pytest.skip("root reads a file without permissions")
    load_shared(SOURCE, STEM)
    library, record = entry(cache)
    path = library if where == "library" else record
    elsewhere = tmp_path / "elsewhere"
    make_bad(path, kind, elsewhere)
    before = count(builds)
    # A FIFO read with a blocking open would hang: the guard opens it for writing (which
    # releases such a reader) after a generous time, and the test then fails.
    released = threading.Event()
    done = threading.Event()

    def guard():
        if not done.wait(300) and kind == "FIFO":
            released.set()
            os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
    threading.Thread(target=guard, daemon=True).start()
    try:
        assert load_shared(SOURCE, STEM).wb_answer() == 42
    finally:
        done.set()
    assert not released.is_set(), "the cache blocked on a FIFO"
    assert count(builds) == before + 1, "rebuilt exactly once"
    assert sound(library) and leftovers(cache) == []
    assert capsys.readouterr().err == ""  # healed: nothing to warn about
    if kind == "symbolic link to a copy":  # the link was replaced, not its target
        assert elsewhere.read_bytes() and not elsewhere.is_symlink()
    build_library.cache_clear()
    assert load_shared(SOURCE, STEM).wb_answer() == 42 and count(builds) == before + 1


@pytest.mark.parametrize("where", ["library", "record"])
def test_a_directory_with_content_is_kept_and_the_library_cached_elsewhere(
        where, cache, builds, capsys):
    # A directory that is not empty at an entry's path may be someone's: it stays as it
    # is, and the library lives in the process's temporary cache (one warning).
    load_shared(SOURCE, STEM)
    library, record = entry(cache)
    path = library if where == "library" else record
    path.unlink()
    path.mkdir()
    (path / "notes.txt").write_text("mine\n")
    capsys.readouterr()
    assert load_shared(SOURCE, STEM).wb_answer() == 42
    assert (path / "notes.txt").read_text() == "mine\n" and len(list(path.iterdir())) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"warning: compile cache entry {library} ")
    assert "is a directory that is not empty" in err[0] and leftovers(cache) == []
    stored = codegen.compile_shared(SOURCE, STEM)  # the path of the library now
    assert stored.parent == codegen._temporary_cache() and sound(stored)


def test_a_library_replaced_between_the_check_and_the_load_is_not_loaded(cache, tmp_path):
    # Another process truncates the verified library in place just before it is loaded
    # (dlopen of a truncated ELF may crash): what is loaded is the bytes that were checked.
    # In a subprocess: before the fix this could kill the process.
    script = textwrap.dedent(f"""\
        import ctypes, os, sys
        from pathlib import Path
        from workbench.codegen import compiler
        source = {SOURCE!r}
        compiler.load_shared(source, {STEM!r})  # built and cached
        (library,) = Path(os.environ["WORKBENCH_CACHE"]).glob("{STEM}-*.so")
        real = ctypes.CDLL
        def racing(path, *args, **kwargs):
            with open(library, "r+b") as handle:  # in place: the same inode
                handle.truncate(library.stat().st_size // 2)
            return real(path, *args, **kwargs)
        ctypes.CDLL = racing
        runs = []
        real_run = compiler._run if hasattr(compiler, "_run") else None
        print(compiler.load_shared(source, {STEM!r}).wb_answer())
        """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env={**os.environ, "WORKBENCH_CACHE": str(cache)}, timeout=600)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert done.stdout.strip() == "42"


def test_the_cache_removed_while_the_compiler_runs(cache, tmp_path, monkeypatch, capsys):
    # `rm -rf ~/.cache/suspension-workbench` while a command compiles: the build goes on
    # in the temporary cache (one warning) and the cache is made again for the library.
    wrapper = tmp_path / "removingcc"
    wrapper.write_text(textwrap.dedent(f"""\
        #!/bin/sh
        case " $* " in *" -shared "*) rm -rf "{cache}";; esac
        exec {find_compiler()} "$@"
        """))
    wrapper.chmod(0o755)
    monkeypatch.setenv("CC", str(wrapper))
    assert load_shared(SOURCE, STEM).wb_answer() == 42
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"warning: compile cache {cache} is not usable")
    library, _ = entry(cache)
    assert sound(library) and leftovers(cache) == []


def test_the_cache_made_unwritable_before_the_library_is_stored(cache, monkeypatch, capsys):
    # A cache that turns read-only during the command (chmod does not stop root: renames
    # into it are refused instead): the library goes to the temporary cache, one warning.
    load_shared("int wb_other(void) { return 1; }\n", "other")  # the cache works
    real = os.replace

    def refuse(source, target, *args, **kwargs):
        if Path(target).parent == cache:
            raise PermissionError(13, "Permission denied")
        return real(source, target, *args, **kwargs)

    monkeypatch.setattr(os, "replace", refuse)
    assert load_shared(SOURCE, STEM).wb_answer() == 42
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be written" in err[0] and "Permission denied" in err[0]
    assert not list(cache.glob(f"{STEM}-*")) and leftovers(cache) == []


@pytest.mark.parametrize("kind", ["FIFO", "symbolic link loop"])
def test_cache_variable_at_a_fifo_or_link_loop_falls_back(kind, tmp_path, monkeypatch,
                                                           capsys):
    path = tmp_path / "cache"
    if kind == "FIFO":
        os.mkfifo(path)
    else:
        path.symlink_to(tmp_path / "other")
        (tmp_path / "other").symlink_to(path)
    monkeypatch.setenv("WORKBENCH_CACHE", str(path))
    assert load_shared(SOURCE, STEM).wb_answer() == 42
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"warning: compile cache {path} is not usable")
    assert os.path.lexists(path) and not path.is_dir()


def test_no_usable_directory_at_all_is_one_clear_error(tmp_path, monkeypatch):
    # The cache is a file and no temporary directory can be made: a CompilerError (one
    # line on the command line) naming both, not a traceback from tempfile.
    import tempfile

    from workbench.core import cache as core_cache
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "file"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "missing"))
    monkeypatch.setattr(codegen, "_fallback_cache", None)
    monkeypatch.setattr(core_cache, "_fallback_root", None, raising=False)  # a new process
    with pytest.raises(CompilerError) as info:
        load_shared(SOURCE, STEM)
    first = str(info.value).splitlines()[0]
    assert first.startswith("no directory for the compile cache: ")
    assert "($WORKBENCH_CACHE)" in first and "($TMPDIR: " in first


def test_an_unwritable_tmpdir_does_not_matter(cache, tmp_path, monkeypatch):
    # $TMPDIR is a file: tempfile tries its other places, the compiler gets the build
    # directory as its TMPDIR.
    (tmp_path / "tmpfile").write_text("")
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmpfile"))
    monkeypatch.setattr(__import__("tempfile"), "tempdir", None)
    assert load_shared(SOURCE, STEM).wb_answer() == 42
    library, _ = entry(cache)
    assert sound(library) and leftovers(cache) == []


def test_libraries_loaded_one_after_another_are_each_their_own(cache):
    # Loaded from memory, each through a descriptor of its own: a later library of the
    # same stem is never the earlier one handed out again.
    answers = [load_shared(f"int wb_answer(void) {{ return {n}; }}\n", STEM).wb_answer()
               for n in (1, 2, 3)]
    assert answers == [1, 2, 3]
    record = json.loads(sorted(cache.glob(f"{STEM}-*.json"))[0].read_text())
    assert record["format"] == 1 and set(record) == {"format", "key", "library", "size",
                                                     "sha256"}


def test_a_compiler_error_is_still_one_clear_error(cache, monkeypatch):
    with pytest.raises(CompilerError) as info:
        load_shared("int f(void) { return undeclared_name; }\n", "broken")
    assert "undeclared_name" in str(info.value).splitlines()[0]
    assert not list(cache.glob("broken*")) and leftovers(cache) == []
