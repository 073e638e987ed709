"""ruff (configured in pyproject.toml) finds nothing in the repository."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_ruff_clean():
    # The environment's own ruff first (pytest run as .venv/bin/pytest, not activated).
    beside = Path(sys.executable).with_name("ruff")
    ruff = str(beside) if beside.is_file() else shutil.which("ruff")
    if ruff is None:
        # Under CI the test extra installs ruff: its absence is a broken install, not a
        # reason to skip the check. Elsewhere (a bare checkout) say why it did not run.
        if os.environ.get("CI"):
            pytest.fail("ruff is not installed (pip install '.[test]')")
        pytest.skip("ruff not installed")
    done = subprocess.run([ruff, "check", "--no-cache", str(ROOT)], capture_output=True,
                          text=True, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.slow
def test_the_public_api_type_checks():
    # mypy on the modules pyproject.toml names ([tool.mypy] files); no cache written into
    # the checkout (--cache-dir=/dev/null).
    beside = Path(sys.executable).with_name("mypy")
    mypy = str(beside) if beside.is_file() else shutil.which("mypy")
    if mypy is None:
        if os.environ.get("CI"):
            pytest.fail("mypy is not installed (pip install '.[test]')")
        pytest.skip("mypy not installed")
    done = subprocess.run([mypy, "--cache-dir=/dev/null"], capture_output=True, text=True,
                          cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
