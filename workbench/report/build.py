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

import contextlib
import json
import os
import time
from pathlib import Path

from workbench.core.interruption import checkpoint
from workbench.core.json_output import dumps
from workbench.core.output_directory import building
from workbench.core.provenance import commit_description, version
from workbench.report.notebook_run import (
    AFTER_DERIVATIONS,
    NOTEBOOKS,
    START_ORDER,
    NotebookRun,
    kernel_environment,
)
from workbench.report.pages import index_html, notebook_html

__all__ = ["LIBRARIES", "provenance", "write_report"]


#: Libraries named in the report's provenance (distribution names).
LIBRARIES = ("numpy", "scipy", "sympy", "casadi", "control", "matplotlib", "xarray", "dask",
             "nbclient", "nbconvert", "ipykernel")


def provenance(short: bool, seconds: float) -> dict[str, str]:
    """What produced the report: version, commit, date, mode, interpreter, libraries,
    machine and run time, as ``{label: text}``."""
    import datetime
    import platform
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as distribution_version

    def lib(name):
        try:
            return f"{name} {distribution_version(name)}"
        except PackageNotFoundError:
            return f"{name} (not installed)"

    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return {
        "workbench": version(),
        "git commit": commit_description(),
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "mode": ("short (2 s horizons, coarse grids: for tests; the numbers are not the "
                 "study's)" if short else "full"),
        "Python": f"{platform.python_implementation()} {platform.python_version()}",
        "libraries": ", ".join(lib(n) for n in LIBRARIES),
        "machine": f"{platform.system()} {platform.release()} {platform.machine()}, {cpu}, "
                   f"{os.cpu_count()} logical CPUs",
        "run time": f"{seconds:.1f} s",
    }


def _frequency_outputs(tmp: Path, sections: dict, short: bool) -> None:
    """Fig. 3 and Fig. 5 as PNG, the delay margins and the Section 3.1 findings as JSON."""
    import matplotlib.pyplot as plt

    from workbench.lti.margins import delay_margin
    from workbench.paper.figures import fig3, fig5, response_phases
    from workbench.paper.frequency_study import (
        fig3_data,
        fig5_data,
        paper_loops,
        section31_findings,
    )

    data = fig3_data()
    loops = paper_loops()
    findings = section31_findings(data)
    margins = {name: {"delay_margin": m.delay_margin,
                      "crossing_frequency": m.crossing_frequency, "reason": m.reason}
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
    """Every controller compared (:mod:`workbench.explore.compare`): table and figure."""
    import matplotlib.pyplot as plt

    from workbench.explore.compare import compare
    comparison = compare(short=short)
    (tmp / "compare.md").write_text(comparison.to_markdown())
    (tmp / "compare.json").write_text(comparison.to_json())
    fig = comparison.figure()
    fig.savefig(tmp / "compare.png", dpi=110)
    plt.close(fig)
    sections["compare"] = comparison.to_dict()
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
        notebooks = NotebookRun(tmp, short)
        running.append(notebooks)
        notebooks.start(n for n in START_ORDER if n not in AFTER_DERIVATIONS)
        _report_stages(tmp, sections, short, bar, notebooks)
        executed = notebooks.results(lambda name: bar.update())
    for name, node in executed.items():
        html_name = name.replace(".ipynb", ".html")
        (tmp / html_name).write_text(notebook_html(node, NOTEBOOKS[name]))
        sections["notebooks"].append((html_name, NOTEBOOKS[name]))
    checkpoint()

    bar.set_postfix_str("index")
    sections["files"] = [(f, what, (tmp / f).stat().st_size)
                         for f, what in sections["files"]]
    sections["provenance"] = provenance(short, time.perf_counter() - started)
    (tmp / "index.html").write_text(index_html(sections))
    bar.update()
    checkpoint()


def _report_stages(tmp: Path, sections: dict, short: bool, bar, notebooks) -> None:
    """The report's own stages (in this process): Table 3, Fig. 4, the derivations (then
    the notebooks that show them start), the frequency domain, the baselines."""
    from workbench.explore.compare import default_backend
    from workbench.paper.figures import FIG4_PANELS, fig4_panel
    from workbench.paper.table3 import compute_table3

    bar.set_postfix_str("Table 3 (6 simulations)")
    kwargs = {"iso_duration": 2.0, "bump_duration": 2.0} if short else {}
    # The compiled backend where there is a compiler: the same numbers as the python
    # reference to ~1e-14 (tests/test_backends.py), a fraction of the time.
    table = compute_table3(**kwargs, backend=default_backend())
    (tmp / "table3.md").write_text(table.to_markdown())
    (tmp / "table3.csv").write_text(table.to_csv())
    (tmp / "table3.json").write_text(dumps(table.to_dict(), indent=2))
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
    from workbench import derivations
    derived = derivations.run()
    (tmp / "derive.json").write_text(dumps(derived, indent=2))
    sections["derived"] = derived
    sections["files"].append(("derive.json", "Symbolic verification: verdicts (JSON)"))
    notebooks.start(AFTER_DERIVATIONS)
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
