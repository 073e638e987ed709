"""The workbench's on-disk cache: derived artefacts keyed by content, verified on load.

What the symbolic model yields once per structure — a compiled library, generated
numeric code, filter coefficients — is kept under one root, ``$WORKBENCH_CACHE`` or
``$XDG_CACHE_HOME/suspension-workbench`` (default ``~/.cache/suspension-workbench``), so
that the next command of the same structure costs a file read instead of a derivation.
Each kind of artefact has a :class:`Store`, a subdirectory of the root. An entry is two
files: the artefact ``NAME`` and its record ``NAME.record`` (JSON: the name, the size and
the SHA-256 of the artefact's bytes), the record written after the artefact. The name
carries the key, a hash of everything the artefact is derived from (the caller computes
it), so a changed source is a new name, never a stale hit.

The cache heals itself: an entry is used only if both files are regular files (``lstat``:
a directory, FIFO, symlink or device at either path is not read, and never blocks), the
artefact is no larger than the store allows, its bytes match the record, and both are
this user's own (owned by the user, not writable by every user). The record guards
against corruption, not against someone who can write the cache — he could write a
matching record as well, and an entry is executed (generated code) or loaded (a compiled
library) — so a file another user owns or can write is never trusted. Anything
else is removed and treated as missing; the caller derives the artefact again and
:meth:`Store.save` writes it (to a temporary file in the store, renamed into place with
the signals of :mod:`workbench.core.interruption` held back, so an interrupt leaves
either the old entry or the new one, and never a temporary file). The bytes returned by
:meth:`Store.load` are those that were verified: an entry replaced while a command runs
cannot change what it already read.

An unusable root (not a directory, cannot be created or written: a read-only home, a file
in its place; owned by another user or writable by every user: a shared ``/tmp`` folder)
falls back to a temporary directory for the process, removed at exit, with
one ``warning:`` line on stderr per unusable path.

Examples
--------
>>> import os, tempfile
>>> os.environ["WORKBENCH_CACHE"] = tempfile.mkdtemp()
>>> store = Store("example")
>>> store.load("answer-1") is None
True
>>> _ = store.save("answer-1", b"42")
>>> store.load("answer-1")
b'42'
"""

from __future__ import annotations

import atexit
import hashlib
import json
import os
import shutil
import stat
import sys
import tempfile
from pathlib import Path

__all__ = ["TMP_PREFIX", "Store", "cache_root", "digest", "read_regular"]

#: Prefix of the temporary entries made while writing (never read as artefacts).
TMP_PREFIX = ".tmp-"
#: Format version of the records.
_RECORD_FORMAT = 1
#: Largest record read [B] (a record is ~200 B; anything larger is not ours).
_MAX_RECORD_BYTES = 4096

_fallback_root: Path | None = None  # the process's temporary root, created once
_warned: set[str] = set()  # unusable roots already reported on stderr


def digest(data: bytes) -> str:
    """SHA-256 of ``data``, hex."""
    return hashlib.sha256(data).hexdigest()


def configured_root() -> Path:
    """The root the environment asks for (it may not be usable: :func:`cache_root`)."""
    return Path(os.environ.get("WORKBENCH_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"),
        "suspension-workbench"))


def unusable_reason(path: Path) -> str | None:
    """Why ``path`` cannot hold a cache directory (``None``: it can). Creates it if
    missing, then creates (and removes) a file in it: permissions alone do not tell (root,
    a read-only mount)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # exists and is not a directory (nor a link to one)
        return "not a directory"
    except OSError as exc:
        return f"cannot create it: {exc.strerror or exc}"
    try:
        foreign = _foreign(path.stat())
    except OSError as exc:
        return f"cannot be examined: {exc.strerror or exc}"
    if foreign:  # another user could plant entries in it (module docstring)
        return foreign
    try:
        handle, probe = tempfile.mkstemp(prefix=TMP_PREFIX, suffix=".probe", dir=path)
    except OSError as exc:
        return f"cannot write in it: {exc.strerror or exc}"
    try:
        os.close(handle)
    finally:
        os.unlink(probe)
    return None


def _temporary_root() -> Path:
    """The process's temporary root: created once, removed at interpreter exit;
    ``ValueError`` naming ``$WORKBENCH_CACHE`` and ``$TMPDIR`` if none can be made."""
    global _fallback_root
    if _fallback_root is None or not _fallback_root.is_dir():
        try:
            _fallback_root = Path(tempfile.mkdtemp(prefix="workbench-cache-"))
        except OSError as exc:
            raise ValueError(f"no directory for the cache: {configured_root()} "
                             "($WORKBENCH_CACHE) is not usable and no temporary directory "
                             f"can be made ($TMPDIR: {exc.strerror or exc})") from None
        atexit.register(shutil.rmtree, str(_fallback_root), ignore_errors=True)
    return _fallback_root


def cache_root() -> Path:
    """The usable cache root: the configured one, else the process's temporary one.

    An unusable configured root is reported once per path on stderr:
    ``warning: compile cache <path> is not usable (<reason>); using a temporary one``.
    """
    path = configured_root()
    reason = unusable_reason(path)
    if reason is None:
        return path
    if str(path) not in _warned:
        _warned.add(str(path))
        print(f"warning: compile cache {path} is not usable ({reason}); using a temporary one",
              file=sys.stderr)
    return _temporary_root()


def _remove(path: Path) -> None:
    """Remove whatever is at ``path`` (a file, link, FIFO or directory of ours)."""
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError:
        return
    try:
        if stat.S_ISDIR(info.st_mode):
            shutil.rmtree(path, ignore_errors=True)
        else:
            os.unlink(path)
    except OSError:
        pass  # a cache that cannot be mended is only slower: the caller derives again


_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISLNK, "a symbolic link"),
          (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))


def _foreign(info: os.stat_result) -> str | None:
    """Why a cache file or directory is not this user's alone (None: it is). An entry's
    record guards against corruption, not against someone who can write the cache: he can
    write the record too, and an entry is executed (generated code) or loaded (a compiled
    library). So only what this user owns and no other user can write is trusted (group
    write is allowed: a user-private group is the usual umask 002)."""
    if hasattr(os, "geteuid") and info.st_uid != os.geteuid():
        return f"owned by another user (uid {info.st_uid})"
    if info.st_mode & stat.S_IWOTH:
        return "writable by every user"
    return None


def read_regular(path: Path, limit: int) -> tuple[bytes | None, str | None]:
    """``(bytes, None)`` of a regular file of at most ``limit`` bytes, else ``(None, why
    not)``: read without following a link and without blocking (a FIFO is never opened
    for a read that waits), checked again on the open descriptor."""
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        return None, "absent"
    except OSError as exc:
        return None, f"cannot be examined ({exc.strerror or exc})"
    if not stat.S_ISREG(info.st_mode):
        return None, next((kind for test, kind in _KINDS if test(info.st_mode)),
                          "not a regular file")
    foreign = _foreign(info)
    if foreign:
        return None, foreign
    if info.st_size > limit:
        return None, f"larger than {limit} bytes"
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        handle = os.open(path, flags)
    except OSError as exc:
        return None, f"cannot be read ({exc.strerror or exc})"
    try:
        if not stat.S_ISREG(os.fstat(handle).st_mode):
            return None, "replaced by something else than a file"
        chunks, total = [], 0
        while chunk := os.read(handle, 1 << 20):
            total += len(chunk)
            if total > limit:
                return None, f"larger than {limit} bytes"
            chunks.append(chunk)
        return b"".join(chunks), None
    except OSError as exc:
        return None, f"cannot be read ({exc.strerror or exc})"
    finally:
        os.close(handle)


class Store:
    """One kind of artefact in the cache: the subdirectory ``kind`` of :func:`cache_root`.

    Parameters
    ----------
    kind : str
        Subdirectory name (``"forms"``, ``"filters"``, …).
    max_bytes : int
        Largest artefact accepted on load [B]; a larger file there is not ours.
    """

    def __init__(self, kind: str, max_bytes: int = 64 << 20) -> None:
        if not kind or "/" in kind or kind.startswith("."):
            raise ValueError(f"cache store kind must be a plain name (got {kind!r})")
        self.kind = kind
        self.max_bytes = max_bytes

    def directory(self) -> Path:
        """The store's directory (created; under the temporary root if the configured
        root or this subdirectory cannot be used)."""
        root = cache_root()
        path = root / self.kind
        if unusable_reason(path) is None:
            return path
        _remove(path)  # e.g. a file or a dangling link where the directory belongs
        if unusable_reason(path) is None:
            return path
        fallback = _temporary_root() / self.kind
        fallback.mkdir(parents=True, exist_ok=True)
        return fallback

    def load(self, name: str) -> bytes | None:
        """The artefact ``name`` if its entry is sound (see the module docstring), else
        ``None`` — and an unsound entry is removed."""
        _check_name(name)
        from workbench.core.source_digest import sources_changed
        if sources_changed():  # the keys may not name the code running: no disk
            return None
        try:
            directory = self.directory()
        except (OSError, ValueError):  # no directory at all: nothing cached, only slower
            return None
        path, record_path = directory / name, directory / f"{name}.record"
        data, _ = read_regular(path, self.max_bytes)
        record_bytes, _ = read_regular(record_path, _MAX_RECORD_BYTES)
        if data is not None and record_bytes is not None:
            try:
                record = json.loads(record_bytes)
            except ValueError:
                record = None
            if (isinstance(record, dict) and record.get("format") == _RECORD_FORMAT
                    and record.get("name") == name and record.get("size") == len(data)
                    and record.get("sha256") == digest(data)):
                return data
        if data is not None or record_bytes is not None or _exists(path) or _exists(
                record_path):
            _remove(path)
            _remove(record_path)
        return None

    def save(self, name: str, data: bytes) -> Path | None:
        """Write the artefact ``name`` and its record (atomically, see the module
        docstring); returns its path (``None`` without any usable directory). A write
        that fails (a full disk, a read-only cache) leaves nothing behind and raises
        nothing: the caller has the artefact in memory, and the next command derives it
        again."""
        from workbench.core.interruption import deferred_signals
        _check_name(name)
        from workbench.core.source_digest import sources_changed
        if sources_changed():
            return None
        try:
            directory = self.directory()
        except (OSError, ValueError):  # no directory at all: the artefact stays in memory
            return None
        path, record_path = directory / name, directory / f"{name}.record"
        record = json.dumps({"format": _RECORD_FORMAT, "name": name, "size": len(data),
                             "sha256": digest(data)}).encode()
        written = []
        try:
            for content in (data, record):
                handle, tmp = tempfile.mkstemp(prefix=TMP_PREFIX, dir=directory)
                written.append(tmp)
                with os.fdopen(handle, "wb") as stream:
                    stream.write(content)
            with deferred_signals():
                for tmp, target in zip(written, (path, record_path), strict=True):
                    if os.path.isdir(target) and not os.path.islink(target):
                        _remove(target)  # os.replace cannot replace a directory
                    os.replace(tmp, target)
                written.clear()
        except OSError:
            pass  # a full disk, a read-only cache: the artefact stays in memory only
        finally:
            for tmp in written:
                _remove(Path(tmp))
        return path


def _exists(path: Path) -> bool:
    try:
        os.lstat(path)
    except OSError:
        return False
    return True


def _check_name(name: str) -> None:
    if not name or "/" in name or name.startswith(".") or name.endswith(".record"):
        raise ValueError(f"cache entry name must be a plain file name (got {name!r})")
