"""A sweep with an unusable temporary directory (``TMPDIR`` missing, a file, read-only):
dask's spill directory, the worker processes and the compiler fall back to another one,
and the sweep writes its file — no traceback, nothing left behind."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import needs_compiler

pytestmark = [needs_compiler, pytest.mark.slow]


def _unusable(kind: str, base):
    path = base / "tmp"
    if kind == "a file":
        path.write_text("not a directory")
    elif kind == "read-only":
        if os.geteuid() == 0:
            pytest.skip("root writes into a read-only directory")
        path.mkdir()
        path.chmod(0o500)
    return path  # "missing": nothing there


@pytest.mark.parametrize("backend", ["c", "python"])
@pytest.mark.parametrize("kind", ["missing", "a file", "read-only"])
def test_an_unusable_tmpdir_is_no_failure(kind, backend, tmp_path):
    env = {**os.environ, "TMPDIR": str(_unusable(kind, tmp_path)),
           # A compile cache of its own: the c backend compiles under this TMPDIR.
           "WORKBENCH_CACHE": str(tmp_path / "cache")}
    out = tmp_path / "s.nc"
    done = subprocess.run(
        [sys.executable, "-m", "workbench.cli", "sweep", "--controller", "skyhook",
         "--backend", backend, "--values", "m_s=300,400", "--duration", "0.2", "--workers",
         "2", "--out", str(out)], env=env, cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    assert out.is_file() and not (tmp_path / "s.nc.partial").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".s.nc")]
