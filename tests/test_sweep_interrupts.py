"""SIGINT and SIGTERM at every stage of a sweep: one line, status 130/143, the finished
chunks kept, no half-written output and nothing else left; the resumed sweep writes the
file an uninterrupted one writes.

Each sweep runs in a child process that stops at its stage and tells the test through a
pipe; the test then sends the signal (no sleeps, no polling: the child waits on a pipe
that only the signal interrupts)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import needs_compiler

from workbench.cli import main

pytestmark = [needs_compiler, pytest.mark.slow]

ARGV = ["sweep", "--controller", "skyhook", "--values",
        "m_s=250,275,300,325,350,375,400,425,450", "--duration", "0.5", "--workers", "2",
        "--out", "s.nc", "--csv", "s.csv"]

#: The child: a sweep stopped at a stage (argv[3]) until a signal ends the read of fd
#: argv[2]; it writes one byte to fd argv[1] when it is there.
CHILD = r'''
import os
import sys
from pathlib import Path


def stop_here(ready, go):
    os.write(ready, b"!")
    os.read(go, 1)  # the signal's handler raises here (or the test closes the pipe)


def hook(stage, ready, go):
    from workbench.core import output_file
    from workbench.explore import sweep
    if stage == "before the first chunk":
        real_compute = sweep._compute

        def compute(*args):
            stop_here(ready, go)
            return real_compute(*args)
        sweep._compute = compute
    elif stage == "between chunks":
        real_save, saved = sweep._save_chunk, []

        def save(partial, index, rows):
            real_save(partial, index, rows)
            saved.append(index)
            if len(saved) == 2:
                stop_here(ready, go)
        sweep._save_chunk = save
    else:  # "writing the file", "writing the table"
        real_write = output_file.write_file
        suffix = ".nc" if stage == "writing the file" else ".csv"

        def write(path, content, **kwargs):
            if Path(path).suffix != suffix:
                return real_write(path, content, **kwargs)

            def written_but_not_renamed(handle):
                content(handle)
                handle.flush()
                stop_here(ready, go)
            return real_write(path, written_but_not_renamed, **kwargs)
        output_file.write_file = write


if __name__ == "__main__":  # not in the worker processes, which import this file
    hook(sys.argv[3], int(sys.argv[1]), int(sys.argv[2]))
    from workbench.cli import main
    sys.exit(main(sys.argv[4:]))
'''


def _interrupted_child(directory: Path, stage: str, signum: int, argv=ARGV,
                       group: bool = False) -> tuple[int, str]:
    """Run the child until it reaches ``stage``, send ``signum``; (status, stderr)."""
    script = directory.parent / f"{directory.name}-child.py"
    script.write_text(CHILD)
    ready_read, ready_write = os.pipe()
    go_read, go_write = os.pipe()
    child = subprocess.Popen(
        [sys.executable, str(script), str(ready_write), str(go_read), stage, *argv],
        cwd=directory, pass_fds=(ready_write, go_read), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True)
    os.close(ready_write)
    os.close(go_read)
    try:
        arrived = os.read(ready_read, 1)  # the child is at its stage (or it ended: b"")
        if arrived:
            (os.killpg if group else os.kill)(child.pid, signum)
        os.close(go_write)  # a read the signal did not reach (a worker's) ends too
        go_write = None
        _, err = child.communicate()
        assert arrived, f"the child ended before {stage!r}: {err}"
    finally:
        os.close(ready_read)
        if go_write is not None:
            os.close(go_write)
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    return child.returncode, err


def _whole(tmp_path_factory, argv=ARGV) -> dict[str, bytes]:
    """The outputs of the uninterrupted sweep (the same command in another directory)."""
    directory = tmp_path_factory.mktemp("whole")
    cwd = os.getcwd()
    os.chdir(directory)
    try:
        assert main(argv) == 0
    finally:
        os.chdir(cwd)
    return {name: (directory / name).read_bytes() for name in ("s.nc", "s.csv")}


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    return _whole(tmp_path_factory)


def _leftovers(directory: Path) -> list[str]:
    """Temporary files anywhere under ``directory``."""
    return [str(p) for p in directory.rglob("*") if p.name.endswith(".tmp")]


STAGES = {  # stage: (chunks kept, files written)
    "before the first chunk": (False, ()),
    "between chunks": (True, ()),
    "writing the file": (True, ()),
    "writing the table": (True, ("s.nc",)),
}


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
@pytest.mark.parametrize("stage", STAGES)
def test_an_interrupt_at_every_stage(stage, signum, whole, tmp_path, monkeypatch, capsys):
    status, err = _interrupted_child(tmp_path, stage, signum)
    lines = err.strip().splitlines()
    name = signal.Signals(signum).name
    assert status == 128 + signum and lines[-1] == f"error: interrupted ({name})", err
    assert "Traceback" not in err and sum(line.startswith("error:") for line in lines) == 1
    kept, written = STAGES[stage]
    partial = tmp_path / "s.nc.partial"
    assert partial.is_dir() == kept
    assert sorted(p.name for p in tmp_path.iterdir() if p != partial) == sorted(written)
    assert not _leftovers(tmp_path)
    for name in written:  # complete, as the uninterrupted sweep's
        assert (tmp_path / name).read_bytes() == whole[name]
    if kept:
        chunks = sorted(p.name for p in partial.glob("chunk-*.json"))
        assert chunks and "sweep.json" in os.listdir(partial)
        monkeypatch.chdir(tmp_path)
        assert main([*ARGV, "--resume"]) == 0
        capsys.readouterr()
        assert {n: (tmp_path / n).read_bytes() for n in whole} == whole
        assert not partial.exists() and not _leftovers(tmp_path)


PYTHON_ARGV = ["sweep", "--controller", "adaptive", "--backend", "python", "--grid",
               "m_s=250:450:8", "--duration", "0.3", "--workers", "2", "--out", "s.nc"]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_a_signal_to_a_process_cluster_is_one_line(signum, tmp_path):
    # The whole process group gets it (Ctrl-C in a terminal, kill of the job): the
    # workers too, which must neither print a traceback nor keep running.
    status, err = _interrupted_child(tmp_path, "between chunks", signum, PYTHON_ARGV,
                                     group=True)
    lines = err.strip().splitlines()
    name = signal.Signals(signum).name
    assert status == 128 + signum and lines[-1] == f"error: interrupted ({name})", err
    assert "Traceback" not in err and len(lines) == 2, err  # "sweep: …" and the error
    partial = tmp_path / "s.nc.partial"
    assert len(list(partial.glob("chunk-*.json"))) >= 2 and not (tmp_path / "s.nc").exists()
    assert not _leftovers(tmp_path)
