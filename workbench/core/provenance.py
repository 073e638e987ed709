"""What produced a result: the workbench's version and the git state of its sources, read
in one place for every output that records them (the version: the report, calibrate's
result, a sweep's file and key, ``--version``; the git state: the report and calibrate's
result).

The version is :data:`workbench.__version__` (the one definition; the package's metadata
is built from it). The git state is read only when the package's own directory is the
``workbench/`` of a git work tree (an installed copy inside some other repository — a
``.venv`` in a checkout — is not that commit), with ``GIT_OPTIONAL_LOCKS=0`` so that
reading it never writes git's index.

Examples
--------
>>> import workbench
>>> version() == workbench.__version__
True
"""

from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

__all__ = ["GitState", "commit_description", "git_state", "tree_digest", "version"]

#: The folders of the source tree whose files make the workbench's results: an untracked
#: file there (a new module, a notebook) changes what the commit alone would reproduce.
SOURCE_DIRS = ("workbench", "notebooks")


def version() -> str:
    """The workbench's version (:data:`workbench.__version__`)."""
    import workbench
    return str(workbench.__version__)


@dataclass(frozen=True)
class GitState:
    """The git state of the sources.

    Attributes
    ----------
    root : Path
        The work tree.
    commit : str
        ``HEAD``.
    changed : tuple of str
        Tracked files that differ from it (anywhere in the tree).
    untracked : tuple of str
        Untracked, not ignored files under :data:`SOURCE_DIRS`.
    files : tuple of str
        Every file under :data:`SOURCE_DIRS`, tracked or untracked (what a digest of the
        tree as it is covers).
    """

    root: Path
    commit: str
    changed: tuple[str, ...]
    untracked: tuple[str, ...]
    files: tuple[str, ...]

    def dirty_under(self, folder: str) -> bool:
        """Whether a file under ``folder/`` differs from the commit or is untracked."""
        prefix = folder.rstrip("/") + "/"
        return any(path.startswith(prefix) for path in (*self.changed, *self.untracked))


def _package_root() -> Path:
    return Path(__file__).resolve().parents[2]


def git_state(root: Path | None = None) -> GitState | None:
    """The git state of the checkout this package runs from (``root``: default this file's
    checkout), or None when it is not one (module docstring)."""
    root = Path(root).resolve() if root is not None else _package_root()
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}

    def git(*args) -> str:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True,
                              text=True, timeout=10, env=env, check=True).stdout

    def paths(text: str) -> tuple[str, ...]:
        return tuple(f for f in text.split("\0") if f)
    try:
        top = Path(git("rev-parse", "--show-toplevel").strip()).resolve()
        if top != root or not (top / "workbench" / "core" / "provenance.py").is_file():
            return None
        commit = git("rev-parse", "HEAD").strip()
        # -z: paths as they are (no quoting); a rename lists both.
        changed = paths(git("diff", "--name-only", "-z", "HEAD"))
        untracked = paths(git("ls-files", "-z", "--others", "--exclude-standard", "--",
                              *SOURCE_DIRS))
        files = paths(git("ls-files", "-z", "--cached", "--others", "--exclude-standard",
                          "--", *SOURCE_DIRS))
    except (OSError, subprocess.SubprocessError):
        return None
    return GitState(root, commit, changed, untracked, files)


def commit_description(root: Path | None = None) -> str:
    """The commit of the source tree this workbench runs from, or why there is none
    (:func:`git_state`).

    The commit alone names the sources only if nothing differs from it: a tracked file
    changed anywhere, or an untracked, not ignored file under
    :data:`SOURCE_DIRS`, is named in the text with the SHA-256
    of the source tree as it is (:func:`tree_digest`).
    """
    state = git_state(root)
    if state is None:
        return "not a git checkout"
    notes = []
    if state.changed:
        n = len(state.changed)
        notes.append(f"{n} tracked file{'s' * (n != 1)} changed")
    if state.untracked:
        n = len(state.untracked)
        notes.append(f"{n} untracked file{'s' * (n != 1)} in "
                     + ", ".join(f"{d}/" for d in SOURCE_DIRS))
    if not notes:
        return state.commit
    return (f"{state.commit} plus uncommitted changes ({'; '.join(notes)}): the commit alone "
            "does not reproduce this report; source tree SHA-256 "
            f"{tree_digest(state.root, list(state.files))}")


def tree_digest(root: Path, files: list[str]) -> str:
    """SHA-256 over ``files`` (paths relative to ``root``, sorted) as they are on disk:
    each path, a NUL, the SHA-256 of its bytes (a deleted file: ``deleted``)."""
    import hashlib
    digest = hashlib.sha256()
    for name in sorted(set(files)):
        path = root / name
        content = (hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file()
                   else "deleted")
        digest.update(f"{name}\0{content}\n".encode())
    return digest.hexdigest()
