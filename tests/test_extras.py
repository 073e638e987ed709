"""The optional extras: a plain install simulates; a command that needs an extra says which
one in one line, before any work."""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from workbench.core.extras import EXTRAS, MissingExtra, require

ROOT = Path(__file__).resolve().parents[1]
#: The modules of every extra, hidden from a child process (None in sys.modules: an import
#: fails and importlib.util.find_spec finds nothing, as when they are not installed).
HIDDEN = sorted({name for names in EXTRAS.values() for name in names})


def _without_extras(argv, cwd):
    probe = ("import sys\n"
             f"for name in {HIDDEN!r}:\n    sys.modules[name] = None\n"
             "from workbench.cli import main\n"
             f"sys.exit(main({list(argv)!r}))\n")
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def test_the_extras_of_pyproject_are_the_modules_checked():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    optional = project["optional-dependencies"]
    core = " ".join(project["dependencies"])
    # What a distribution is called where it differs from its module (distributed comes
    # with dask[distributed]).
    distribution = {"distributed": "dask[distributed]"}
    for extra, modules in EXTRAS.items():
        listed = " ".join(optional[extra])
        for module in modules:
            assert distribution.get(module, module) in listed, (extra, module)
            assert module not in core, f"{module} is a hard dependency again"
    assert optional["all"] == [f"suspension-workbench[{','.join(EXTRAS)}]"]
    assert "suspension-workbench[all]" in optional["test"]  # no test skips for an extra


def test_require_names_the_extra_and_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "cvxpy", None)
    with pytest.raises(MissingExtra, match=r"^certify x needs the 'certify' extra \(cvxpy "
                       r"not installed\): pip install 'suspension-workbench\[certify\]'$"):
        require("certify", "certify x")
    with pytest.raises(ValueError, match="no extra named"):
        require("plots", "x")


def test_a_plain_install_simulates_and_analyses(tmp_path):
    for argv in (["simulate", "--controller", "adaptive", "--duration", "0.05", "--json"],
                 ["margin", "--controller", "lqr", "--json"],
                 ["simulate", "--controller", "passive", "--duration", "0.05",
                  "--out", "run.csv"]):
        done = _without_extras(argv, tmp_path)
        assert done.returncode == 0, (argv, done.stderr)
    assert json.loads(_without_extras(["margin", "--controller", "lqr", "--json"],
                                      tmp_path).stdout)


@pytest.mark.parametrize("argv, extra", [
    (["sweep", "--controller", "passive", "--grid", "m_s=250:450:2", "--duration", "0.05",
      "--out", "s.nc"], "sweep"),
    (["simulate", "--controller", "passive", "--duration", "0.05", "--out", "run.nc"],
     "sweep"),
    (["certify", "--controller", "lqr", "--order", "0"], "certify"),
    (["reproduce", "--short", "--out", "report"], "report"),
    (["derive"], "certify"),
    (["bench", "--sweep"], "sweep"),
    (["calibrate", "--budget", "4"], "sweep"),
])
def test_a_command_without_its_extra_is_one_line_and_writes_nothing(tmp_path, argv, extra):
    done = _without_extras(argv, tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert f"the {extra!r} extra" in lines[0]
    assert f"pip install 'suspension-workbench[{extra}]'" in lines[0]
    assert list(tmp_path.iterdir()) == []
