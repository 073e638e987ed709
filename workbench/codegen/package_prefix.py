"""The prefix of a C package: the start of every external name, type, macro, include
guard and file, so that two packages live in one firmware.

The templates (``workbench/codegen/c``) and the generated files are written with ``wb_``
and ``WB_``; :func:`prefixed` turns them into the package's prefix as a whole, names and
file names alike: ``adaptive_controller_step``, ``ADAPTIVE_NX``, ``adaptive_controller.h``.

Examples
--------
>>> prefixed("wb_controller_step(c); WB_NX; see workbench/codegen/c/wb_controller.h",
...          "lqr")
'lqr_controller_step(c); LQR_NX; see workbench/codegen/c/wb_controller.h'
>>> check_prefix("lqr_predictor")
'lqr_predictor'
>>> check_prefix("int")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: prefix 'int': the C standard reserves macro names starting 'INT' ...
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["MAX_PREFIX_LENGTH", "c_identifier", "check_prefix", "default_prefix",
           "package_prefix", "prefixed"]

#: The longest package prefix: the external names (``<prefix>_controller_default_limits``,
#: ``<prefix>_controller_set_limits``, …) stay distinct within their first 31 characters,
#: the length C99 guarantees for external identifiers (and MISRA C:2012 Rule 5.1 asks).
MAX_PREFIX_LENGTH = 16

#: Beginnings of names the C standard reserves for its own macros (``LC_``, ``SIG``,
#: ``INT…_MAX``, …), so not the upper case of a prefix.
_RESERVED_MACRO_STARTS = ("LC_", "SIG", "INT", "UINT", "PRI", "SCN", "ATOMIC_", "FE_", "FLT_",
                          "DBL_", "LDBL_", "TIME_", "MATH_", "FP_", "E")

_PREFIX = re.compile(r"[a-z][a-z0-9]*(_[a-z0-9]+)*")

#: Beginnings of external names the C standard reserves for its library (C11 7.31:
#: ``str``, ``mem``, ``wcs``, ``is``, ``to`` and a lower-case letter; the threads' and
#: atomics' names), so not a prefix: ``strut_controller_step`` is one of them.
_RESERVED_NAME = re.compile(r"(str|mem|wcs|is|to)[a-z]|(cnd|mtx|thrd|tss|atomic|"
                            r"memory_order)_")


def check_prefix(prefix: str) -> str:
    """``prefix`` if it can start every external name of a package, else ``ValueError``
    naming the rule: lower-case ASCII letters, digits and single inner underscores,
    starting with a letter, at most :data:`MAX_PREFIX_LENGTH` characters, not a
    beginning the C standard reserves for its library's names (``str…``, ``mem…``,
    ``is…``, ``to…``) nor for its macros once upper-cased (``sig``, ``int``, ``e``…).
    Two packages in one file need prefixes that do not extend one another through ``_``
    (``x`` and ``x_max``: ``X_MAX_DELAY_STEPS`` would be both's)."""
    if not isinstance(prefix, str) or not _PREFIX.fullmatch(prefix):
        raise ValueError(f"prefix must be lower-case letters, digits and single inner "
                         f"underscores, starting with a letter (got {prefix!r})")
    if len(prefix) > MAX_PREFIX_LENGTH:
        raise ValueError(f"prefix must be at most {MAX_PREFIX_LENGTH} characters, so that "
                         f"the external names stay distinct in 31 (got {len(prefix)}: "
                         f"{prefix!r})")
    if _RESERVED_NAME.match(prefix + "_"):
        raise ValueError(f"prefix {prefix!r}: the C standard reserves external names "
                         f"starting {_RESERVED_NAME.match(prefix + '_').group(0)!r} for its "
                         "library; choose another")
    upper = prefix.upper() + "_"
    for start in _RESERVED_MACRO_STARTS:
        if upper.startswith(start) and (start != "E" or upper[1:2].isalnum()):
            raise ValueError(f"prefix {prefix!r}: the C standard reserves macro names "
                             f"starting {start!r} (its upper case); choose another")
    return prefix


def default_prefix(loop) -> str:
    """The prefix of a package of ``loop`` unless one is given: its controller's name as
    a C identifier in lower case (``lqr-predictor`` → ``lqr_predictor``), shortened to
    :data:`MAX_PREFIX_LENGTH` characters; ``wb_<name>`` where that is not a valid prefix
    (a name starting with a digit, one the standard reserves)."""
    name = c_identifier(loop.controller.name).lower()[:MAX_PREFIX_LENGTH].strip("_")
    for candidate in (name, ("wb_" + name)[:MAX_PREFIX_LENGTH].strip("_"), "wb"):
        try:
            return check_prefix(re.sub("_+", "_", candidate))
        except ValueError:
            continue
    return "wb"


def prefixed(text: str, prefix: str) -> str:
    """``text`` (a template's, or a file of the package) with every name that starts
    ``wb_`` starting ``<prefix>_`` and every ``WB_`` ``<PREFIX>_`` (not inside another name, nor a
    template's path ``workbench/codegen/c/wb_…``), so that two packages' names differ."""
    text = re.sub(r"(?<!\w)(?<!codegen/c/)wb_", prefix + "_", text)
    return re.sub(r"(?<!\w)(?<!codegen/c/)WB_", prefix.upper() + "_", text)


def package_prefix(package: Path) -> str:
    """The prefix of the package in the directory ``package`` (from its one
    ``<prefix>_controller.h``)."""
    found = sorted(Path(package).glob("*_controller.h"))
    if len(found) != 1:
        raise ValueError(f"{package} holds {len(found)} *_controller.h files: not one "
                         "package")
    return found[0].name[:-len("_controller.h")]


def c_identifier(name: str) -> str:
    """``name`` as the tail of a C macro: upper case, every run of other characters than
    ASCII letters and digits one ``_`` (``"theta_hat"`` → ``"THETA_HAT"``, ``"ż"`` → ``"X"``
    for a name with none left)."""
    tail = re.sub(r"[^0-9A-Za-z]+", "_", name).strip("_").upper()
    return tail or "X"


