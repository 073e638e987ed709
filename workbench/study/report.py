"""The verification report written by ``workbench reproduce``.

A report directory holds an ``index.html`` a reviewer reads top to bottom — what produced
it (version, git commit, date, interpreter and libraries, machine), the verdicts (the
symbolic checks of Eqs. 1-19, the claims of Section 3.1, Table 3's ordering) as badges,
Table 3 and the comparison of every controller as HTML tables, every figure (Fig. 3, Fig. 4
a-d, Fig. 5, the baselines) with its caption — then every notebook of :data:`NOTEBOOKS`
executed to HTML (titled, with a link back) and the data files: Table 3 (Markdown, CSV,
JSON), ``derive.json``, ``frequency.json``, ``compare.md``/``.json``. The tables are drawn
from the JSON documents, every key shown: a metric added later appears by itself.

It is built in a temporary sibling directory and moved into place only when complete: a
failed or interrupted run leaves the previous report (or nothing) behind, never half a
report, and files in the directory that the report did not write are kept
(:mod:`workbench.core.output_directory`).
"""

from __future__ import annotations

import asyncio
import contextlib
import html
import json
import os
import subprocess
import tempfile
import threading
import time
from importlib import resources
from pathlib import Path

from workbench.core.interruption import checkpoint
from workbench.core.json_output import dumps
from workbench.core.output_directory import building

__all__ = ["NOTEBOOKS", "SHORT_ENV", "compare_html", "execute_notebook", "kernel_environment",
           "kill_running_kernels", "notebook_path", "plain_math", "plain_reason",
           "run_notebook", "table3_html", "write_report"]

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
_START_ORDER = ("04_codegen.ipynb", "07_stability.ipynb", "06_sweeps.ipynb",
                "01_time_domain.ipynb", "08_calibration.ipynb", "03_frequency.ipynb",
                "05_compare.ipynb", *NOTEBOOKS)
#: Notebooks that show what the report computed before them (its ``derive.json``, named by
#: ``WORKBENCH_DERIVATIONS``): started once it is written.
_AFTER_DERIVATIONS = ("02_derivations.ipynb",)


class _NotebookRun:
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


# --- the report's pages ------------------------------------------------------------------

#: Badge class of each verdict word: derivations (holds, holds-if, fails, not-established),
#: claims checked on numbers (true, FALSE), constraints (ok, VIOLATED). Others are grey.
_BADGES = {"holds": "pass", "true": "pass", "ok": "pass", "holds-if": "cond",
           "fails": "fail", "false": "fail", "violated": "fail", "diverged": "fail",
           "not-established": "open"}
_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 72em; margin: 1.5em auto;
       padding: 0 1em; line-height: 1.45; color: #222; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.8em; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; vertical-align: top; }
th { background: #f2f2f2; text-align: left; } td.num { text-align: right;
     font-variant-numeric: tabular-nums; white-space: nowrap; }
table.wide { display: block; overflow-x: auto; }
.badge { display: inline-block; padding: 0 0.45em; border-radius: 0.6em; font-size: 0.85em;
         font-weight: 600; white-space: nowrap; color: #fff; background: #777; }
.badge.pass { background: #2e7d32; } .badge.cond { background: #1565c0; }
.badge.fail { background: #c62828; } .badge.open { background: #b26a00; }
.note { background: #fff4d6; border-left: 4px solid #b26a00; padding: 0.4em 0.8em; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; height: auto;
         border: 1px solid #ddd; } figcaption { font-size: 0.92em; color: #444; }
nav a { margin-right: 0.8em; } code { font-size: 0.92em; }
"""


def _badge(word: str) -> str:
    """A verdict word as a coloured badge (the word itself is the text: no colour only)."""
    kind = _BADGES.get(str(word).lower(), "other")
    return f'<span class="badge {kind}">{html.escape(str(word))}</span>'


_GREEK = {"theta": "θ", "lam": "λ", "lambda": "λ", "tau": "τ", "alpha": "α", "zeta": "ζ",
          "omega": "ω", "delta": "δ", "Delta": "Δ", "pi": "π"}
#: Suffixes of sympy names that are accents: ``thetadot`` θ̇, ``thetatilde`` θ̃, ``thetahat``
#: θ̂ (combining characters), also as a subscript (``thetahat_dot`` θ̂̇).
_ACCENTS = {"dot": "\u0307", "tilde": "\u0303", "hat": "\u0302"}
_RELATIONS = {"<=": "≤", ">=": "≥", "!=": "≠", "==": "=", "<": "&lt;", ">": "&gt;"}
_FUNCTIONS = {"Ne": "≠", "Eq": "=", "Le": "≤", "Ge": "≥", "Lt": "<", "Gt": ">"}
#: Functions of sympy's printed syntax with a form of their own (:func:`_special`).
_SPECIAL = ("Integral", "Min", "Max", "sqrt", "Abs", *_FUNCTIONS)
_TOKEN = (r"[A-Za-z_][A-Za-z0-9_]*|\d+(?:\.\d*)?(?:e[-+]?\d+)?|\*\*|<=|>=|!=|==|'[^']*'|\s+|.")


def _glyph(word: str) -> str | None:
    """``theta`` → θ, ``thetadot`` → θ̇, ``zdot`` → ż, ``Deltau`` → Δu, ``oo`` → ∞; ``None``
    for a name that is not one of these."""
    if word in _GREEK:
        return _GREEK[word]
    if word == "oo":
        return "∞"
    for suffix, mark in _ACCENTS.items():
        base = word[:-len(suffix)]
        if word.endswith(suffix) and base:
            # A Greek base (thetahat), or one letter with "dot" (zdot): not "that", "what".
            inner = _glyph(base) or (base if len(base) == 1 and suffix == "dot" else None)
            if inner:
                return inner + mark
    for greek in ("Delta", "delta"):  # Deltau = Δu (one letter after the Greek name)
        rest = word[len(greek):]
        if word.startswith(greek) and len(rest) == 1 and rest.isalpha():
            return _GREEK[greek] + rest
    return None


def _symbol(name: str) -> str:
    """``theta_max`` → θ<sub>max</sub>, ``k1`` → k<sub>1</sub>, ``thetahat_dot`` → θ̂̇,
    ``z_u_past`` → z<sub>u,past</sub> (HTML)."""
    import re
    base, _, sub = name.partition("_")
    if sub in _ACCENTS:
        base, sub = base + sub, ""
    if not sub and (m := re.fullmatch(r"([A-Za-z]+?)(\d+)", name)) and m[1] not in _GREEK:
        base, sub = m[1], m[2]
    text = html.escape(_glyph(base) or base)
    sub = ",".join(html.escape(_glyph(part) or part) for part in sub.split("_")) if sub else ""
    return f"<i>{text}</i>" + (f"<sub>{sub}</sub>" if sub else "")


def _matching(text: str, opening: int) -> int:
    """Index of the bracket closing the one at ``opening`` (``len(text)`` if none)."""
    depth = 0
    for i in range(opening, len(text)):
        if text[i] in "([":
            depth += 1
        elif text[i] in ")]":
            depth -= 1
            if depth == 0:
                return i
    return len(text)


def _arguments(text: str) -> list[str]:
    """The top-level comma-separated arguments of ``text``."""
    out, depth, start = [], 0, 0
    for i, char in enumerate(text):
        if char in "([":
            depth += 1
        elif char in ")]":
            depth -= 1
        if char == "," and depth == 0:
            out.append(text[start:i].strip())
            start = i + 1
    return [*out, text[start:].strip()]


def _special(name: str, args: list[str]) -> str:
    """A function of :data:`_SPECIAL` in plain notation."""
    r = _render
    if name == "Integral" and len(args) == 2 and args[1].startswith("("):
        var, *limits = _arguments(args[1][1:-1])
        bounds = (f"<sub>{r(limits[0])}</sub><sup>{r(limits[1])}</sup>"
                  if len(limits) == 2 else "")
        return f"∫{bounds} {r(args[0])} d{r(var)}"
    if name in _FUNCTIONS and len(args) == 2:
        return f"{r(args[0])} {_FUNCTIONS[name]} {r(args[1])}".replace(" <", " &lt;").replace(
            " >", " &gt;")
    if name == "sqrt" and len(args) == 1:
        return f"√({r(args[0])})"
    if name == "Abs" and len(args) == 1:
        return f"|{r(args[0])}|"
    return f"{name.lower()}(" + ", ".join(r(a) for a in args) + ")"  # Min, Max


def _render(text: str) -> str:
    """sympy's printed syntax as HTML in plain symbols (spaces kept as spaces)."""
    import re
    out = []
    tokens = re.findall(_TOKEN, text)
    i, at = 0, 0
    while i < len(tokens):
        token = tokens[i]
        if token in _SPECIAL and i + 1 < len(tokens) and tokens[i + 1] == "(":
            opening = at + len(token)
            close = _matching(text, opening)
            out.append(_special(token, _arguments(text[opening + 1:close])))
            consumed = text[at:close + 1]
            at = close + 1
            # Skip the tokens of the consumed text.
            while consumed:
                consumed = consumed[len(tokens[i]):]
                i += 1
            continue
        if token == "**" and i + 1 < len(tokens) and re.fullmatch(r"\w+", tokens[i + 1]):
            nxt = tokens[i + 1]
            out.append(f"<sup>{_symbol(nxt) if nxt[0].isalpha() else html.escape(nxt)}</sup>")
            at += len(token) + len(nxt)
            i += 2
            continue
        if token in ("And", "Or"):
            out.append(token.lower())
        elif token.startswith("'") and token.endswith("'") and len(token) > 1:
            out.append(_symbol(token[1:-1]) if re.fullmatch(r"[A-Za-z]\w*", token[1:-1])
                       else html.escape(token))
        elif re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", token):
            out.append(_symbol(token))
        elif token in _RELATIONS:
            out.append(_RELATIONS[token])
        elif token == "**":
            out.append("^")
        else:
            out.append({"*": "·", "-": "−"}.get(token, html.escape(token)))
        at += len(token)
        i += 1
    return "".join(out)


def plain_math(text: str | None) -> str:
    """A condition in sympy's printed syntax (``k1 >= 1/4 - 2*theta_max``, ``Ne(lam, 0)``,
    ``Eq(thetadot, 0)``) as HTML math in plain symbols (k₁ ≥ 1/4 − 2·θ_max, λ ≠ 0, θ̇ = 0).

    A tokenizer, not a parser: nothing is evaluated, and what it does not recognise is
    shown as written (escaped). Spaces become non-breaking (a condition stays on a line).
    """
    if not text:
        return ""
    return _render(str(text)).replace(" ", "&nbsp;").replace("&nbsp;&nbsp;", "&nbsp;")


# --- expressions inside the reasons ------------------------------------------------------

_BINARY_SPACED = (" + ", " - ", " >= ", " <= ", " != ", " == ", " < ", " > ")


def _identifier_at(text: str, i: int) -> int | None:
    import re
    m = re.compile(r"[A-Za-z][A-Za-z0-9_]*").match(text, i)
    if not m:
        return None
    end = m.end()
    if text[end:end + 1] == "-" and text[end + 1:end + 2].isalpha():
        return None  # a hyphenated word (sign-indefinite, eq14-alpha)
    return end


def _atom(text: str, i: int) -> int | None:
    """End of the operand of sympy's printed syntax starting at ``i``, or ``None``."""
    import re
    if i >= len(text):
        return None
    if text[i] in "([":
        end = _args_end(text, i + 1, ")" if text[i] == "(" else "]")
        return end
    if text[i] == "'":
        m = re.compile(r"'[A-Za-z]\w*'").match(text, i)
        return m.end() if m else None
    m = re.compile(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?").match(text, i)
    if m:
        return None if re.match(r"[A-Za-z_]", text[m.end():m.end() + 1]) else m.end()
    end = _identifier_at(text, i)
    if end is not None and text[end:end + 1] == "(":
        return _args_end(text, end + 1, ")")
    return end


def _args_end(text: str, i: int, closing: str) -> int | None:
    """After ``expr (", " expr)*`` and ``closing`` from ``i``, or ``None``."""
    while True:
        end = _expression(text, i)
        if end is None:
            return None
        if text.startswith(", ", end):
            i = end + 2
        elif text.startswith(",", end):
            i = end + 1
        elif text.startswith(closing, end):
            return end + 1
        else:
            return None


def _expression(text: str, i: int) -> int | None:
    """End of the longest expression of sympy's printed syntax starting at ``i`` (binary
    ``+ - < > <= >= == !=`` between single spaces, ``* / **`` without, unary ``-``)."""
    if text.startswith("-", i) and not text.startswith("- ", i):
        i += 1
    end = _atom(text, i)
    if end is None:
        return None
    while True:
        for op in ("**", "*", "/", *_BINARY_SPACED):
            if text.startswith(op, end):
                start = end + len(op)
                if text.startswith("-", start) and op in _BINARY_SPACED[2:]:
                    start += 1  # a negative right side of a relation
                following = _atom(text, start)
                if following is not None:
                    end = following
                    break
        else:
            return end


def _is_math(span: str) -> bool:
    """Whether an expression span is sympy syntax to render, not a plain word or number."""
    import re
    if re.search(r"\*|/|\[|[<>=]=|!=| [<>] ", span):
        return True
    for name in re.findall(r"[A-Za-z][A-Za-z0-9_]*", span):
        if name.startswith("eq") and name[2:3].isdigit():
            continue  # a check's id (eq11), not a symbol
        if "_" in name or _glyph(name) or re.fullmatch(r"[A-Za-z]\d+", name) \
                or (name in _SPECIAL and f"{name}(" in span):  # Eq(…), not "Eq. 12"
            return True
    return False


def plain_reason(text: str | None) -> str:
    """A verdict's reason (prose with expressions in sympy's printed syntax) as HTML: the
    prose escaped, each expression (``-e1**2*k1 + theta*J**2``, ``Integral(u(s), (s, t -
    tau, t))``, ``Min(-2, k1 - theta_max)``, ``['z_u', 'zdot_u']``, ``thetadot``) in
    plain symbols as :func:`plain_math` renders them.

    An expression is found by the layout sympy prints (binary ``+``/``-`` between single
    spaces, ``*``, ``/``, ``**`` without), starting at a word boundary; a check's id
    (``eq14-alpha``) and a hyphenated word are prose.
    """
    if not text:
        return ""
    text = _without_glossary(str(text))
    out, prose, i = [], [], 0

    def flush() -> None:
        words = html.escape("".join(prose))
        out.append(words.replace(" &lt;= ", " ≤ ").replace(" &gt;= ", " ≥ "))
        prose.clear()
    while i < len(text):
        # A word boundary: not inside a word, nor after the hyphen of one (eq14-alpha).
        boundary = i == 0 or not (text[i - 1].isalnum() or text[i - 1] in "_'"
                                  or (text[i - 1] == "-" and i > 1 and text[i - 2].isalnum()))
        end = _expression(text, i) if boundary and (text[i].isascii() and (
            text[i].isalnum() or text[i] in "-([")) else None
        if end is not None and end > i and _is_math(text[i:end]):
            flush()
            out.append(_render(text[i:end]))
            i = end
            continue
        prose.append(text[i])
        i += 1
    flush()
    return "".join(out)


def _without_glossary(text: str) -> str:
    """``(thetadot = θ̇, J = ∫u)`` → ``(J = ∫u)``: once the names are rendered, a gloss of
    a name by its own symbol would read θ̇ = θ̇."""
    import re

    def entry(m: re.Match) -> str:
        plain = re.sub(r"<[^>]+>", "", _symbol(m[2]))
        redundant = html.unescape(plain) == m[3].strip() and plain != m[2]
        return (m[1] if m[1] == "(" else "") if redundant else m[0]
    text = re.sub(r"(\(|, )([A-Za-z]\w*) = ([^,;()]+?)(?=, |; |\))", entry, text)
    text = re.sub(r"\((?:, |; )", "(", text)
    return re.sub(r" ?\(\)", "", text)


def _value(value, scale: float = 1.0) -> tuple[str, bool]:
    """A table cell of any JSON value: its HTML and whether it is a number."""
    if value is None:
        return "—", False
    if isinstance(value, bool):
        return _badge("ok" if value else "VIOLATED"), False
    if isinstance(value, int | float):
        return f"{value * scale:.4g}", True
    if isinstance(value, list | tuple):
        return html.escape(", ".join(f"{v:.4g}" if isinstance(v, float) else str(v)
                                     for v in value)), False
    if isinstance(value, dict):
        return html.escape("; ".join(f"{k} = {v}" for k, v in value.items())), False
    return html.escape(str(value)), False


def _html_table(head: list[str], rows: list[list[tuple[str, bool]]],
                wide: bool = False) -> str:
    """``head`` (HTML) and rows of (HTML, numeric) cells as an HTML table."""
    cells = "\n".join("<tr>" + "".join(f'<td class="num">{c}</td>' if num else f"<td>{c}</td>"
                                       for c, num in row) + "</tr>" for row in rows)
    heads = "".join(f"<th>{h}</th>" for h in head)
    thead = f"<thead><tr>{heads}</tr></thead>" if any(head) else ""
    return (f'<table{" class=wide" if wide else ""}>{thead}'
            f"<tbody>\n{cells}\n</tbody></table>")


def _flat(row: dict, skip=()) -> dict:
    """Nested dicts of a JSON row as one level: ``{"metrics": {"a": 1}}`` → ``{"a": 1}``
    (a name that would repeat keeps its parent: ``metrics.a``)."""
    out = {}
    for key, value in row.items():
        if key in skip:
            continue
        if isinstance(value, dict):
            for sub, v in _flat(value).items():
                plain = sub == key or (sub not in out and sub not in row)
                out[sub if plain else f"{key}.{sub}"] = v
        else:
            out[key] = value
    return out


def _columns(rows: list[dict]) -> list[str]:
    """Every key of ``rows`` in order of first appearance: unknown keys are shown too."""
    return list(dict.fromkeys(k for row in rows for k in row))


def _label(controller: str) -> str:
    from workbench.controllers.registry import CONTROLLERS
    return CONTROLLERS[controller].label if controller in CONTROLLERS else controller


def _road_label(road: str) -> str:
    from workbench.study.table3 import ROAD_LABELS
    return ROAD_LABELS.get(road, road)


def _generic_table(rows: list[dict], known: dict[str, tuple[str, float]]) -> str:
    """Rows of flat JSON dicts as a table: ``known`` keys with their header and scale, the
    others under their own names (a metric added later shows up by itself)."""
    names = {"controller": _label, "road": _road_label}
    head, body = [], []
    columns = _columns(rows)
    for key in columns:
        header, _ = known.get(key, (f"<code>{html.escape(key)}</code>", 1.0))
        head.append(header)
    for row in rows:
        cells = []
        for key in columns:
            value = row.get(key)
            if key in names and isinstance(value, str):
                cells.append((html.escape(names[key](value)), False))
            elif key == "gap_percent" and isinstance(value, float):
                cells.append((f"{value:+.1f}", True))
            else:
                cells.append(_value(value, known.get(key, ("", 1.0))[1]))
        body.append(cells)
    return _html_table(head, body, wide=len(columns) > 7)


def shipped_fit() -> dict | None:
    """The shipped result of ``workbench calibrate`` (``gain_fit.json``, its provenance
    inside), or None if the package has none."""
    import json
    from importlib import resources

    from workbench.study.gain_fit import CACHED_RESULT
    try:
        text = (resources.files("workbench.study") / CACHED_RESULT).read_text(encoding="utf-8")
        return json.loads(text)
    except (OSError, ValueError):
        return None


#: The label of the fitted column: what it is, and what it is not.
FIT_LABEL = "fit (not the paper's parameters)"


def _fit_note(fit: dict) -> str:
    """Where the fitted column comes from: the best point, its provenance, staleness."""
    from workbench.study.gain_fit import source_hash
    prov = fit.get("provenance", {})
    best = fit["best"]
    p = best["parameters"]
    shown = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                      for k, v in p.items())
    stale = prov.get("source_hash") != source_hash()
    commit = prov.get("git_commit") or "no git commit"
    if prov.get("git_dirty"):
        commit += " (with uncommitted changes)"
    return (
        f"<p>Fit columns: {html.escape(FIT_LABEL)} — the best point of the Table 2 inverse "
        "problem (<code>workbench calibrate</code>), a fit to the paper's four controlled "
        "cells, not the paper's parameters (Table 2 is missing); the workbench's defaults "
        f"stay the stand-ins. Parameters: {html.escape(shown)}; squared relative gap "
        f"{_value(best['objective'])[0]} (stand-ins {_value(fit['defaults']['objective'])[0]}); "
        f"{fit['evaluations']} parameter sets. Passive and the other laws do not depend on "
        "these parameters (—). Provenance of the shipped result: "
        f"<code>{html.escape(str(prov.get('command', 'unknown')))}</code>, workbench "
        f"{html.escape(str(prov.get('workbench_version', '?')))}, commit "
        f"{html.escape(commit)}, {html.escape(str(prov.get('date', '?')))}, source hash "
        f"<code>{html.escape(str(prov.get('source_hash', 'none'))[:12])}</code>"
        + (f" — {_badge('STALE')}: the calibrate and simulation sources changed since this "
           "fit was made (rerun <code>workbench calibrate --out</code>)" if stale else "")
        + ".</p>")


def table3_html(doc: dict, fit: dict | bool | None = None) -> str:
    """Table 3 (``Table3.as_dict()``) as HTML: the cells, the reductions, the findings.

    ``fit``: a ``calibrate`` result (default: the shipped one, :func:`shipped_fit`; False:
    none) — its best point's cells and gaps are two columns beside the stand-ins', labelled
    :data:`FIT_LABEL`, with the result's provenance under the table."""
    from workbench.study.table3 import COMFORT_KEYS
    known = {"controller": ("Controller", 1.0), "road": ("Road", 1.0),
             "paper": ("Paper: RMS z̈<sub>s</sub> [m/s²]", 1.0),
             "workbench": ("Workbench, stand-ins: RMS z̈<sub>s</sub> [m/s²]", 1.0),
             "gap_percent": ("Gap [%]", 1.0),
             "fit": (f"Workbench, {html.escape(FIT_LABEL)}: RMS z̈<sub>s</sub> [m/s²]", 1.0),
             "fit_gap_percent": (f"Gap of the {html.escape(FIT_LABEL)} [%]", 1.0),
             "paper_percent": ("Paper: reduction [%]", 1.0),
             "workbench_percent": ("Workbench: reduction [%]", 1.0),
             # The comfort metrics with their units, as the CLI and compare_html show them.
             **{k: (f"{html.escape(h)} [{html.escape(u)}]", 1.0)
                for k, (h, u) in COMFORT_KEYS.items()},
             **_COMFORT_HEADERS}
    fit = shipped_fit() if fit is None else (fit or None)
    rows = []
    for cell in doc["cells"]:
        row = _flat(cell)
        if fit is not None:
            key = f"{cell.get('controller')}/{cell.get('road')}"
            value = fit["best"]["table3"].get(key)
            gap = fit["best"].get("gaps_percent", fit["best"]["gaps"]).get(key)
            ordered = {}
            for k, v in row.items():
                ordered[k] = v
                if k == "gap_percent":
                    ordered["fit"] = value
                    ordered["fit_gap_percent"] = None if gap is None else round(gap, 1)
            ordered.setdefault("fit", value)
            ordered.setdefault("fit_gap_percent", None if gap is None else round(gap, 1))
            row = ordered
        rows.append(row)
    parts = [_generic_table(rows, known)]
    if fit is not None:
        parts.append(_fit_note(fit))
    if doc.get("reductions"):
        parts += ["<p>Reduction against passive, 100·(passive − controlled)/passive:</p>",
                  _generic_table([_flat(r) for r in doc["reductions"]], known)]
    return "\n".join(parts)


#: Headers of the comfort label and of ISO 2631-1's test of the basic method (6.3.3).
_COMFORT_HEADERS = {
    "comfort": ("comfort (ISO 2631-1 Annex C)", 1.0),
    "basic_method_sufficient": ("weighted RMS rates it (ISO 2631-1 6.3.3)", 1.0),
    "mtvv_ratio": ("MTVV/a<sub>w</sub> [1] (limit 1.5)", 1.0),
    "vdv_ratio": ("VDV/(a<sub>w</sub>·T<sup>¼</sup>) [1] (limit 1.75)", 1.0)}


def _comfort_check_cells(check: dict | None) -> dict:
    """A row's ``comfort_check`` as cells: the verdict in words (a bool would show as the
    constraints' ok/VIOLATED), the two ratios as numbers."""
    if not check:
        return {}
    sufficient = check.get("basic_method_sufficient")
    words = {True: "yes", False: "no: transient, band withheld", None: None}
    return {"basic_method_sufficient": words.get(sufficient, sufficient),
            **{k: v for k, v in check.items() if k != "basic_method_sufficient"}}


def compare_html(doc: dict) -> str:
    """The comparison (``Comparison.as_dict()``) as HTML: every (controller, road) row with
    every metric it carries, the constraints of Eq. 4, and the delay margins."""
    from workbench.study.compare import METRICS, UNIT_SCALE
    from workbench.study.table3 import COMFORT_KEYS
    known = {"controller": ("Controller", 1.0), "road": ("Road", 1.0),
             **{k: (f"{html.escape(h)} [{html.escape(u)}]", UNIT_SCALE.get(u, 1.0))
                for k, (h, u) in {**METRICS, **COMFORT_KEYS}.items()},
             "tire_load": ("Eq. 4a tyre load", 1.0),
             "suspension_travel": ("Eq. 4b travel", 1.0),
             **_COMFORT_HEADERS}
    rows = []
    for c in doc["controllers"]:
        for road in doc["roads"]:
            row = c["roads"][road]
            flat = {"controller": c["controller"], "road": road, **row.get("metrics", {}),
                    **row.get("constraints", {}),
                    **_flat(row, skip=("metrics", "constraints", "parameters",
                                       "diverged_at", "comfort_check")),
                    **_comfort_check_cells(row.get("comfort_check"))}
            if not flat.get("diverged"):
                flat.pop("diverged", None)
            rows.append(flat)
    margin_known = {"controller": ("Controller", 1.0), "delay_margin": ("delay margin [s]", 1.0),
                    "crossing_frequency": ("at [rad/s]", 1.0),
                    "stable_below": ("no failure found below [s]", 1.0),
                    "method": ("method", 1.0), "reason": ("reason", 1.0),
                    "why_simulated": ("why simulated", 1.0)}
    margins = [{"controller": c["controller"],
                **_flat({k: v for k, v in c.items() if k not in ("controller", "label", "roads")})}
               for c in doc["controllers"]]
    return "\n".join([_generic_table(rows, known),
                      f"<p>Delay margins (τ = {doc.get('tau', 0.01):g} s in the runs above; "
                      "margins of a controller that knows the delay):</p>",
                      _generic_table(margins, margin_known)])


def _notebook_html(notebook, title: str) -> str:
    """The executed notebook as a page titled ``title`` with a link back to the index."""
    import logging

    from nbconvert import HTMLExporter

    # nbconvert's lab template writes no alt text for output images, puts a placeholder
    # in and warns once per notebook; the alt text is set below instead, so exactly that
    # message is dropped while the page is exported.
    def alt_warning(record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Alternative text is missing")

    exporter = HTMLExporter()
    exporter.log.addFilter(alt_warning)
    try:
        body, _ = exporter.from_notebook_node(notebook, resources={"metadata": {"name": title}})
    finally:
        exporter.log.removeFilter(alt_warning)
    parts = body.split('alt="No description has been provided for this image"')
    body = parts[0] + "".join(f'alt="Figure {i} of the notebook: {html.escape(title)}"{rest}'
                              for i, rest in enumerate(parts[1:], 1))
    back = ('<nav style="font-family: sans-serif; margin: 0.6em 1em;">'
            '<a href="index.html">← Verification report (index)</a></nav>')
    at = body.find("<main>")
    at = at + len("<main>") if at >= 0 else body.find(">", body.find("<body")) + 1
    end = body.rfind("</main>")
    end = end if end >= 0 else body.rfind("</body>")
    return body[:at] + back + body[at:end] + back + body[end:]


def _git_commit(root: Path | None = None) -> str:
    """The commit of the source tree this workbench runs from, or why there is none
    (:func:`workbench.core.provenance.git_state`).

    The commit alone names the sources only if nothing differs from it: a tracked file
    changed anywhere, or an untracked, not ignored file under
    :data:`~workbench.core.provenance.SOURCE_DIRS`, is named in the text with the SHA-256
    of the source tree as it is (:func:`_source_digest`).
    """
    from workbench.core.provenance import SOURCE_DIRS, git_state
    state = git_state(root)
    if state is None:
        return "not a git checkout"
    notes = []
    if state.changed:
        n = len(state.changed)
        notes.append(f"{n} tracked file{'s' * (n != 1)} changed")
    if state.untracked:
        n = len(state.untracked)
        notes.append(f"{n} untracked file{'s' * (n != 1)} in "
                     + ", ".join(f"{d}/" for d in SOURCE_DIRS))
    if not notes:
        return state.commit
    return (f"{state.commit} plus uncommitted changes ({'; '.join(notes)}): the commit alone "
            "does not reproduce this report; source tree SHA-256 "
            f"{_source_digest(state.root, list(state.files))}")


def _source_digest(root: Path, files: list[str]) -> str:
    """SHA-256 over ``files`` (paths relative to ``root``, sorted) as they are on disk:
    each path, a NUL, the SHA-256 of its bytes (a deleted file: ``deleted``)."""
    import hashlib
    digest = hashlib.sha256()
    for name in sorted(set(files)):
        path = root / name
        content = (hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file()
                   else "deleted")
        digest.update(f"{name}\0{content}\n".encode())
    return digest.hexdigest()


def _version() -> str:
    from workbench.core.provenance import version
    return version()


#: Libraries named in the report's provenance (distribution names).
LIBRARIES = ("numpy", "scipy", "sympy", "casadi", "control", "matplotlib", "xarray", "dask",
             "nbclient", "nbconvert", "ipykernel")


def provenance(short: bool, seconds: float) -> dict[str, str]:
    """What produced the report: version, commit, date, mode, interpreter, libraries,
    machine and run time, as ``{label: text}``."""
    import datetime
    import platform
    from importlib.metadata import PackageNotFoundError, version

    def lib(name):
        try:
            return f"{name} {version(name)}"
        except PackageNotFoundError:
            return f"{name} (not installed)"

    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return {
        "workbench": _version(),
        "git commit": _git_commit(),
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "mode": ("short (2 s horizons, coarse grids: for tests; the numbers are not the "
                 "study's)" if short else "full"),
        "Python": f"{platform.python_implementation()} {platform.python_version()}",
        "libraries": ", ".join(lib(n) for n in LIBRARIES),
        "machine": f"{platform.system()} {platform.release()} {platform.machine()}, {cpu}, "
                   f"{os.cpu_count()} logical CPUs",
        "run time": f"{seconds:.1f} s",
    }


def _counts(words: list[str]) -> str:
    counts: dict[str, int] = {}
    for w in words:
        counts[w] = counts.get(w, 0) + 1
    return " ".join(f"{n} {_badge(w)}" for w, n in counts.items())


def _index_html(sections: dict) -> str:
    """The front page: provenance, verdicts, tables, figures, notebooks, files."""
    e = html.escape
    prov = _html_table(["", ""], [[(f"<b>{e(k)}</b>", False), (e(v), False)]
                                  for k, v in sections["provenance"].items()])
    derived = sections["derived"]["checks"]
    findings = sections["frequency"]["findings"]
    orderings = sections["table3"]["orderings"]  # Table3.orderings(): decided there once
    checks = _html_table(
        ["id", "Eq.", "verdict", "condition", "reason"],
        [[(f"<code>{e(c['id'])}</code>", False), (e(", ".join(c["equations"])), False),
          (_badge(c["verdict"]), False), (plain_math(c.get("condition")), False),
          (plain_reason(c.get("detail")), False)] for c in derived])
    claims = _html_table(
        ["controller", "claim of Section 3.1", "verdict", "numbers (exact responses)"],
        [[(e(_label(f["controller"])), False), (e(f["claim"]), False),
          (_badge("true" if f["holds"] else "FALSE"), False), (e(f["detail"]), False)]
         for f in findings])
    margins = _html_table(
        ["controller", "delay margin [s]", "crossing [rad/s]"],
        [[(e(_label(n)), False), _value(m["delay_margin"]), _value(m["crossing_frequency"])]
         for n, m in sections["frequency"]["margins"].items()])
    table3_findings = "\n".join(
        f"<li>{_badge(orderings.get(road, 'other'))} {e(text)}</li>"
        for road, text in zip(orderings, sections["table3"]["findings"], strict=False))
    baseline_findings = "\n".join(f"<li>{e(f)}</li>" for f in sections["compare_findings"])
    figures = "\n".join(
        f'<figure id="{e(Path(f).stem)}"><a href="{e(f)}"><img src="{e(f)}" alt="{e(cap)}">'
        f"</a><figcaption><b>{e(title)}</b> {e(cap)}</figcaption></figure>"
        for f, title, cap in sections["figures"])
    notebooks = "\n".join(f'<li><a href="{e(f)}">{e(t)}</a></li>'
                          for f, t in sections["notebooks"])
    files = _html_table(["file", "contents", "size"],
                        [[(f'<a href="{e(f)}">{e(f)}</a>', False), (e(what), False),
                          (f"{size / 1024:.1f} KiB", True)]
                         for f, what, size in sections["files"]])
    short = sections["short"]
    banner = ('<p class="note"><b>Short mode.</b> 2 s horizons and coarse grids, for the '
              "tests: the numbers below are not the paper's scenarios. Run <code>workbench "
              "reproduce</code> without <code>--short</code> for the study.</p>"
              if short else "")
    words = [c["verdict"] for c in derived]
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Verification report: Yao et al. 2019, recomputed by the suspension workbench</title>
<style>{_STYLE}</style>
</head><body>
<h1>Verification report: adaptive suspension control with time-delay compensation</h1>
<p>Yao J., Zhang M., Zhao Z., Li X., "Adaptive control of a nonlinear suspension with
time-delay compensation", <i>Journal of Vibroengineering</i> 21(3), 2019 — every number and
figure below recomputed by the suspension workbench; the paper's values appear only as
the reference they are compared with.</p>
{banner}
<nav><a href="#verdicts">Verdicts</a><a href="#table3">Table 3</a>
<a href="#compare">Baselines</a><a href="#figures">Figures</a>
<a href="#notebooks">Notebooks</a><a href="#files">Data files</a></nav>
<h2 id="provenance">What produced this report</h2>
{prov}
<h2 id="verdicts">Verdicts</h2>
<ul>
<li>Symbolic verification of Section 2 (Eqs. 1–19), {len(derived)} checks: {_counts(words)}</li>
<li>Claims of Section 3.1 on the frequency responses, {len(findings)} claims:
{_counts(["true" if f["holds"] else "FALSE" for f in findings])}</li>
<li>Table 3, the paper's ordering (with compensation &lt; without &lt; passive):
{_counts(list(orderings.values()))}</li>
</ul>
<h3>Table 3: the ordering</h3>
<ul>
{table3_findings}
</ul>
<h3>Symbolic verification (Eqs. 1–19)</h3>
<p>holds: proven for all admissible values; holds-if: under the stated condition;
fails: false; not-established: does not follow from what precedes it. The statements in
LaTeX: <a href="02_derivations.html">the derivations notebook</a>; as JSON:
<a href="derive.json">derive.json</a>.</p>
{checks}
<h3>Section 3.1: the frequency-domain claims</h3>
<p>Loops linearised at rest (θ̂ frozen at θ̂(0), adaptation off), exact delay; "similar"
read as within ±3 dB.</p>
{claims}
<h3>Delay margins</h3>
<p>Exact: imaginary-axis crossings of the characteristic function of the loop linearised
at rest; τ is both the actuator delay and the compensation window.</p>
{margins}
<h3>Baselines</h3>
<ul>
{baseline_findings}
</ul>
<h2 id="table3">Table 3: RMS sprung-mass acceleration</h2>
{table3_html(sections["table3"])}
<h2 id="compare">Every controller compared</h2>
<p>The paper's three cases, skyhook, LQR and LQR with a state predictor on the paper's
car with τ = 0.01 s (<code>workbench compare</code>); mm for travel, N for tyre load.</p>
{compare_html(sections["compare"])}
<h2 id="figures">Figures</h2>
{figures}
<h2 id="notebooks">Executed notebooks</h2>
<p>Every step with its code and output, executed for this report.</p>
<ul>
{notebooks}
</ul>
<h2 id="files">Data files</h2>
{files}
</body></html>
"""


def _frequency_outputs(tmp: Path, sections: dict, short: bool) -> None:
    """Fig. 3 and Fig. 5 as PNG, the delay margins and the Section 3.1 findings as JSON."""
    import matplotlib.pyplot as plt

    from workbench.lti.margins import delay_margin
    from workbench.study.figures import fig3, fig5, response_phases
    from workbench.study.frequency_study import (
        fig3_data,
        fig5_data,
        paper_loops,
        section31_findings,
    )

    data = fig3_data()
    loops = paper_loops()
    findings = section31_findings(data)
    margins = {name: {k: m[k] for k in ("delay_margin", "crossing_frequency", "reason")}
               for name, loop in loops.items() if not loop.is_passive
               for m in [delay_margin(loop)]}
    frequency = {"pade_order": data["pade_order"], "findings": findings, "margins": margins}
    (tmp / "frequency.json").write_text(dumps(frequency, indent=2))
    psd = fig5_data(duration=20.0 if short else None)
    for name, fig in (("fig3.png", fig3(data, response_phases(loops, data["omega"]))),
                      ("fig5.png", fig5(psd))):
        fig.savefig(tmp / name, dpi=110)
        plt.close(fig)
    sections["frequency"] = frequency
    sections["figures"] += [
        ("fig3.png", "Fig. 3.", "Frequency responses per metre of road displacement of the "
         "three cases, linearised at rest (θ̂ frozen at θ̂(0)): magnitude (solid: exact "
         f"delay, dashed: Padé order {data['pade_order']}) and exact phase; dotted: the "
         "paper's band edges at 20 and 80 rad/s."),
        ("fig5.png", "Fig. 5.", f"PSD of the sprung-mass acceleration on the C road, "
         f"{psd['duration']:g} s simulated ({psd['backend']} backend, Welch), beside the "
         f"linear prediction |H|²·G_q, over the road's frequency band; Welch segments of "
         f"{psd['nperseg']} samples (Δf = {psd['df_hz']:.2g} Hz), the simulated PSD drawn "
         f"from 3Δf = {psd['resolved_hz']:.2g} Hz (below: shaded, not resolved).")]
    sections["files"].append(("frequency.json", "Section 3.1 findings, delay margins (JSON)"))


def _baseline_outputs(tmp: Path, sections: dict, short: bool) -> None:
    """Every controller compared (:mod:`workbench.study.compare`): table and figure."""
    import matplotlib.pyplot as plt

    from workbench.study.compare import compare
    comparison = compare(short=short)
    (tmp / "compare.md").write_text(comparison.to_markdown())
    (tmp / "compare.json").write_text(comparison.to_json())
    fig = comparison.figure()
    fig.savefig(tmp / "compare.png", dpi=110)
    plt.close(fig)
    sections["compare"] = comparison.as_dict()
    sections["compare_findings"] = comparison.findings()
    sections["figures"].append(
        ("compare.png", "Baselines.", "Every controller on the bump and the C road: RMS "
         "sprung acceleration, RMS suspension travel, largest dynamic tyre load against "
         "Eq. 4a's limit, and the delay margins (hatched: simulated estimates)."))
    sections["files"] += [("compare.md", "Every controller compared (Markdown)"),
                          ("compare.json", "Every controller compared (JSON)")]


def write_report(out: Path, short: bool = False, progress: bool = True) -> Path:
    """Run every study and write the report directory ``out``; return its ``index.html``.

    Parameters
    ----------
    out : pathlib.Path
        Report directory; replaced as a whole if it exists.
    short : bool
        Short horizons (2 s bump, 2 s C road): for tests, not Table 3's numbers.
    progress : bool
        Progress bar on stderr.
    """
    from tqdm import tqdm

    from workbench.core.extras import require
    for extra in ("report", "sweep", "certify"):  # every study of the report runs
        require(extra, "the report (reproduce)")
    started = time.perf_counter()
    out = Path(out).resolve()
    stages = ["Table 3", "Fig. 4", "derivations", "frequency", "baselines", *NOTEBOOKS,
              "index"]
    bar = tqdm(total=len(stages), desc="reproduce", unit="step", disable=not progress)
    sections: dict = {"short": short, "figures": [], "notebooks": [], "files": []}
    running: list = []  # the notebooks' run, once started
    try:
        # building: a failure (a full disk too: "out: cannot write ...") or an interrupt
        # removes the sibling it yields and leaves out as it was.
        with building(out, ("index.html", "table3.md", "table3.csv", "table3.json")) as tmp:
            try:
                _write_report(tmp, sections, short, started, bar, running)
            finally:  # the kernels stop before their directory goes
                for notebooks in running:
                    notebooks.close()
    finally:
        bar.close()
    return out / "index.html"


def _write_report(tmp: Path, sections: dict, short: bool, started: float, bar,
                  running: list) -> None:
    """Every stage of :func:`write_report` into the directory ``tmp`` (the notebooks' run
    appended to ``running`` for the caller to close)."""
    with kernel_environment(short, WORKBENCH_DERIVATIONS=str(tmp / "derive.json")):
        # The notebooks run in kernels of their own, beside the stages below.
        notebooks = _NotebookRun(tmp, short)
        running.append(notebooks)
        notebooks.start(n for n in _START_ORDER if n not in _AFTER_DERIVATIONS)
        _report_stages(tmp, sections, short, bar, notebooks)
        executed = notebooks.results(lambda name: bar.update())
    for name, node in executed.items():
        html_name = name.replace(".ipynb", ".html")
        (tmp / html_name).write_text(_notebook_html(node, NOTEBOOKS[name]))
        sections["notebooks"].append((html_name, NOTEBOOKS[name]))
    checkpoint()

    bar.set_postfix_str("index")
    sections["files"] = [(f, what, (tmp / f).stat().st_size)
                         for f, what in sections["files"]]
    sections["provenance"] = provenance(short, time.perf_counter() - started)
    (tmp / "index.html").write_text(_index_html(sections))
    bar.update()
    checkpoint()


def _report_stages(tmp: Path, sections: dict, short: bool, bar, notebooks) -> None:
    """The report's own stages (in this process): Table 3, Fig. 4, the derivations (then
    the notebooks that show them start), the frequency domain, the baselines."""
    from workbench.study.compare import default_backend
    from workbench.study.figures import FIG4_PANELS, fig4_panel
    from workbench.study.table3 import compute_table3

    bar.set_postfix_str("Table 3 (6 simulations)")
    kwargs = {"iso_duration": 2.0, "bump_duration": 2.0} if short else {}
    # The compiled backend where there is a compiler: the same numbers as the python
    # reference to ~1e-14 (tests/test_backends.py), a fraction of the time.
    table = compute_table3(**kwargs, backend=default_backend())
    (tmp / "table3.md").write_text(table.to_markdown())
    (tmp / "table3.csv").write_text(table.to_csv())
    (tmp / "table3.json").write_text(dumps(table.as_dict(), indent=2))
    sections["table3"] = json.loads((tmp / "table3.json").read_text())
    sections["files"] += [("table3.md", "Table 3 (Markdown)"),
                          ("table3.csv", "Table 3 (CSV)"), ("table3.json", "Table 3 (JSON)")]
    bar.update()
    checkpoint()
    notebooks.check()

    bar.set_postfix_str("Fig. 4")
    import matplotlib.pyplot as plt
    for panel, (road, _, title) in FIG4_PANELS.items():
        fig = fig4_panel(table.results, panel, (0.5, 3.0) if road == "bump" else None)
        fig.savefig(tmp / f"fig4{panel}.png", dpi=120)
        plt.close(fig)
        zoomed = "" if road == "bump" else ", and a zoomed window around its largest excursion"
        sections["figures"].append(
            (f"fig4{panel}.png", f"Fig. 4{panel}.", f"{title[3:]}: the three cases "
             f"(legend: RMS over the whole run{zoomed})."))
    bar.update()
    checkpoint()
    notebooks.check()

    bar.set_postfix_str("symbolic verification")
    import derivations
    derived = derivations.run()
    (tmp / "derive.json").write_text(dumps(derived, indent=2))
    sections["derived"] = derived
    sections["files"].append(("derive.json", "Symbolic verification: verdicts (JSON)"))
    notebooks.start(_AFTER_DERIVATIONS)
    bar.update()
    checkpoint()
    notebooks.check()

    bar.set_postfix_str("frequency domain")
    _frequency_outputs(tmp, sections, short)
    bar.update()
    checkpoint()
    notebooks.check()

    bar.set_postfix_str("baselines")
    _baseline_outputs(tmp, sections, short)
    bar.update()
    checkpoint()
    notebooks.check()
    bar.set_postfix_str("notebooks")
