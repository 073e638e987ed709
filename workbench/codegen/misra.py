"""The MISRA C:2012 check of a package's controller: cppcheck's MISRA addon, against the
deviation record (``docs/misra.md``).

The controller's files are analysed: ``<prefix>_controller.c`` and
``<prefix>_control_gen.c`` with the headers they include (``_controller.h``,
``_control_gen.h``, ``_delay_line.h``, ``_precision.h``); the host demo, the firmware
``main`` and the test vectors are not part of the controller. Two files ship next to this
module:

* ``misra_deviations.txt`` — the deviation record as cppcheck suppressions, one
  ``misra-c2012-<rule>:<file glob>`` a line (globs that match any prefix; no line numbers,
  so that a regenerated package needs no new record); every line is a deviation of
  ``docs/misra.md``;
* ``misra_rule_numbers.txt`` — the rule numbers for the addon's ``--rule-texts`` (numbers
  only: the standard's text is not shipped). Without it the addon gives every finding the
  same message and cppcheck keeps one finding per line, dropping other rules on that line.

The counting unit is cppcheck's: one finding per file, line and rule (Cppcheck 2.10, the
version of Debian bookworm, which CI installs; other versions find somewhat different
sets).

Examples
--------
>>> deviations()[0]
('misra-c2012-2.5', '*_controller.h')
>>> parse_findings("/p/a_controller.c:12:3: style: misra-c2012-15.5: text\\nother\\n")
[Finding(file='/p/a_controller.c', line=12, column=3, id='misra-c2012-15.5')]
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import NamedTuple

__all__ = ["DEVIATIONS", "RULE_NUMBERS", "Finding", "analysed_files", "cppcheck_version",
           "deviations", "misra_findings", "parse_findings"]

_HERE = Path(__file__).resolve().parent
#: The deviation record as cppcheck suppressions.
DEVIATIONS = _HERE / "misra_deviations.txt"
#: The rule numbers for the addon (``--rule-texts``).
RULE_NUMBERS = _HERE / "misra_rule_numbers.txt"
#: The controller's translation units of a package, as globs.
_UNITS = ("*_controller.c", "*_control_gen.c")
_TEMPLATE = "{file}:{line}:{column}: {severity}: {id}: {message}"
_LINE = re.compile(r"^(.+?):(\d+):(\d+): \w+: ([\w.-]+): ", re.M)


class Finding(NamedTuple):
    """One finding of cppcheck: where, and the check's id (``misra-c2012-15.5``, or one of
    cppcheck's own, e.g. ``variableScope``)."""

    file: str
    line: int
    column: int
    id: str


def deviations() -> list[tuple[str, str]]:
    """The deviation record's ``(id, file glob)`` pairs, in its order."""
    pairs = []
    for line in DEVIATIONS.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            rule, glob = line.split(":", 1)
            pairs.append((rule, glob))
    return pairs


def parse_findings(text: str) -> list[Finding]:
    """The findings of cppcheck's output ``text`` (printed with :data:`_TEMPLATE`)."""
    return [Finding(m.group(1), int(m.group(2)), int(m.group(3)), m.group(4))
            for m in _LINE.finditer(text)]


def cppcheck_version(cppcheck: str | None = None) -> str | None:
    """cppcheck's version (``"2.10"``), or ``None`` when it is not installed."""
    cppcheck = cppcheck or shutil.which("cppcheck")
    if cppcheck is None:
        return None
    done = subprocess.run([cppcheck, "--version"], capture_output=True, text=True)
    match = re.search(r"(\d+(?:\.\d+)+)", done.stdout)
    return match.group(1) if done.returncode == 0 and match else None


def analysed_files(package: Path) -> list[Path]:
    """The controller's translation units of ``package`` (one of each)."""
    package = Path(package)
    files = []
    for glob in _UNITS:
        found = sorted(package.glob(glob))
        if len(found) != 1:
            raise ValueError(f"{package} has {len(found)} files {glob} (a package has one)")
        files += found
    return files


def misra_findings(package: Path, with_deviations: bool = True,
                   cppcheck: str | None = None) -> list[Finding]:
    """Every finding of cppcheck with its MISRA addon on the controller of ``package``
    (:func:`analysed_files`, C99), without those of the deviation record unless
    ``with_deviations`` is false.

    Raises
    ------
    FileNotFoundError
        When cppcheck is not installed.
    RuntimeError
        When cppcheck or its addon fails (a finding is not a failure).
    """
    cppcheck = cppcheck or shutil.which("cppcheck")
    if cppcheck is None:
        raise FileNotFoundError("cppcheck not installed (Debian: apt-get install cppcheck)")
    package = Path(package).resolve()
    units = analysed_files(package)
    with tempfile.TemporaryDirectory() as tmp:
        addon = Path(tmp) / "misra.json"
        # "misra.py": cppcheck finds its own addon
        addon.write_text(json.dumps({"script": "misra.py",
                                     "args": [f"--rule-texts={RULE_NUMBERS}"]}))
        command = [cppcheck, f"--addon={addon}", "--std=c99", "-D__STDC_VERSION__=199901L",
                   "--enable=style", "--quiet", f"--template={_TEMPLATE}",
                   f"--cppcheck-build-dir={tmp}", "-I", str(package)]
        if with_deviations:
            command.append(f"--suppressions-list={DEVIATIONS}")
        done = subprocess.run([*command, *map(str, units)], capture_output=True, text=True)
    output = done.stdout + done.stderr
    if done.returncode != 0 or re.search(r"(?i)bailing out|addon failed|traceback", output):
        raise RuntimeError(f"cppcheck failed (exit status {done.returncode}): "
                           f"{output.strip()[-2000:]}")
    return parse_findings(output)
