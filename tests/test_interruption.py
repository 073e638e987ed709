"""SIGINT and SIGTERM end a command with one line, status 130/143, and no debris."""

import os
import signal
import subprocess
import sys
import time

import pytest

from workbench.core.interruption import (
    Interrupted,
    _handler,
    checkpoint,
    deferred_signals,
    exit_status,
    signal_handlers,
)


def test_handlers_raise_once_then_only_record():
    with signal_handlers():
        with pytest.raises(Interrupted) as exc:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        assert exc.value.signum == signal.SIGTERM
        os.kill(os.getpid(), signal.SIGINT)  # during clean-up: recorded, not raised
        time.sleep(0.01)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
    assert exit_status(signal.SIGINT) == 130 and exit_status(signal.SIGTERM) == 143


def test_deferred_signals_deliver_after_the_block():
    done = []
    with signal_handlers(), pytest.raises(Interrupted):
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
            done.append("renames finished")
        time.sleep(1)
    assert done == ["renames finished"]


def _start(argv, cwd, env=None):
    return subprocess.Popen([sys.executable, "-m", "workbench.cli", *argv], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})})


def _finish(process):
    """Kill ``process`` if it still runs and close its pipes (a pipe left open is a
    ResourceWarning in whichever later test the collector happens to run)."""
    process.kill()
    process.wait()
    for pipe in (process.stdout, process.stderr):
        if pipe is not None:
            pipe.close()


def _wait_for(predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_long_simulation_ends_with_one_line(tmp_path, signum):
    process = _start(["simulate", "--controller", "passive", "--duration", "200"], tmp_path)
    try:
        time.sleep(3)  # inside the run
        process.send_signal(signum)
        _, err = process.communicate(timeout=60)
    finally:
        _finish(process)
    assert process.returncode == 128 + signum
    assert err.strip().splitlines() == [f"error: interrupted ({signal.Signals(signum).name})"]


@pytest.mark.slow
@pytest.mark.parametrize("signum, stage", [(signal.SIGINT, "notebook"),
                                           (signal.SIGTERM, "Table 3")])
def test_reproduce_interrupted_keeps_the_previous_report_and_leaves_no_debris(
        tmp_path, signum, stage):
    from workbench.core.output_directory import new_sibling, replace_directory
    out = tmp_path / "report"
    previous = new_sibling(out)
    (previous / "index.html").write_text("previous report")
    replace_directory(previous, out)
    process = _start(["reproduce", "--short", "--out", str(out)], tmp_path)

    def building():  # the report is built inside the existing directory
        return [p for p in out.iterdir() if p.name.startswith(".report.")]

    def at_stage():
        if stage == "Table 3":
            return bool(building())
        return bool(building()) and _kernel_running(process.pid)  # the notebooks run

    try:
        assert _wait_for(at_stage, 600), "did not reach the stage"
        process.send_signal(signum)
        _, err = process.communicate(timeout=120)
    finally:
        _finish(process)
    assert process.returncode == 128 + signum, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == f"error: interrupted ({signal.Signals(signum).name})"
    assert (out / "index.html").read_text() == "previous report"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    assert sorted(p.name for p in out.iterdir()) == [".workbench-manifest.json", "index.html"]


def _kernel_running(pid: int) -> bool:
    """Whether a notebook kernel (``ipykernel_launcher``) runs as a child of ``pid`` (read
    from /proc: the event the notebook stage's interrupt waits for)."""
    from pathlib import Path
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            parent = int(stat.rpartition(")")[2].split()[1])
            if parent == pid and b"ipykernel_launcher" in (entry / "cmdline").read_bytes():
                return True
        except (OSError, ValueError, IndexError):
            continue
    return False


def test_interrupted_compilation_leaves_nothing_in_the_cache(tmp_path):
    cache = tmp_path / "cache"
    process = _start(["simulate", "--backend", "c", "--duration", "0.01"], tmp_path,
                     env={"WORKBENCH_CACHE": str(cache)})

    def compiling():  # a build's temporary directory (the stores' own are not ".tmp-")
        return cache.exists() and any(p.is_dir() and p.name.startswith(".tmp-")
                                      for p in cache.iterdir())

    if not _wait_for(compiling, 120):
        _finish(process)
        pytest.skip("the compilation finished before it could be interrupted")
    try:
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        _finish(process)
    # Nothing temporary anywhere in the cache (its stores, such as forms/, may stay).
    leftovers = [str(p.relative_to(cache)) for p in cache.rglob("*")
                 if p.name.startswith(".")]
    assert leftovers == []
    if process.returncode == 0:
        pytest.skip("the run finished before the signal arrived")
    assert process.returncode == 143, err


def test_an_interrupt_a_library_swallowed_still_ends_the_command(capsys, monkeypatch):
    """A bare ``except:`` somewhere below may eat the first Interrupted: the command
    still ends as interrupted at its next checkpoint."""
    from workbench import cli
    from workbench.cli import derive

    def swallowing(args):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        except BaseException:  # what a careless library does
            pass
        return 0

    monkeypatch.setattr(derive, "run", swallowing)  # build_parser looks it up
    assert cli.main(["derive"]) == 143
    assert capsys.readouterr().err.strip() == "error: interrupted (SIGTERM)"


def test_an_interrupt_in_an_unraisable_context_is_silent_and_still_ends(capsys):
    # A signal landing in a weakref callback (the import machinery has them) cannot
    # propagate; Python would print its traceback. It is recorded: checkpoint() raises it.
    import weakref

    class Thing:
        pass

    def callback(_):
        _handler(signal.SIGTERM, None)

    with signal_handlers():
        thing = Thing()
        ref = weakref.ref(thing, callback)
        del thing
        assert ref() is None
        err = capsys.readouterr().err
        assert "Traceback" not in err and "Interrupted" not in err, err
        with pytest.raises(Interrupted):
            checkpoint()
