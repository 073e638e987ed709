"""Writing an output directory whole: built aside, swapped in, never half-written.

Both ``workbench reproduce`` (a report) and ``workbench codegen`` (a C package) build
their output in a temporary sibling directory and call :func:`replace_directory`, which

* refuses to replace an existing directory holding anything it did not write itself
  (``--out .`` must not wipe a project), and
* swaps the new directory in with two renames, putting the old one back if the second
  fails, so that ``out`` is always either the old complete output or the new one.
"""

from __future__ import annotations

import fnmatch
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["new_sibling", "replace_directory"]


def _check_replaceable(out: Path, owned: tuple[str, ...]) -> None:
    if out.exists() and not out.is_dir():
        raise ValueError(f"out must be a directory (got the file {out})")
    if out.exists():
        foreign = sorted(p.name for p in out.iterdir()
                         if not any(fnmatch.fnmatch(p.name, pattern) for pattern in owned))
        if foreign:
            raise ValueError(f"out: {out} holds files this command did not write "
                             f"({', '.join(foreign[:3])}{' …' if len(foreign) > 3 else ''}); "
                             "choose a new or empty directory")


def new_sibling(out: Path, owned: tuple[str, ...] = ()) -> Path:
    """A new, empty temporary directory next to ``out`` (same file system: renames work),
    with the permissions of a normal directory (mkdtemp's 0700 would make it private).

    Checks first that ``out`` could be replaced (:func:`replace_directory`), so that a long
    job fails before it starts rather than at the end.
    """
    out = Path(out).resolve()
    _check_replaceable(out, owned)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)
    return tmp


def replace_directory(tmp: Path, out: Path, owned: tuple[str, ...]) -> None:
    """Move the complete ``tmp`` to ``out``, replacing a previous output there.

    ``owned`` are the glob patterns of the names this kind of output writes; an existing
    ``out`` with any other entry is refused (``ValueError``) and left untouched.
    """
    out = Path(out).resolve()
    _check_replaceable(out, owned)  # again: something may have appeared meanwhile
    if out.exists():
        backup = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(backup)
        try:
            tmp.rename(out)
        except BaseException:
            backup.rename(out)  # the old output back in place
            raise
        shutil.rmtree(backup, ignore_errors=True)
    else:
        tmp.rename(out)
