"""Writing one output file: complete or absent, and only ever over a regular file.

:func:`write_file` writes to a temporary file made by ``mkstemp`` in the target's own
directory (same file system, a name nobody else uses) and moves it over the target with
one atomic ``os.replace``. The target, if it exists, must be a regular file: a symlink, a
FIFO, a device or a directory is refused, since replacing it would destroy something the
user owns (``/dev/full`` would become a regular file, a symlink would lose its target). On
any failure or interrupt the temporary file is removed and the target is left as it was.

Examples
--------
>>> import tempfile, pathlib
>>> path = pathlib.Path(tempfile.mkdtemp()) / "x.txt"
>>> write_file(path, lambda handle: handle.write("hello")).read_text()
'hello'
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

from workbench.core.interruption import deferred_signals

__all__ = ["check_writable_target", "discard", "failure_reason", "temporary_file",
           "write_file"]

_KINDS = ((stat.S_ISLNK, "symbolic link"), (stat.S_ISDIR, "directory"),
          (stat.S_ISFIFO, "FIFO"), (stat.S_ISCHR, "character device"),
          (stat.S_ISBLK, "block device"), (stat.S_ISSOCK, "socket"))


def failure_reason(exc: OSError) -> str:
    """The reason of a failed write, for one line: ``strerror`` (``No space left on
    device``), the first file's reason of a ``shutil.Error`` (a copy's list of them), or
    the message; never more than one line.

    >>> failure_reason(OSError(28, "No space left on device"))
    'No space left on device'
    """
    if isinstance(exc, shutil.Error) and exc.args and isinstance(exc.args[0], list) \
            and exc.args[0] and len(exc.args[0][0]) == 3:
        text = str(exc.args[0][0][2])
    else:
        text = exc.strerror or str(exc) or type(exc).__name__
    return " ".join(text.split())


def check_writable_target(path: Path, name: str = "out") -> os.stat_result | None:
    """``lstat`` of ``path`` if it is a regular file, ``None`` if absent; otherwise
    ``ValueError`` naming the parameter ``name`` and what is there."""
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise ValueError(f"{name}: cannot write {path} ({failure_reason(exc)})") from None
    if not stat.S_ISREG(info.st_mode):
        kind = next((k for test, k in _KINDS if test(info.st_mode)), "special file")
        raise ValueError(f"{name}: {path} is a {kind}, not a regular file; refusing to "
                         "replace it (choose another path)")
    return info


def write_file(path: str | Path, write: Callable[[IO], object], *, binary: bool = False,
               name: str = "out") -> Path:
    """Write ``path`` whole with ``write(handle)``; return the path.

    Parameters
    ----------
    path : str or pathlib.Path
        Target file; replaced only if it is a regular file.
    write : callable
        Called with the open temporary file (text, ``newline=""``, or binary).
    binary : bool
        Open the temporary file in binary mode.
    name : str
        The parameter that named the path, for error messages.

    Raises
    ------
    ValueError
        If the target is not a regular file or cannot be written (one line).
    """
    path = Path(path)
    tmp = temporary_file(path, write, binary=binary, name=name)
    try:
        with deferred_signals():
            check_writable_target(path, name)  # again: something may have appeared
            os.replace(tmp, path)
    except OSError as exc:
        discard(tmp)
        raise ValueError(f"{name}: cannot write {path} ({failure_reason(exc)})") from None
    except BaseException:
        discard(tmp)
        raise
    return path


def temporary_file(path: str | Path, write: Callable[[IO], object], *, binary: bool = False,
                   name: str = "out") -> str:
    """The first half of :func:`write_file`: a complete, synced temporary file next to
    ``path`` (same file system) written by ``write(handle)``, with the mode the target will
    have; returns its name. The caller moves it into place (``os.replace``) or removes
    it with :func:`discard` — e.g. to put several files in place together. On any failure
    it is removed; ``ValueError`` as :func:`write_file`."""
    path = Path(path)
    existing = check_writable_target(path, name)
    directory = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise ValueError(f"{name}: cannot write {path} ({failure_reason(exc)})") from None
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else
                                                       {"newline": "", "encoding": "utf-8"})
                       ) as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        # mkstemp makes the file private (0600): give it the mode a new file would have,
        # or keep the mode of the file it replaces.
        if existing is not None:
            os.chmod(tmp, stat.S_IMODE(existing.st_mode))
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
    except OSError as exc:
        discard(tmp)
        raise ValueError(f"{name}: cannot write {path} ({failure_reason(exc)})") from None
    except BaseException:
        discard(tmp)
        raise
    return tmp


def discard(path: str | Path) -> None:
    """Remove a file if it is there (a temporary file, on a failure path)."""
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
