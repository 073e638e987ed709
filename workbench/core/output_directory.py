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
  output or the new complete output, never a mixture.

Examples
--------
>>> import tempfile, pathlib
>>> out = pathlib.Path(tempfile.mkdtemp()) / "out"
>>> tmp = new_sibling(out)
>>> _ = (tmp / "index.html").write_text("report")
>>> replace_directory(tmp, out)
>>> sorted(p.name for p in out.iterdir())
['.workbench-manifest.json', 'index.html']
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import tempfile
from pathlib import Path

from workbench.core.interruption import deferred_signals

__all__ = ["MANIFEST", "new_sibling", "read_manifest", "replace_directory"]

#: Name of the manifest file in every output directory.
MANIFEST = ".workbench-manifest.json"


def _digest(path: Path) -> str:
    sha = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            sha.update(block)
    return sha.hexdigest()


def _record(path: Path) -> dict:
    return {"size": path.stat().st_size, "sha256": _digest(path)}


def read_manifest(out: Path) -> dict[str, dict]:
    """``{relative path: {"size", "sha256"}}`` of the files a previous run wrote to ``out``
    (empty if there is no valid manifest: then nothing in ``out`` is the command's own)."""
    path = Path(out) / MANIFEST
    try:
        info = os.lstat(path)
        if not stat.S_ISREG(info.st_mode):
            return {}
        document = json.loads(path.read_text())
        files = document["files"]
        if not isinstance(files, dict):
            return {}
        return {str(k): v for k, v in files.items()
                if isinstance(v, dict) and {"size", "sha256"} <= v.keys()
                and _inside(Path(out), str(k))}
    except (OSError, ValueError, KeyError, TypeError):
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


def _check_target(out: Path) -> None:
    if os.path.lexists(out) and not out.is_dir():
        raise ValueError(f"out must be a directory (got the file {out})")


def _conflicts(out: Path, names, manifest: dict) -> list[str]:
    """Names the new output would overwrite that are not the command's own."""
    return sorted(name for name in names
                  if os.path.lexists(out / name)
                  and not (name in manifest and _own_unchanged(out, name, manifest[name])))


def _refuse(out: Path, conflicts: list[str]) -> None:
    shown = ", ".join(conflicts[:3]) + (" …" if len(conflicts) > 3 else "")
    raise ValueError(f"out: {out} holds {shown}, which this command did not write (or which "
                     "changed since it did); move it away or choose another directory")


def new_sibling(out: Path, expected: tuple[str, ...] = ()) -> Path:
    """A new, empty temporary directory next to ``out`` (same file system: renames work),
    with the permissions of a normal directory (mkdtemp's 0700 would make it private).

    ``expected`` are names the output will certainly contain: they are checked against
    ``out`` now (see :func:`replace_directory`), so that a long job fails before it starts
    rather than at the end.
    """
    out = Path(out).resolve()
    try:
        _check_target(out)
        if out.is_dir():
            _check_manifest_entry(out)
            conflicts = _conflicts(out, expected, read_manifest(out))
            if conflicts:
                _refuse(out, conflicts)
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
        raise ValueError(f"out: cannot write {out} ({exc.strerror or exc})") from None
    return tmp


def _check_manifest_entry(out: Path) -> None:
    """The manifest's name in ``out`` must be free or a regular file (a user's directory
    or symlink of that name is not ours to replace)."""
    path = out / MANIFEST
    if os.path.lexists(path) and not stat.S_ISREG(os.lstat(path).st_mode):
        _refuse(out, [MANIFEST])


def replace_directory(tmp: Path, out: Path) -> None:
    """Move the complete output ``tmp`` into ``out`` (see the module docstring).

    ``tmp`` is consumed (moved or removed). Raises ``ValueError`` naming the first files
    that are not the command's own and would be overwritten; ``out`` is then unchanged.
    """
    tmp, out = Path(tmp), Path(out).resolve()
    try:
        _replace(tmp, out)
    except OSError as exc:
        raise ValueError(f"out: cannot write {out} ({exc.strerror or exc})") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _replace(tmp: Path, out: Path) -> None:
    _check_target(out)
    names = sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*")
                   if p.is_file() and not p.is_symlink() and p.name != MANIFEST)
    document = {"tool": "suspension-workbench",
                "files": {name: _record(tmp / name) for name in names}}
    (tmp / MANIFEST).write_text(json.dumps(document, indent=1, sort_keys=True) + "\n")
    if not os.path.lexists(out):
        try:
            with deferred_signals():
                tmp.rename(out)
            return
        except OSError:
            if not out.is_dir():  # not a concurrent run that created it first
                raise
    _check_manifest_entry(out)
    old = read_manifest(out)
    conflicts = _conflicts(out, names, old)
    if conflicts:
        _refuse(out, conflicts)
    # Own files of the previous run: replaced, or removed when no longer written. A file
    # the user changed since is no longer ours: it stays (and does not collide, see above).
    stale = [name for name, record in old.items()
             if name not in document["files"] and _own_unchanged(out, name, record)]
    replaced = [name for name in names if os.path.lexists(out / name)]
    moving = [*names, MANIFEST]
    backup = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out))
    set_aside: list[tuple[Path, Path]] = []
    moved_in: list[tuple[Path, Path]] = []
    with deferred_signals():
        try:
            for i, name in enumerate([*replaced, *stale,
                                      *([MANIFEST] if os.path.lexists(out / MANIFEST)
                                        else [])]):
                source, aside = out / name, backup / str(i)
                os.replace(source, aside)
                set_aside.append((aside, source))
            for name in moving:
                source, target = tmp / name, out / name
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
