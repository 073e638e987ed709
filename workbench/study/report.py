"""The verification report written by ``workbench reproduce``.

A report directory holds Table 3 (Markdown, CSV, JSON), Fig. 4 a-d (PNG), the verdicts of
the symbolic verification (``derive.json``), every notebook of ``notebooks/`` executed to
HTML, and an ``index.html`` linking all of it. It is built in
a temporary sibling directory and moved into place only when complete: a failed or
interrupted run leaves the previous report (or nothing) behind, never half a report, and
files in the directory that the report did not write are kept
(:mod:`workbench.core.output_directory`).
"""

from __future__ import annotations

import asyncio
import contextlib
import html
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
from importlib import resources
from pathlib import Path

from workbench.core.interruption import checkpoint
from workbench.core.json_output import dumps
from workbench.core.output_directory import new_sibling, replace_directory

__all__ = ["NOTEBOOKS", "SHORT_ENV", "execute_notebook", "notebook_path", "write_report"]

#: Notebooks of the report, in order, with their titles.
NOTEBOOKS = {"01_time_domain.ipynb": "Time domain: Table 3 and Fig. 4",
             "02_derivations.ipynb": "Symbolic verification of Eqs. 1-19",
             "03_frequency.ipynb": "Frequency domain: Fig. 3, Padé, delay margins, Fig. 5",
             "04_codegen.ipynb": "C code generation: verification and speed",
             "05_compare.ipynb": "Baselines: every controller compared",
             "06_sweeps.ipynb": "Sweeps: load × delay robustness maps, Monte Carlo over "
                                "road seeds"}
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


def execute_notebook(name: str, workdir: Path, short: bool = False, timeout: int = 600):
    """Execute a notebook with nbclient (errors stop it) and return the executed node.

    The kernel is this interpreter (``sys.executable``), through a kernel spec made for the
    run: a ``python3`` kernel spec elsewhere on the machine (another environment) must not
    execute the report.
    """
    import sys

    import nbformat
    from nbclient import NotebookClient

    notebook = nbformat.read(notebook_path(name), as_version=4)
    with tempfile.TemporaryDirectory() as specs:
        spec = Path(specs) / "kernels" / "workbench-python"
        spec.mkdir(parents=True)
        (spec / "kernel.json").write_text(json.dumps({
            "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
            "display_name": "workbench", "language": "python"}))
        path = os.pathsep.join([specs, os.environ.get("JUPYTER_PATH", "")]).rstrip(os.pathsep)
        with _environment(**{SHORT_ENV: "1" if short else "0", "JUPYTER_PATH": path}):
            client = NotebookClient(notebook, timeout=timeout, kernel_name="workbench-python",
                                    resources={"metadata": {"path": str(workdir)}})
            _execute_interruptibly(client)
    return notebook


def _execute_interruptibly(client) -> None:
    """``client.execute()`` in a worker thread, the main thread waiting for it.

    nbclient installs SIGINT/SIGTERM handlers of its own on the event loop when it runs in
    the main thread; they kill the kernel, make nbclient's clean-up fail with an
    AssertionError, and afterwards leave SIGTERM at its default (kill without clean-up).
    In a worker thread it installs none: a signal reaches the command's own handler in the
    main thread (:mod:`workbench.core.interruption`), which stops the kernel and lets the
    interrupt end the command cleanly.
    """
    errors: list[BaseException] = []

    def work() -> None:
        try:
            # The kernel process's own stdout/stderr carry only its log (transport
            # notices, and after an interrupt the tracebacks of its closing sockets);
            # cell output and errors reach us through the protocol (CellExecutionError).
            # asyncio.run: a loop of the thread's own, closed at the end (nbclient's
            # synchronous wrapper would leave one open per thread).
            asyncio.run(client.async_execute(stdout=subprocess.DEVNULL,
                                             stderr=subprocess.DEVNULL))
        except BaseException as exc:  # handed to the main thread
            errors.append(exc)

    worker = threading.Thread(target=work, name="notebook", daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(0.1)
    except BaseException:
        process = getattr(getattr(client.km, "provisioner", None), "process", None)
        if process is not None and process.poll() is None:
            process.kill()  # the worker then ends with DeadKernelError
        worker.join(30)
        raise
    if errors:
        raise errors[0]


def _notebook_html(notebook) -> str:
    from nbconvert import HTMLExporter
    body, _ = HTMLExporter().from_notebook_node(notebook)
    return body


def _index_html(entries: list[tuple[str, str]], findings: list[str], seconds: float) -> str:
    items = "\n".join(f'<li><a href="{html.escape(href)}">{html.escape(title)}</a></li>'
                      for href, title in entries)
    found = "\n".join(f"<li>{html.escape(f)}</li>" for f in findings)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>Suspension workbench: verification report</title>
<style>body {{ font-family: sans-serif; max-width: 52em; margin: 2em auto; }}</style>
</head><body>
<h1>Verification report</h1>
<p>Yao et al., "Adaptive control of a nonlinear suspension with time-delay compensation",
J. Vibroengineering 21(3), 2019 — recomputed by the suspension workbench.</p>
<h2>Findings</h2>
<ul>
{found}
</ul>
<h2>Contents</h2>
<ul>
{items}
</ul>
<p>Generated in {seconds:.1f} s.</p>
</body></html>
"""


def _frequency_outputs(tmp: Path, entries: list, short: bool) -> list[str]:
    """Fig. 3 and Fig. 5 as PNG, the delay margins and the Section 3.1 findings as JSON."""
    import matplotlib.pyplot as plt

    from workbench.lti.margins import delay_margin
    from workbench.study.figures import fig3, fig5
    from workbench.study.frequency_study import (
        fig3_data,
        fig5_data,
        paper_loops,
        section31_findings,
    )

    data = fig3_data()
    findings = section31_findings(data)
    margins = {name: {k: m[k] for k in ("delay_margin", "crossing_frequency", "reason")}
               for name, loop in paper_loops().items() if not loop.is_passive
               for m in [delay_margin(loop)]}
    (tmp / "frequency.json").write_text(dumps(
        {"pade_order": data["pade_order"], "findings": findings, "margins": margins},
        indent=2))
    for name, fig in (("fig3.png", fig3(data)),
                      ("fig5.png", fig5(fig5_data(duration=20.0 if short else None)))):
        fig.savefig(tmp / name, dpi=110)
        plt.close(fig)
    entries += [("fig3.png", "Fig. 3: frequency responses (exact and Padé)"),
                ("fig5.png", "Fig. 5: PSD of sprung-mass acceleration, C road"),
                ("frequency.json", "Frequency domain: Section 3.1 findings, delay margins "
                                   "(JSON)")]
    lines = [f"Section 3.1, {f['controller']}: {f['claim']}: "
             f"{'true' if f['holds'] else 'FALSE'} ({f['detail']})" for f in findings]
    lines += [f"Delay margin, {name}: {m['delay_margin']:.4g} s at "
              f"{m['crossing_frequency']:.4g} rad/s" if m["delay_margin"] is not None
              else f"Delay margin, {name}: none ({m['reason']})" for name, m in margins.items()]
    return lines


def _baseline_outputs(tmp: Path, entries: list, short: bool) -> list[str]:
    """Every controller compared (:mod:`workbench.study.compare`): table and figure."""
    import matplotlib.pyplot as plt

    from workbench.study.compare import compare
    comparison = compare(short=short)
    (tmp / "compare.md").write_text(comparison.to_markdown())
    (tmp / "compare.json").write_text(comparison.to_json())
    fig = comparison.figure()
    fig.savefig(tmp / "compare.png", dpi=110)
    plt.close(fig)
    entries += [("compare.png", "Baselines: every controller on the bump and the C road"),
                ("compare.md", "Baselines: the table (Markdown)"),
                ("compare.json", "Baselines: the table (JSON)")]
    return [f"Baselines, {f}" for f in comparison.findings()]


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

    from workbench.study.figures import FIG4_PANELS, fig4_panel
    from workbench.study.table3 import compute_table3

    started = time.perf_counter()
    out = Path(out).resolve()
    stages = ["Table 3", "Fig. 4", "derivations", "frequency", "baselines", *NOTEBOOKS,
              "index"]
    bar = tqdm(total=len(stages), desc="reproduce", unit="step", disable=not progress)
    tmp = new_sibling(out, ("index.html", "table3.md", "table3.csv", "table3.json"))
    try:
        bar.set_postfix_str("Table 3 (6 simulations)")
        kwargs = {"iso_duration": 2.0, "bump_duration": 2.0} if short else {}
        table = compute_table3(**kwargs)
        (tmp / "table3.md").write_text(table.to_markdown())
        (tmp / "table3.csv").write_text(table.to_csv())
        (tmp / "table3.json").write_text(dumps(table.as_dict(), indent=2))
        bar.update()
        checkpoint()

        bar.set_postfix_str("Fig. 4")
        import matplotlib.pyplot as plt
        entries = [("table3.md", "Table 3 (Markdown)"), ("table3.csv", "Table 3 (CSV)"),
                   ("table3.json", "Table 3 (JSON)")]
        for panel, (_, _, title) in FIG4_PANELS.items():
            road = FIG4_PANELS[panel][0]
            fig = fig4_panel(table.results, panel, (0.5, 3.0) if road == "bump" else None)
            fig.savefig(tmp / f"fig4{panel}.png", dpi=120)
            plt.close(fig)
            entries.append((f"fig4{panel}.png", f"Fig. 4{title[1:]}"))
        bar.update()
        checkpoint()

        bar.set_postfix_str("symbolic verification")
        import derivations
        derived = derivations.run()
        (tmp / "derive.json").write_text(dumps(derived, indent=2))
        entries.append(("derive.json", "Symbolic verification: verdicts (JSON)"))
        bar.update()
        checkpoint()

        bar.set_postfix_str("frequency domain")
        frequency_findings = _frequency_outputs(tmp, entries, short)
        bar.update()
        checkpoint()

        bar.set_postfix_str("baselines")
        baseline_findings = _baseline_outputs(tmp, entries, short)
        bar.update()
        checkpoint()

        for name, title in NOTEBOOKS.items():
            bar.set_postfix_str(f"notebook {name}")
            executed = execute_notebook(name, tmp, short=short)
            html_name = name.replace(".ipynb", ".html")
            (tmp / html_name).write_text(_notebook_html(executed))
            entries.insert(list(NOTEBOOKS).index(name), (html_name, title))
            bar.update()
            checkpoint()

        bar.set_postfix_str("index")
        index = tmp / "index.html"
        verdicts = [f"Eq. {', '.join(c['equations'])} ({c['id']}): {c['verdict']}"
                    + (f" if {c['condition']}" if c["condition"] else "")
                    for c in derived["checks"]]
        index.write_text(_index_html(entries, table.findings() + verdicts + frequency_findings
                                     + baseline_findings, time.perf_counter() - started))
        bar.update()
        checkpoint()
        replace_directory(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        bar.close()
    return out / "index.html"
