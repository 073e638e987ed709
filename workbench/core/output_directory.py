"""Writing an output directory: built aside, moved in whole, never destroying a user's file.

``workbench reproduce`` (a report) and ``workbench codegen`` (a C package) build their
output in a temporary sibling directory (:func:`new_sibling`) and then call
:func:`replace_directory`, which moves it into the target directory ``out``:

* Every output directory carries a manifest, :data:`MANIFEST`, listing each file the
  command wrote with its size and SHA-256. A file is the command's own only if the
  previous manifest lists it **and** it is unchanged since; nothing is decided by names.
* On a rerun exactly the own files are replaced (or removed when the new output no longer
  has them). Any other file in ``out`` is kept where it is. If the new output would
  overwrite a file that is not the command's own (a user's file of the same name, one the
  user edited, a symlink), the command refuses, naming the file, and changes nothing.
* The move is a transaction of renames on one file system, with SIGINT and SIGTERM held
  back: the previous own files are set aside, the new ones moved in, the manifest written
  last; if any rename fails, everything is moved back. ``out`` holds the old complete
  output or the new complete output, never a mixture. Every new file is synced to the
  disk first, so that a write error the file system reports late (a full disk or a quota
  on a network file system, an I/O error) stops the command before anything is moved.
* A failing disk is one line: :func:`building` is the whole life of an output (the
  sibling, the writer's work, the move) and turns every ``OSError`` of it — a full disk,
  a quota, a read-only file system — into ``ValueError`` naming the option (``out: cannot
  write DIR (No space left on device)``), with ``out`` unchanged and the sibling removed.
  A command whose writer does not run inside :func:`building` can hold its ``OSError``
  to the same line with :func:`write_errors`.

Examples
--------
>>> import tempfile, pathlib
>>> out = pathlib.Path(tempfile.mkdtemp()) / "out"
>>> tmp = new_sibling(out)
>>> _ = (tmp / "index.html").write_text("report")
>>> replace_directory(tmp, out)
>>> sorted(p.name for p in out.iterdir())
['.workbench-manifest.json', 'index.html']
>>> with building(out, name="out") as tmp:
...     _ = (tmp / "index.html").write_text("report, again")
>>> (out / "index.html").read_text()
'report, again'
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import stat
import tempfile
from pathlib import Path

from workbench.core.interruption import deferred_signals
from workbench.core.output_file import failure_reason

__all__ = ["MANIFEST", "MAX_MANIFEST_BYTES", "building", "new_sibling", "read_manifest",
           "replace_directory", "write_errors"]

#: Name of the manifest file in every output directory.
MANIFEST = ".workbench-manifest.json"
#: A manifest larger than this is not one the workbench wrote (about 150 bytes a file):
#: it is not read (nothing in its directory is then the command's own).
MAX_MANIFEST_BYTES = 16 * 2**20
#: errno values of a storage that cannot take the output, whatever the file.
_STORAGE_ERRORS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS,
                             errno.EIO})


def _digest(path: Path, sync: bool = False) -> str:
    sha = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            sha.update(block)
        if sync:  # a write error the file system defers (NFS, quotas) surfaces here
            os.fsync(handle.fileno())
    return sha.hexdigest()


def _record(path: Path, sync: bool = False) -> dict:
    return {"size": path.stat().st_size, "sha256": _digest(path, sync)}


def read_manifest(out: Path) -> dict[str, dict]:
    """``{relative path: {"size", "sha256"}}`` of the files a previous run wrote to ``out``
    (empty if there is no valid manifest: then nothing in ``out`` is the command's own)."""
    path = Path(out) / MANIFEST
    try:
        info = os.lstat(path)
        if not stat.S_ISREG(info.st_mode) or info.st_size > MAX_MANIFEST_BYTES:
            return {}
        with open(path, "rb") as handle:  # at most the cap, even if it grew meanwhile
            data = handle.read(MAX_MANIFEST_BYTES + 1)
        if len(data) > MAX_MANIFEST_BYTES:
            return {}
        # Not UTF-8, deep nesting (RecursionError) or a number Python will not convert
        # (ValueError): not a manifest of ours either.
        document = json.loads(data.decode())
        files = document["files"]
        if not isinstance(files, dict):
            return {}
        return {str(k): v for k, v in files.items()
                if isinstance(v, dict) and {"size", "sha256"} <= v.keys()
                and _inside(Path(out), str(k))}
    except (OSError, ValueError, KeyError, TypeError, RecursionError):
        return {}


def _inside(out: Path, relative: str) -> bool:
    """Whether a manifest entry names a file inside ``out``: a plain relative path, no
    ``..``, no symlinked directory on the way (a manifest from elsewhere must not reach
    out of the directory it sits in)."""
    parts = Path(relative).parts
    if not parts or Path(relative).is_absolute() or any(p in ("..", ".", "") for p in parts) \
            or relative != str(Path(*parts)) or parts[-1] == MANIFEST:
        return False
    directory = out
    for part in parts[:-1]:
        directory = directory / part
        if directory.is_symlink():
            return False
    return True


def _own_unchanged(out: Path, relative: str, record: dict) -> bool:
    """Whether ``out/relative`` is a regular file exactly as the manifest recorded it."""
    path = out / relative
    try:
        info = os.lstat(path)
    except OSError:
        return False
    return (stat.S_ISREG(info.st_mode) and info.st_size == record["size"]
            and _digest(path) == record["sha256"])


def _check_target(out: Path, name: str = "out") -> None:
    if os.path.lexists(out) and not out.is_dir():
        raise ValueError(f"{name} must be a directory (got the file {out})")


def _conflicts(out: Path, names, manifest: dict) -> list[str]:
    """Names the new output would overwrite that are not the command's own."""
    return sorted(name for name in names
                  if os.path.lexists(out / name)
                  and not (name in manifest and _own_unchanged(out, name, manifest[name])))


def _refuse(out: Path, conflicts: list[str], name: str = "out") -> None:
    shown = ", ".join(conflicts[:3]) + (" …" if len(conflicts) > 3 else "")
    raise ValueError(f"{name}: {out} holds {shown}, which this command did not write (or "
                     "which changed since it did); move it away or choose another directory")


def _cannot_write(name: str, out: Path, exc: OSError) -> ValueError:
    return ValueError(f"{name}: cannot write {out} ({failure_reason(exc)})")


def new_sibling(out: Path, expected: tuple[str, ...] = (), name: str = "out") -> Path:
    """A new, empty temporary directory next to ``out`` (same file system: renames work),
    with the permissions of a normal directory (mkdtemp's 0700 would make it private).

    ``expected`` are names the output will certainly contain: they are checked against
    ``out`` now (see :func:`replace_directory`), so that a long job fails before it starts
    rather than at the end. ``name`` is the option that named ``out``, for the errors.
    """
    out = Path(out).resolve()
    try:
        _check_target(out, name)
        if out.is_dir():
            _check_manifest_entry(out, name)
            conflicts = _conflicts(out, expected, read_manifest(out))
            if conflicts:
                _refuse(out, conflicts, name)
        out.parent.mkdir(parents=True, exist_ok=True)
        # Inside an existing ``out`` (its own file system, even if it is a mount point),
        # else beside it: either way the final moves are renames on one file system.
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out if out.is_dir()
                                    else out.parent))
        try:
            umask = os.umask(0)
            os.umask(umask)
            tmp.chmod(0o777 & ~umask)
        except BaseException:  # an interrupt right after mkdtemp: leave nothing
            tmp.rmdir()
            raise
    except OSError as exc:
        raise _cannot_write(name, out, exc) from None
    return tmp


def _check_manifest_entry(out: Path, name: str = "out") -> None:
    """The manifest's name in ``out`` must be free or a regular file (a user's directory
    or symlink of that name is not ours to replace)."""
    path = out / MANIFEST
    if os.path.lexists(path) and not stat.S_ISREG(os.lstat(path).st_mode):
        _refuse(out, [MANIFEST], name)


def replace_directory(tmp: Path, out: Path, name: str = "out") -> None:
    """Move the complete output ``tmp`` into ``out`` (see the module docstring).

    ``tmp`` is consumed (moved or removed). Raises ``ValueError`` naming the option
    ``name`` and the first files that are not the command's own and would be overwritten,
    or why ``out`` cannot be written; ``out`` is then unchanged.
    """
    tmp, out = Path(tmp), Path(out).resolve()
    try:
        _replace(tmp, out, name)
    except OSError as exc:
        raise _cannot_write(name, out, exc) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def building(out: Path, expected: tuple[str, ...] = (), name: str = "out"):
    """Within: build an output directory in the sibling this yields; on a normal exit it
    replaces ``out`` (:func:`replace_directory`).

    Parameters
    ----------
    out : Path
        The output directory.
    expected : tuple of str
        Names the output will certainly contain, checked at once (:func:`new_sibling`).
    name : str
        The option that named ``out``, for the errors.

    Raises
    ------
    ValueError
        ``name: cannot write OUT (reason)`` for any ``OSError`` of the build or the move
        (a full disk, a quota, a read-only file system, an I/O error), and the refusals of
        :func:`replace_directory`. On any failure or interrupt the sibling is removed and
        ``out`` is left as it was.
    """
    out = Path(out).resolve()
    tmp = new_sibling(out, expected, name)
    try:
        yield tmp
        replace_directory(tmp, out, name)
    except OSError as exc:  # from the writer's work in tmp
        raise _cannot_write(name, out, exc) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def write_errors(out: Path, name: str = "out"):
    """Within: an ``OSError`` of writing the output ``out`` becomes ``ValueError``
    (``name: cannot write OUT (reason)``), as in :func:`building`, for a writer that
    builds its output itself (a report whose studies run between its writes).

    Only errors of the output are converted: one naming a path in ``out`` or in its
    siblings of :func:`new_sibling`, or a storage failure (a full disk, a quota, a file
    too large, a read-only file system, an I/O error) naming no file (``write`` on an
    open file); any other ``OSError`` is the work's own and passes unchanged.
    """
    out = Path(out).resolve()
    try:
        yield
    except OSError as exc:
        named = [f for f in (exc.filename, exc.filename2) if f]
        ours = any(_names_the_output(f, out) for f in named)
        # write() on an open file names no file: a storage failure then is the output's.
        if ours or (exc.errno in _STORAGE_ERRORS and not named):
            raise _cannot_write(name, out, exc) from None
        raise


def _names_the_output(filename, out: Path) -> bool:
    """Whether ``filename`` is ``out``, in it, or in one of its temporary siblings."""
    path = Path(os.path.abspath(os.fsdecode(filename)))
    if path == out or out in path.parents:
        return True
    sibling = next((p for p in (path, *path.parents) if p.parent == out.parent), None)
    return sibling is not None and sibling.name.startswith(f".{out.name}.")


def _replace(tmp: Path, out: Path, name: str = "out") -> None:
    _check_target(out, name)
    names = sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*")
                   if p.is_file() and not p.is_symlink() and p.name != MANIFEST)
    document = {"tool": "suspension-workbench",
                "files": {n: _record(tmp / n, sync=True) for n in names}}
    manifest = json.dumps(document, indent=1, sort_keys=True) + "\n"
    with open(tmp / MANIFEST, "w", encoding="utf-8") as handle:
        handle.write(manifest)
        handle.flush()
        os.fsync(handle.fileno())
    if not os.path.lexists(out):
        try:
            with deferred_signals():
                tmp.rename(out)
            return
        except OSError:
            if not out.is_dir():  # not a concurrent run that created it first
                raise
    _check_manifest_entry(out, name)
    old = read_manifest(out)
    conflicts = _conflicts(out, names, old)
    if conflicts:
        _refuse(out, conflicts, name)
    # Own files of the previous run: replaced, or removed when no longer written. A file
    # the user changed since is no longer ours: it stays (and does not collide, see above).
    stale = [n for n, record in old.items()
             if n not in document["files"] and _own_unchanged(out, n, record)]
    replaced = [n for n in names if os.path.lexists(out / n)]
    moving = [*names, MANIFEST]
    backup = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out))
    set_aside: list[tuple[Path, Path]] = []
    moved_in: list[tuple[Path, Path]] = []
    with deferred_signals():
        try:
            for i, entry in enumerate([*replaced, *stale,
                                       *([MANIFEST] if os.path.lexists(out / MANIFEST)
                                         else [])]):
                source, aside = out / entry, backup / str(i)
                os.replace(source, aside)
                set_aside.append((aside, source))
            for entry in moving:
                source, target = tmp / entry, out / entry
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(source, target)
                moved_in.append((target, source))
        except BaseException:
            for target, source in reversed(moved_in):
                os.replace(target, source)
            for aside, source in reversed(set_aside):
                os.replace(aside, source)
            backup.rmdir()  # empty again: everything is back in place
            raise
        shutil.rmtree(backup, ignore_errors=True)
