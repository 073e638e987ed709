"""What a derived artefact is derived from, as one hash computable without sympy or casadi.

The numeric forms of a built-in plant and controller (generated code, a compiled library)
depend on the workbench's own sources — the symbolic models, the laws, the generators, the
C templates — and on the tools that turned them into code (sympy, casadi, numpy, Python).
:func:`derivation_key` hashes all of that and the caller's description of the structure:
equal keys, the same artefact; any edit of any source file or any other tool version, a
new key. Conservative on purpose: a key that misses a dependency would serve a stale
artefact (a wrong number), a key that covers too much only recompiles once.

Nothing here imports the tools: their versions are read from the names of their
installed ``*.dist-info`` directories (``importlib.metadata`` costs ~50 ms; this ~1 ms),
and a tool installed without one (a source checkout) is identified by the size and
modification time of its ``__init__.py``.

Examples
--------
>>> len(derivation_key("plant", "quarter-car"))
32
>>> derivation_key("a") == derivation_key("a") != derivation_key("b")
True
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from functools import lru_cache
from pathlib import Path

__all__ = ["TOOLS", "derivation_key", "own_source_key", "package_digest", "sources_changed",
           "tool_versions"]

#: The tools whose versions change the derived artefacts.
TOOLS = ("sympy", "casadi", "numpy")
#: Source files of the package that derived artefacts may depend on.
_SOURCE_SUFFIXES = (".py", ".c", ".h")


@lru_cache(maxsize=1)
def _source_files() -> tuple[Path, ...]:
    """The package's source files (listed once per process: a file added later is not
    code this process imported before it, and changes the digest of the next one)."""
    root = Path(__file__).resolve().parents[1]
    return tuple(sorted(p for p in root.rglob("*") if p.suffix in _SOURCE_SUFFIXES
                        and "__pycache__" not in p.parts and p.is_file()))


def sources_changed() -> bool:
    """Whether a source file of the package was modified after this process imported it.

    Then the code running may differ from the files a key hashes (a module imported before
    an edit runs the old code; one imported after, the new), so the caches of derived
    artefacts neither read nor write (:class:`workbench.core.cache.Store`, the compiled
    libraries): the process derives what it needs in memory. One ``stat`` per file
    (about a millisecond), asked only on a disk access. A clock that puts files in the
    future only makes the cache unused (slower, never wrong)."""
    global _changed
    if _changed:  # an edit is not undone by time: stat no more
        return True
    import workbench
    imported = getattr(workbench, "_IMPORTED_AT", None)
    if imported is None:
        return False
    for path in _source_files():
        try:
            changed = path.stat().st_mtime_ns > imported
        except OSError:  # removed meanwhile: changed
            changed = True
        if changed:
            _changed = True
            return True
    return False


_changed = False  # sources_changed() found a change


@lru_cache(maxsize=1)
def package_digest() -> str:
    """SHA-256 over every ``.py``, ``.c`` and ``.h`` file of the installed ``workbench``
    package (relative path and bytes, in path order), once per process."""
    root = Path(__file__).resolve().parents[1]
    files = _source_files()
    h = hashlib.sha256()
    for path in files:
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


@lru_cache(maxsize=8)
def _distributions(site: str) -> dict[str, str]:
    """``{normalised name: version}`` of the ``*.dist-info`` directories in ``site``."""
    found = {}
    try:
        entries = os.listdir(site)
    except OSError:
        return found
    for entry in entries:
        if entry.endswith(".dist-info"):
            name, _, version = entry[:-len(".dist-info")].partition("-")
            found[name.lower().replace("_", "-")] = version
    return found


@lru_cache(maxsize=1)
def tool_versions() -> tuple[tuple[str, str], ...]:
    """``((tool, version), …)`` for :data:`TOOLS` and Python, without importing them."""
    out = [("python", sys.version)]
    for tool in TOOLS:
        spec = importlib.util.find_spec(tool) if tool not in sys.modules else \
            sys.modules[tool].__spec__
        origin = getattr(spec, "origin", None)
        if not origin:
            out.append((tool, "absent"))
            continue
        init = Path(origin)
        version = _distributions(str(init.parent.parent)).get(tool)
        if version is None:
            try:
                info = init.stat()
                version = f"unversioned {init} {info.st_size} {info.st_mtime_ns}"
            except OSError:
                version = f"unversioned {init}"
        out.append((tool, version))
    return tuple(out)


def own_source_key(source_key, callables) -> tuple | None:
    """``source_key`` and the names of the ``callables`` that define a plant or a
    controller, if every one of them is the workbench's own code (which
    :func:`package_digest` covers); None otherwise.

    A ``source_key`` says "derived from the workbench's sources": it is believed only when
    that is so. A plug-in that declares one, or a built-in whose functions were replaced
    (``dataclasses.replace``), defines its structure in code no digest covers: it is keyed
    by its expressions instead (derived once per process), never by a built-in's entry.
    The callables' names are in the key, so a built-in rebuilt from other built-in
    functions is another entry.

    Examples
    --------
    >>> from workbench.controllers.skyhook import SKYHOOK
    >>> own_source_key(SKYHOOK.source_key, [SKYHOOK.structure])[0]
    'skyhook'
    >>> own_source_key(("skyhook",), [len]) is None  # a function from elsewhere
    True
    """
    if source_key is None:
        return None
    names = []
    for function in callables:
        if function is None:
            continue
        module = getattr(function, "__module__", None) or ""
        if not (module == "workbench" or module.startswith("workbench.")):
            return None
        names.append(f"{module}.{getattr(function, '__qualname__', '?')}")
    return (*source_key, *names)


def derivation_key(*parts) -> str:
    """A 32-hex-digit key of ``parts`` (their ``repr``), the package's sources and the
    tools' versions: the name of an artefact derived from exactly these."""
    h = hashlib.sha256()
    h.update(package_digest().encode())
    h.update(repr(tool_versions()).encode())
    h.update(repr(parts).encode())
    return h.hexdigest()[:32]
