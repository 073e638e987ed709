"""ruff and mypy (configured in pyproject.toml) find nothing in the repository."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _tool(name: str) -> str:
    """The environment's own ``name`` first (pytest run as .venv/bin/pytest, not
    activated), else the one on PATH. Under CI the test extra installs it: its absence is
    a broken install, not a reason to skip the check; elsewhere (a bare checkout) the
    test says why it did not run."""
    beside = Path(sys.executable).with_name(name)
    found = str(beside) if beside.is_file() else shutil.which(name)
    if found is None:
        if os.environ.get("CI"):
            pytest.fail(f"{name} is not installed (pip install '.[test]')")
        pytest.skip(f"{name} not installed")
    return found


def test_ruff_clean():
    done = subprocess.run([_tool("ruff"), "check", "--no-cache", str(ROOT)],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.slow
def test_the_public_api_type_checks():
    # mypy on the modules pyproject.toml names ([tool.mypy] files); no cache written into
    # the checkout (--cache-dir=/dev/null).
    done = subprocess.run([_tool("mypy"), "--cache-dir=/dev/null"], capture_output=True,
                          text=True, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_hooks_and_the_suite_run_the_same_linters():
    # pre-commit's revisions are the versions the test extra pins: a hook that passes and
    # a suite that fails (or the reverse) would teach people to ignore one of them.
    import re
    pins = dict(re.findall(r'"(ruff|mypy)==([0-9.]+)"', (ROOT / "pyproject.toml").read_text()))
    config = (ROOT / ".pre-commit-config.yaml").read_text()
    revs = {tool: re.search(repo + r"\n\s+rev: v([0-9.]+)", config).group(1)
            for tool, repo in (("ruff", "ruff-pre-commit"), ("mypy", "mirrors-mypy"))}
    assert pins == revs
