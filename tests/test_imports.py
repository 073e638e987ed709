"""What a command imports: only what it uses (checked through ``sys.modules`` in a new
process, as a user's command runs).

``--version`` and ``--help`` import none of the scientific stack; ``simulate --backend c``
of a built-in controller and ``margin`` with warm caches import neither sympy nor casadi
(they read the structure's derived code and the compiled library from the cache).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import needs_compiler

HEAVY = ("sympy", "scipy", "casadi", "xarray", "dask", "matplotlib", "cvxpy", "control")

#: Runs the console script's entry point with ``argv`` and prints, as JSON, which of
#: ``HEAVY`` (and numpy) it imported, whatever the command printed or how it exited.
PROBE = """
import atexit, json, sys
names = {names!r}
def report():
    with open({path!r}, "w") as handle:
        json.dump([m for m in names if m in sys.modules], handle)
atexit.register(report)
sys.argv = ["workbench", *{argv!r}]
from workbench.launcher import main
try:
    code = main()
except SystemExit as exc:
    code = exc.code
sys.exit(code)
"""


def imported(argv: list[str], names=HEAVY) -> list[str]:
    """The modules of ``names`` a new process imported to run ``workbench argv``."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        path = f"{tmp}/imported.json"
        script = PROBE.format(names=tuple(names), argv=list(argv), path=path)
        done = subprocess.run([sys.executable, "-c", script], capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, done.stderr
        with open(path) as handle:
            return json.load(handle)


def test_the_probe_sees_what_a_command_imports():
    """The control: a plug-in is sympy by nature (its law is built per parameter set)."""
    from pathlib import Path
    plugin = Path(__file__).resolve().parents[1] / "examples" / "groundhook.py"
    assert "sympy" in imported(["simulate", "--controller", f"{plugin}:groundhook",
                                "--duration", "0.01"])


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["simulate", "--help"]])
def test_version_and_help_import_nothing_heavy(argv):
    assert imported(argv, (*HEAVY, "numpy")) == []


@needs_compiler
def test_a_compiled_run_imports_neither_sympy_nor_casadi():
    argv = ["simulate", "--controller", "adaptive", "--road", "bump", "--backend", "c",
            "--duration", "0.5"]
    imported(argv)  # the first run derives and compiles: caches warm
    found = imported([*argv, "--m-s", "301.5"])  # new numbers: nothing derived again
    assert "sympy" not in found and "casadi" not in found, found
    # scipy.signal (the comfort filter) and scipy.optimize (the margins) stay off it too.
    assert not {"scipy.signal", "scipy.optimize"} & set(
        imported([*argv, "--m-s", "302.5"], ("scipy.signal", "scipy.optimize")))


def test_a_margin_at_new_numbers_imports_neither_sympy_nor_casadi():
    argv = ["margin", "--controller", "adaptive"]
    imported(argv)
    found = imported([*argv, "--m-s", "303.5"])
    assert "sympy" not in found and "casadi" not in found, found
