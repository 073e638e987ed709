"""The report's notebooks, executed: each in a kernel of its own, several at once, every
kernel killed when the command is interrupted (a signal reaches only the main thread).

:data:`NOTEBOOKS` names them in order with their titles; :func:`run_notebook` executes one
(with the kernel's environment of :func:`kernel_environment`); :class:`NotebookRun` runs
the report's set beside its other stages.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import subprocess
import tempfile
import threading
import time
from importlib import resources
from pathlib import Path

__all__ = [
    "AFTER_DERIVATIONS",
    "NOTEBOOKS",
    "NOTEBOOKS_AT_ONCE",
    "SHORT_ENV",
    "START_ORDER",
    "STOP_GRACE",
    "NotebookRun",
    "execute_notebook",
    "kernel_environment",
    "kill_running_kernels",
    "notebook_path",
    "run_notebook",
]

#: Notebooks of the report, in order, with their titles.
NOTEBOOKS = {"01_time_domain.ipynb": "Time domain: Table 3 and Fig. 4",
             "02_derivations.ipynb": "Symbolic verification of Eqs. 1-19",
             "03_frequency.ipynb": "Frequency domain: Fig. 3, Padé, delay margins, Fig. 5",
             "04_codegen.ipynb": "C code generation: verification and speed",
             "05_compare.ipynb": "Baselines: every controller compared",
             "06_sweeps.ipynb": "Sweeps: load × delay robustness maps, Monte Carlo over "
                                "road seeds",
             "07_stability.ipynb": "Certified stability: spectral roots against τ, "
                                   "Lyapunov-Krasovskii LMI delay bounds",
             "08_calibration.ipynb": "Calibration: the Table 2 inverse problem, the floor, "
                                     "the sensitivities"}
#: Environment variable that puts notebooks in short mode (short horizons, for tests).
SHORT_ENV = "WORKBENCH_SHORT"


def notebook_path(name: str) -> Path:
    """Path of a shipped notebook (``notebooks/`` in the repository, package data when
    installed)."""
    try:  # installed: package data of ``workbench.notebooks``
        path = resources.files("workbench.notebooks") / name
    except ModuleNotFoundError:  # source tree or editable install: the repository's folder
        path = Path(__file__).resolve().parents[2] / "notebooks" / name
    if not path.is_file():
        raise ValueError(f"notebook {name!r} is not installed (looked in {path})")
    return Path(str(path))


@contextlib.contextmanager
def _environment(**values: str):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in old.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _kernel_config(specs: Path):
    """nbclient's configuration: the kernel talks over local sockets that need no warning.

    ipykernel warns on every start over TCP without CurveZMQ keys ("Kernel is running over
    TCP without encryption"). Over ``ipc`` (Unix domain sockets, here files in the run's
    private temporary directory) nothing leaves the machine and nothing warns; where libzmq
    has no ipc (Windows) the kernel manager provisions CurveZMQ keys instead (the kernel
    spec declares the support, :func:`execute_notebook`).
    """
    import zmq
    from traitlets.config import Config

    config = Config()
    if zmq.has("ipc"):
        config.KernelManager.transport = "ipc"
        config.KernelManager.connection_file = str(specs / "kernel.json")
    elif zmq.has("curve"):
        config.KernelManager.transport_encryption = "required"
    return config


def execute_notebook(name: str, workdir: Path, short: bool = False, timeout: int = 600,
                     environment_ready: bool = False):
    """Execute a notebook with nbclient (errors stop it) and return the executed node.

    The kernel is this interpreter (``sys.executable``), through a kernel spec made for the
    run (:func:`kernel_environment`): a ``python3`` kernel spec elsewhere on the machine
    (another environment) must not execute the report. It listens on ipc sockets
    (:func:`_kernel_config`); its own log (stderr) goes to a file, attached to the error as
    a note when the run fails: the kernel's log is not the report's output, and cell
    errors arrive through the protocol. ``environment_ready``: the caller made the
    environment already (several notebooks at once).
    """
    import nbformat

    notebook = nbformat.read(notebook_path(name), as_version=4)
    return run_notebook(notebook, workdir, short, timeout, name,
                        environment_ready=environment_ready)[0]


@contextlib.contextmanager
def kernel_environment(short: bool = False, **extra: str):
    """The environment the notebooks' kernels start in, for the duration of the block: the
    run's own kernel spec (first on ``JUPYTER_PATH``), the short mode (:data:`SHORT_ENV`)
    and ``extra`` variables. Made once for all the notebooks of a report (the process's
    environment is not changed per notebook, so several can run at once)."""
    import sys
    with tempfile.TemporaryDirectory() as specs:
        spec = Path(specs) / "kernels" / "workbench-python"
        spec.mkdir(parents=True)
        (spec / "kernel.json").write_text(json.dumps({
            "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
            "display_name": "workbench", "language": "python",
            "metadata": {"supported_encryption": ["curve"]}}))
        path = os.pathsep.join([specs, os.environ.get("JUPYTER_PATH", "")]).rstrip(os.pathsep)
        with _environment(**{SHORT_ENV: "1" if short else "0", "JUPYTER_PATH": path},
                          **extra):
            yield


def run_notebook(notebook, workdir: Path, short: bool = False, timeout: int = 600,
                 name: str = "notebook", environment_ready: bool = False):
    """Execute the notebook node ``notebook`` in ``workdir`` (see :func:`execute_notebook`);
    return it and the kernel's log (its stderr)."""
    if not environment_ready:
        with kernel_environment(short):
            return run_notebook(notebook, workdir, short, timeout, name, True)
    from nbclient import NotebookClient

    with tempfile.TemporaryDirectory() as own:  # this kernel's connection file and log
        log = Path(own) / "kernel.log"
        with log.open("w") as stderr:
            client = NotebookClient(notebook, timeout=timeout, kernel_name="workbench-python",
                                    resources={"metadata": {"path": str(workdir)}},
                                    config=_kernel_config(Path(own)))
            try:
                _execute_interruptibly(client, stderr)
            except Exception as exc:
                text = log.read_text(errors="replace").strip()
                if text:
                    exc.add_note(f"kernel log of {name}:\n" + "\n".join(text.splitlines()[-40:]))
                raise
        return notebook, log.read_text(errors="replace")


#: The notebook clients running now (their kernels are killed when the command is
#: interrupted: a signal reaches only the main thread).
_RUNNING: set = set()


def _kernel_process(client):
    return getattr(getattr(getattr(client, "km", None), "provisioner", None), "process", None)


def _kill_kernel(client) -> None:
    process = _kernel_process(client)
    if process is not None and process.poll() is None:
        process.kill()  # its worker then ends with DeadKernelError


#: Seconds an interrupted notebook's worker may take to end once its kernel is dead.
#: nbclient's clean-up of a kernel killed while it started can block in zmq's
#: ``Context.term`` for seconds, on a loaded machine for minutes: past this the worker (a
#: daemon thread, holding no file of ours and no process) is left to the interpreter's
#: exit, so that an interrupt ends the command promptly.
STOP_GRACE = 2.0


def _execute_interruptibly(client, stderr) -> None:
    """``client.execute()`` in a worker thread, the calling thread waiting for it.

    nbclient installs SIGINT/SIGTERM handlers of its own on the event loop when it runs in
    the main thread; they kill the kernel, make nbclient's clean-up fail with an
    AssertionError, and afterwards leave SIGTERM at its default (kill without clean-up).
    In a worker thread it installs none: a signal reaches the command's own handler in the
    main thread (:mod:`workbench.core.interruption`), which stops the kernel (here when
    this is the main thread, :func:`kill_running_kernels` otherwise) and lets the
    interrupt end the command cleanly.
    """
    errors: list[BaseException] = []

    def work() -> None:
        try:
            # The kernel process's own stdout/stderr carry only its log (after an
            # interrupt, the tracebacks of its closing sockets): to ``stderr``, a file.
            # Cell output and errors reach us through the protocol (CellExecutionError).
            # asyncio.run: a loop of the thread's own, closed at the end (nbclient's
            # synchronous wrapper would leave one open per thread).
            asyncio.run(client.async_execute(stdout=subprocess.DEVNULL, stderr=stderr))
        except BaseException as exc:  # handed to the calling thread
            errors.append(exc)

    worker = threading.Thread(target=work, name="notebook", daemon=True)
    _RUNNING.add(client)
    worker.start()
    kernel = dead_since = None
    try:
        while worker.is_alive():
            worker.join(0.1)
            # The kernel's process, kept once seen (its provisioner forgets it once reaped).
            kernel = kernel or _kernel_process(client)
            if _STOP.is_set():  # the report was interrupted: no kernel outlives it
                _kill_kernel(client)  # (again and again: it may still be starting)
                if kernel is not None and kernel.poll() is not None:
                    # The kernel was started and is dead: the worker can only be cleaning
                    # up (it starts one kernel); it is not waited for past the grace.
                    dead_since = dead_since or time.monotonic()
                    if time.monotonic() - dead_since > STOP_GRACE:
                        break
    except BaseException:
        _kill_kernel(client)
        worker.join(30)
        raise
    finally:
        _RUNNING.discard(client)
        # nbclient registers an atexit clean-up while it starts the kernel and removes it
        # only once the kernel ran: a kernel killed while starting would leave it, and it
        # fails at exit with a traceback. The kernel is ours and stopped here.
        import atexit
        atexit.unregister(client._cleanup_kernel)
    if _STOP.is_set():
        raise RuntimeError("stopped: the report was interrupted")
    if errors:
        raise errors[0]


#: Set when the report is interrupted: the notebooks running in other threads (where no
#: signal arrives) kill their kernels and end.
_STOP = threading.Event()


def kill_running_kernels() -> None:
    """Kill the kernel of every notebook running now, and of those still starting (an
    interrupted report)."""
    _STOP.set()
    for client in list(_RUNNING):
        _kill_kernel(client)


#: How many notebooks a report executes at once: one kernel per core (each is a process;
#: the report's own stages run beside them).
NOTEBOOKS_AT_ONCE = max(1, min(4, os.cpu_count() or 1))
#: The order the notebooks start in: the longest first (measured), so that the last to
#: finish is a short one.
START_ORDER = ("04_codegen.ipynb", "07_stability.ipynb", "06_sweeps.ipynb",
                "01_time_domain.ipynb", "08_calibration.ipynb", "03_frequency.ipynb",
                "05_compare.ipynb", *NOTEBOOKS)
#: Notebooks that show what the report computed before them (its ``derive.json``, named by
#: ``WORKBENCH_DERIVATIONS``): started once it is written.
AFTER_DERIVATIONS = ("02_derivations.ipynb",)


class NotebookRun:
    """The report's notebooks, executed :data:`NOTEBOOKS_AT_ONCE` at a time beside its
    other stages; :meth:`results` waits for all, interruptibly (the main thread waits in
    short steps, so that a signal reaches it; every kernel is killed when one arrives)."""

    def __init__(self, tmp: Path, short: bool) -> None:
        from concurrent.futures import ThreadPoolExecutor

        # Imported here, in the main thread, before any notebook thread: jupyter_client's
        # kernel-spec lookup imports IPython in the thread, and a module being imported is
        # visible half-initialised in sys.modules, where matplotlib's first figure (the
        # report's stages, in the main thread) looks for IPython's display hook: an
        # AttributeError under load.
        import IPython.paths  # noqa: F401
        _STOP.clear()
        self.tmp, self.short = tmp, short
        self.pool = ThreadPoolExecutor(NOTEBOOKS_AT_ONCE, thread_name_prefix="notebooks")
        self.futures: dict = {}

    def start(self, names) -> None:
        for name in names:
            if name not in self.futures:
                self.futures[name] = self.pool.submit(execute_notebook, name, self.tmp,
                                                      self.short, 600, True)

    def check(self) -> None:
        """Raise the error of a notebook that failed already (the report stops at once,
        not after its other stages)."""
        for future in self.futures.values():
            if future.done() and not future.cancelled() and future.exception() is not None:
                raise future.exception()

    def results(self, done_one) -> dict:
        """Every notebook's executed node, in :data:`NOTEBOOKS` order; ``done_one(name)``
        as each finishes. The first failure is raised (the others stopped first)."""
        from concurrent.futures import FIRST_COMPLETED, wait
        pending, out = set(self.futures.values()), {}
        names = {future: name for name, future in self.futures.items()}
        while pending:
            finished, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            for future in finished:
                out[names[future]] = future.result()  # a failure: raised here
                done_one(names[future])
        return {name: out[name] for name in NOTEBOOKS if name in out}

    def close(self) -> None:
        """Stop every kernel still running and wait for the threads (on any way out)."""
        for future in self.futures.values():
            future.cancel()
        if any(not f.done() for f in self.futures.values()):
            kill_running_kernels()
        self.pool.shutdown(wait=True, cancel_futures=True)
        _STOP.clear()
