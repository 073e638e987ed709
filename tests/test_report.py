"""The report is complete or absent, a page a reviewer reads; the notebooks run (short
mode)."""

import json
import os
import re
import subprocess
from html import escape
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from workbench.cli import main
from workbench.controllers.registry import CONTROLLERS
from workbench.core import provenance
from workbench.paper.figures import fig3, fig4_panel, fig5, response_phases
from workbench.paper.frequency_study import fig3_data, paper_loops
from workbench.paper.published import PAPER_CONTROLLERS
from workbench.paper.table3 import compute_table3 as _compute_table3
from workbench.report import build, math_text, notebook_run, pages
from workbench.roads.profiles import IsoRoad

#: A user's files in the report directory before the run: reproduce must keep them.
_USER_FILES = {"my_settings.json": "{}", "figure_final_thesis.png": "png"}
_BUILT: dict = {}

#: One worker builds the short report and runs every test of it (pytest-xdist).
pytestmark = pytest.mark.xdist_group("report")


def build_short_report(tmp_path_factory) -> Path:
    """``workbench reproduce --short`` once per test session (about 45 s), into a directory
    holding a user's files; shared by this module and the browser test."""
    if "out" not in _BUILT:
        base = tmp_path_factory.mktemp("reproduce")
        out = base / "report"
        out.mkdir()
        for name, text in _USER_FILES.items():
            (out / name).write_text(text)
        _BUILT["out"] = out
        try:
            _BUILT["status"] = main(["reproduce", "--out", str(out), "--short"])
        except Exception as exc:  # the second user gets the same error, not a second run
            _BUILT["status"] = exc
    if isinstance(_BUILT["status"], Exception):
        raise _BUILT["status"]
    assert _BUILT["status"] == 0
    return _BUILT["out"]


@pytest.fixture(scope="module")
def short_report(tmp_path_factory):
    return build_short_report(tmp_path_factory)


def _notebook_pages() -> dict[str, str]:
    return {name.replace(".ipynb", ".html"): title
            for name, title in notebook_run.NOTEBOOKS.items()}


@pytest.mark.slow
def test_reproduce_short_writes_complete_report(short_report):
    out = short_report
    # Issue: reproduce --out DIR deleted these; a user's files stay.
    for name, text in _USER_FILES.items():
        assert (out / name).read_text() == text
    names = {p.name for p in out.iterdir()} - set(_USER_FILES) - {".workbench-manifest.json"}
    assert names == {"index.html", "table3.md", "table3.csv", "table3.json",
                     "fig4a.png", "fig4b.png", "fig4c.png", "fig4d.png", "fig3.png",
                     "fig5.png", "frequency.json", "derive.json", "compare.png", "compare.md",
                     "compare.json", *_notebook_pages()}
    index = (out / "index.html").read_text()
    for name in names - {"index.html"}:
        assert f'href="{name}"' in index
    assert len(json.loads((out / "table3.json").read_text())["cells"]) == 6
    compared = json.loads((out / "compare.json").read_text())["controllers"]
    assert [c["controller"] for c in compared] == list(CONTROLLERS)
    html = (out / "01_time_domain.html").read_text()
    assert "Short mode" in html and "Traceback" not in html
    derivation_html = (out / "02_derivations.html").read_text()
    assert "eq16-bound" in derivation_html and "not-established" in derivation_html
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]


@pytest.mark.slow
def test_index_shows_provenance_verdicts_tables_and_figures(short_report):
    index = (short_report / "index.html").read_text()
    # Provenance: the version, the commit of this source tree, the interpreter.
    assert f"<td>{provenance.version()}</td>" in index
    import platform
    assert platform.python_version() in index
    root = Path(build.__file__).resolve().parents[2]
    if (root / ".git").exists():
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], text=True,
                              capture_output=True, env={**os.environ, "GIT_OPTIONAL_LOCKS": "0"},
                              check=True).stdout.strip()
        assert head in index
    # Every figure in the page, in a figure with a caption (not only linked).
    figures = re.findall(r'<figure[^>]*>.*?<img src="([^"]+)".*?<figcaption>(.*?)</figcaption>',
                         index, re.S)
    assert {f for f, _ in figures} == {"fig3.png", "fig4a.png", "fig4b.png", "fig4c.png",
                                       "fig4d.png", "fig5.png", "compare.png"}
    assert all(len(caption) > 40 for _, caption in figures)
    # The verdict counts are the documents' (counted here from the JSON).
    derived = json.loads((short_report / "derive.json").read_text())["checks"]
    for verdict in {c["verdict"] for c in derived}:
        n = sum(c["verdict"] == verdict for c in derived)
        assert f'{n} <span class="badge' in index and f">{verdict}</span>" in index
    findings = json.loads((short_report / "frequency.json").read_text())["findings"]
    false = sum(not f["holds"] for f in findings)
    assert f'{false} <span class="badge fail">FALSE</span>' in index
    assert index.count('<span class="badge fail">FALSE</span>') == false + 1  # + the count
    # Table 3 and the comparison as HTML tables holding the JSON's numbers.
    tables = index.split("<h2")
    table3 = next(t for t in tables if t.startswith(' id="table3"'))
    for cell in json.loads((short_report / "table3.json").read_text())["cells"]:
        assert f'<td class="num">{cell["workbench"]:.4g}</td>' in table3
    compare = next(t for t in tables if t.startswith(' id="compare"'))
    for c in json.loads((short_report / "compare.json").read_text())["controllers"]:
        for row in c["roads"].values():
            value = row["metrics"]["rms_sprung_acc"]
            assert f'<td class="num">{value:.4g}</td>' in compare
    assert "|---" not in index
    # The comparison's comfort columns carry their names and units, not the JSON keys.
    for key in ("wk_rms_sprung_acc", "vdv_sprung_acc", "mtvv_sprung_acc",
                "crest_factor_sprung_acc", "mtvv_ratio", "vdv_ratio"):
        assert f"<code>{key}</code>" not in compare
    assert "VDV [m/s^1.75]" in compare and "MTVV/a<sub>w</sub> [1]" in compare
    # No sympy syntax left in the verdicts' reasons (review: 10 of 30 rows had some).
    verdicts = next(t for t in tables if t.startswith(' id="verdicts"'))
    text = re.sub(r"<[^>]+>", "", verdicts)
    for raw in ("**", "*", "Integral(", "Min(", "sqrt(", "thetadot", "Deltau", "theta_max",
                "thetatilde", "'z_u'"):
        assert raw not in text, raw
    # The notebooks, in the order of NOTEBOOKS, with their titles.
    links = re.findall(r'<li><a href="(\d\d_[^"]+\.html)">([^<]+)</a></li>', index)
    assert links == [(page, escape(title)) for page, title in _notebook_pages().items()]


@pytest.mark.slow
def test_notebook_pages_have_titles_links_back_and_render_their_tables(short_report):
    for page, title in _notebook_pages().items():
        text = (short_report / page).read_text()
        assert f"<title>{escape(title)}</title>" in text
        assert text.count('<a href="index.html">') == 2  # top and bottom
    # Section 3.1's table: |H_c|/|H_p| inside a cell, not raw Markdown.
    frequency = (short_report / "03_frequency.html").read_text()
    assert re.search(r"<td>\|H_c\|/\|H_p\| from", frequency)
    rendered = re.findall(r'jp-RenderedMarkdown jp-OutputArea-output[^>]*>(.*?)</div>',
                          frequency + (short_report / "05_compare.html").read_text(), re.S)
    assert rendered and not [r for r in rendered if "|---" in r]


def test_the_kernel_runs_without_the_tcp_warning(tmp_path, monkeypatch):
    """The kernel's own log is empty over ipc; over plain TCP ipykernel warns (the control
    that shows the check can fail)."""
    import nbformat
    from traitlets.config import Config

    def tiny():
        return nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("print(6 * 7)")])

    executed, log = notebook_run.run_notebook(tiny(), tmp_path)
    assert executed.cells[0].outputs[0]["text"] == "42\n"
    assert "without encryption" not in log and "WARNING" not in log
    monkeypatch.setattr(notebook_run, "_kernel_config", lambda specs: Config())
    _, log = notebook_run.run_notebook(tiny(), tmp_path)
    assert "running over TCP without encryption" in log


def test_conditions_in_sympy_syntax_become_plain_math():
    assert math_text.plain_math("k1 >= 1/4 - 2*theta_max") == (
        "<i>k</i><sub>1</sub>&nbsp;≥&nbsp;1/4&nbsp;−&nbsp;2·<i>θ</i><sub>max</sub>")
    assert math_text.plain_math("Ne(lam, 0)") == "<i>λ</i>&nbsp;≠&nbsp;0"
    assert math_text.plain_math("theta <= 7/4") == "<i>θ</i>&nbsp;≤&nbsp;7/4"
    assert math_text.plain_math("x<y & <script>") == (
        "<i>x</i>&lt;<i>y</i>&nbsp;&amp;&nbsp;&lt;<i>script</i>&gt;")  # escaped, not markup
    assert math_text.plain_math(None) == ""


# Reasons as workbench.derivations writes them (from derive.json): prose with sympy's syntax inside.
_REASONS = {
    "eq6": "Then ė2 = θ[f + u(t)] − ẋ2d + (thetahat_dot*Integral(u(s), (s, t - tau, t)) + "
           "thetatilde*(u(t) - u(t - tau))) with θ̃ = θ̂ − θ: the delayed force",
    "eq16-bound": "by 15a and 15b, v̇ <= -e1**2*k1 - e2**2*k2 + theta*(Deltau**2/4 + J**2) "
                  "and the printed bound exceeds that by -Deltau**2*theta/4 + Deltau**2/4",
    "eq18-from-bound": "Eq. 18 follows for λ <= Min(-2, k1 - theta_max) and only for such "
                       "λ (eq14-alpha, eq18-from-bound)",
    "eq14-alpha": "u(t) of Eq. 12 depends on ['z_u', 'zdot_u'] (through f_cs, f_ks)",
    "eq14-invariance": "the exact v̇ (eq16-identity) is sqrt(2)*Deltau*sqrt(theta)*sqrt(zeta): "
                       "positive whenever Δu > 0, so that what it says",
    "eq16-varying-theta": "V̇ gains thetadot*(J**2*r - 2*thetatilde)/(2*r) (thetadot = θ̇, "
                          "J = ∫u, thetatilde = θ̃; sympy)",
}


def test_reasons_in_sympy_syntax_become_plain_math():
    out = {k: math_text.plain_reason(v) for k, v in _REASONS.items()}
    text = {k: re.sub(r"<[^>]+>", "", v) for k, v in out.items()}
    for k, v in text.items():
        for raw in ("**", "*", "Integral(", "Min(", "sqrt(", "thetadot", "Deltau",
                    "theta_max", "thetatilde", "thetahat", "'z_u'", "tau"):
            assert raw not in v, (k, raw, v)
    assert "∫<sub><i>t</i> − <i>τ</i></sub><sup><i>t</i></sup> <i>u</i>(<i>s</i>) d<i>s</i>" \
        in out["eq6"]
    assert "<i>e</i><sub>1</sub><sup>2</sup>·<i>k</i><sub>1</sub>" in out["eq16-bound"]
    assert "min(−2, <i>k</i><sub>1</sub> − <i>θ</i><sub>max</sub>)" in out["eq18-from-bound"]
    assert "[<i>z</i><sub>u</sub>, <i>z\u0307</i><sub>u</sub>] (through" in out["eq14-alpha"]
    assert "u(t) of Eq. 12" in out["eq14-alpha"]  # "Eq" without "(" is prose
    assert "√(2)·<i>Δu</i>" in out["eq14-invariance"]
    # Prose stays prose: check ids, hyphenated words, "that", "what".
    assert "(eq14-alpha, eq18-from-bound)" in text["eq18-from-bound"]
    assert "so that what it says" in text["eq14-invariance"]
    # θ̇, and no gloss of a name by its own symbol (θ̇ = θ̇).
    assert "<i>θ̇</i>·(" in out["eq16-varying-theta"] and "θ̇ = θ̇" not in text[
        "eq16-varying-theta"] and "(J = ∫u; sympy)" in text["eq16-varying-theta"]
    assert math_text.plain_math("Eq(thetadot, 0)") == "<i>θ̇</i>&nbsp;=&nbsp;0"
    assert math_text.plain_reason("see & <script>") == "see &amp; &lt;script&gt;"  # escaped
    assert math_text.plain_reason("a < b") == "<i>a</i> &lt; <i>b</i>"


def test_the_commit_names_untracked_sources(tmp_path):
    """Review: untracked files were ignored (--untracked-files=no): a new module made a
    report that its "clean" commit does not reproduce."""
    import shutil
    if shutil.which("git") is None:
        pytest.skip("no git")
    root = tmp_path / "repo"
    (root / "workbench" / "report").mkdir(parents=True)
    (root / "workbench" / "core").mkdir(parents=True)
    (root / "workbench" / "report" / "build.py").write_text("# stand-in\n")
    (root / "workbench" / "core" / "provenance.py").write_text("# a workbench checkout\n")
    (root / ".gitignore").write_text("__pycache__/\n")
    env = {**os.environ, "GIT_CONFIG_NOSYSTEM": "1", "HOME": str(tmp_path)}

    def git(*args):
        return subprocess.run(["git", "-C", str(root), "-c", "user.name=t", "-c",
                               "user.email=t@t", *args], env=env, check=True,
                              capture_output=True, text=True).stdout.strip()
    git("init", "-q")
    git("add", "-A")
    git("commit", "-q", "-m", "x")
    head = git("rev-parse", "HEAD")
    assert provenance.commit_description(root) == head
    (root / "notes.txt").write_text("outside the sources: not counted")
    (root / "workbench" / "__pycache__").mkdir()
    (root / "workbench" / "__pycache__" / "x.pyc").write_bytes(b"ignored")
    assert provenance.commit_description(root) == head
    (root / "workbench" / "new_law.py").write_text("K = 2\n")
    first = provenance.commit_description(root)
    assert first.startswith(head) and "1 untracked file in workbench/" in first
    assert "does not reproduce" in first and "SHA-256" in first
    (root / "workbench" / "new_law.py").write_text("K = 3\n")
    second = provenance.commit_description(root)
    assert second != first  # the digest follows the untracked file's content
    (root / "workbench" / "report" / "build.py").write_text("# edited\n")
    assert "1 tracked file changed" in provenance.commit_description(root)


def test_tables_show_metrics_they_do_not_know():
    doc = {"tau": 0.01, "roads": ["bump"], "controllers": [
        {"controller": "passive", "label": "Passive",
         "delay_margin": {"delay_margin": None, "reason": "passive", "method": "exact"},
         "new_margin": {"gain_margin_db": 12.5},
         "roads": {"bump": {"metrics": {"rms_sprung_acc": 0.5, "wk_rms_sprung_acc": 0.25,
                                        "new_metric": 0.125,
                                        "comfort_band": "a little uncomfortable"},
                            "constraints": {"tire_load": True, "suspension_travel": False},
                            "diverged": False, "parameters": {"m_s": 324.0}}}}]}
    text = pages.compare_html(doc)
    assert "<code>new_metric</code>" in text and '<td class="num">0.125</td>' in text
    # The comfort metrics with their headers and units, as the CLI prints them (review).
    assert "<code>wk_rms_sprung_acc</code>" not in text and '<td class="num">0.25</td>' in text
    assert "<th>Wk RMS z̈_s [m/s²]</th>" in text
    assert "a little uncomfortable" in text and "<code>gain_margin_db</code>" in text
    assert ">VIOLATED</span>" in text and "m_s" not in text
    cells = {"cells": [{"road": "bump", "controller": "passive", "paper": 0.7868,
                        "workbench": 0.7888, "gap_percent": 0.254, "vdv_sprung_acc": 1.5}]}
    text = pages.table3_html(cells)
    assert "<code>vdv_sprung_acc</code>" not in text and "<th>VDV [m/s^1.75]</th>" in text
    assert '<td class="num">1.5</td>' in text
    assert "Bump road" in text and '<td class="num">+0.3</td>' in text


def test_fig4_random_road_panels_zoom_and_give_the_rms():
    t = np.arange(0, 20, 1e-3)
    runs = {("iso-c", c): SimpleNamespace(t=t, sprung_acc=(i + 1) * np.sin(7 * t) * t / 20)
            for i, c in enumerate(PAPER_CONTROLLERS)}
    fig = fig4_panel(runs, "b")
    _, zoom = fig.axes
    lo, hi = zoom.get_xlim()
    assert hi - lo == pytest.approx(2.0) and lo <= 20 * 0.9 <= hi  # the largest excursion
    legend = [x.get_text() for x in fig.legends[0].get_texts()]
    for (_, c), run in runs.items():
        rms = np.sqrt(np.mean(run.sprung_acc ** 2))
        assert f"{CONTROLLERS[c].label}: RMS {rms:.4g} m/s²" in legend


def test_fig5_is_in_hertz_over_the_roads_band():
    omega = 2 * np.pi * np.geomspace(0.1, 150, 200)
    psd = {"omega": omega, "duration": 1.0, "backend": "python",
           "simulated": {c: np.ones_like(omega) for c in PAPER_CONTROLLERS},
           "linear": {c: np.ones_like(omega) for c in PAPER_CONTROLLERS}}
    ax = fig5(psd).axes[0]
    road = IsoRoad("C")
    assert ax.get_xlim() == pytest.approx((road.n_min * road.speed, road.n_max * road.speed))
    assert "Hz" in ax.get_xlabel()
    x = ax.get_lines()[0].get_xdata()
    assert x.min() >= road.n_min * road.speed and x.max() <= road.n_max * road.speed


def test_fig3_has_a_phase_row_and_named_band_edges():
    omega = np.geomspace(1, 1000, 40)
    data = fig3_data(omega, pade_order=6)
    loops = paper_loops()
    fig = fig3(data, response_phases(loops, omega))
    assert len(fig.axes) == 6
    phase = fig.axes[3].get_lines()[0].get_ydata()
    exact = np.angle(loops[next(iter(data["exact"]))].response(omega)["sprung_acc"])
    np.testing.assert_allclose(np.exp(1j * np.radians(phase)), np.exp(1j * exact), atol=1e-9)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert {"20 rad/s", "80 rad/s", "low", "medium", "high"} <= set(texts)


def test_failed_reproduce_leaves_previous_report(tmp_path, monkeypatch, capsys):
    from workbench.core.output_directory import new_sibling, replace_directory
    out = tmp_path / "report"
    previous = new_sibling(out)  # a previous report: written by the command, with manifest
    (previous / "index.html").write_text("old")
    replace_directory(previous, out)

    def boom(*args, **kwargs):
        raise RuntimeError("notebook failed")

    monkeypatch.setattr(notebook_run, "execute_notebook", boom)
    monkeypatch.setattr("workbench.paper.table3.compute_table3", lambda **kw: _tiny_table())
    with pytest.raises(RuntimeError, match="notebook failed"):
        build.write_report(out, short=True, progress=False)
    assert (out / "index.html").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["report"]


def test_failed_reproduce_creates_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(notebook_run, "execute_notebook",
                        lambda *a, **k: (_ for _ in ()).throw(RuntimeError("x")))
    monkeypatch.setattr("workbench.paper.table3.compute_table3", lambda **kw: _tiny_table())
    with pytest.raises(RuntimeError):
        build.write_report(tmp_path / "new", short=True, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_is_one_line_and_leaves_previous_report(tmp_path, monkeypatch, capsys):
    from workbench.core.output_directory import new_sibling, replace_directory
    out = tmp_path / "report"
    previous = new_sibling(out)
    (previous / "index.html").write_text("old")
    replace_directory(previous, out)
    monkeypatch.setattr(notebook_run, "execute_notebook",
                        lambda *a, **k: (_ for _ in ()).throw(AssertionError("not reached")))
    monkeypatch.setattr("workbench.paper.table3.compute_table3", lambda **kw: _tiny_table())
    # The disk fills as Table 3 is written.
    monkeypatch.setattr(Path, "write_text", _failing_write_text(Path.write_text, "table3.md"))
    assert main(["reproduce", "--out", str(out), "--short"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines()[-1].startswith("error: out: cannot write") and \
        "No space left" in err and "Traceback" not in err
    assert (out / "index.html").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["report"]


def _failing_write_text(write_text, name):
    import errno

    def failing(self, *args, **kwargs):
        if self.name == name:
            raise OSError(errno.ENOSPC, "No space left on device")
        return write_text(self, *args, **kwargs)
    return failing


def test_out_must_be_a_directory(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    assert main(["reproduce", "--out", str(target), "--short"]) == 2
    assert "out must be a directory" in capsys.readouterr().err


def _tiny_table():
    return _compute_table3(iso_duration=0.05, bump_duration=0.05)


def test_fig4_window_is_clipped_to_the_run():
    """Review: Fig. 4a/4c had a fixed 0.5-3 s window: a 2 s run left a third empty."""
    t = np.arange(0, 2, 1e-3)
    runs = {("bump", c): SimpleNamespace(t=t, sprung_acc=np.sin(9 * t)) for c in PAPER_CONTROLLERS}
    lo, hi = fig4_panel(runs, "a", (0.5, 3.0)).axes[0].get_xlim()
    assert (lo, hi) == pytest.approx((0.5, t[-1]))
    long = {k: SimpleNamespace(t=np.arange(0, 5, 1e-3), sprung_acc=np.zeros(5000))
            for k in runs}
    assert fig4_panel(long, "a", (0.5, 3.0)).axes[0].get_xlim() == pytest.approx((0.5, 3.0))


def _inside(inner, outer) -> bool:
    return (inner.x0 >= outer.x0 - 0.5 and inner.x1 <= outer.x1 + 0.5
            and inner.y0 >= outer.y0 - 0.5 and inner.y1 <= outer.y1 + 0.5)


def _margin(tau: float):
    """A :class:`DelayMargin` of ``tau`` [s] (its other numbers unused here)."""
    from workbench.lti.margins import DelayMargin
    return DelayMargin(delay_margin=tau, crossing_frequency=10.0,
                       crossings=[{"omega": 10.0, "tau": tau, "direction": "destabilising",
                                   "abs_z": 1.0}], stable_without_delay=True, reason=None)


def test_roots_plot_legend_clears_the_title():
    """Review: the legend ("outside right upper") covered the end of the title."""
    from workbench.paper.figures import roots_plot
    taus = np.linspace(0.001, 0.2, 5)
    fig = roots_plot(taus, {"adaptive-nocomp": np.linspace(-1, 4, 5),
                            "adaptive": np.linspace(-2, 1, 5)},
                     {"adaptive-nocomp": _margin(0.052), "adaptive": _margin(0.1345)})
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legend = fig.legends[0].get_window_extent(renderer)
    title = fig.axes[0].title.get_window_extent(renderer)
    assert not legend.overlaps(title)
    assert _inside(legend, fig.bbox) and _inside(title, fig.bbox)
    assert any("dotted" in t.get_text() for t in fig.legends[0].get_texts())


def test_compare_figure_notes_stay_inside_the_delay_margin_panel():
    """Review: the rotated "passive" note sat on the y axis, "> 1 s" was cut by the top."""
    from workbench.explore.compare import Comparison
    names = ["passive", "adaptive", "lqr-predictor"]
    rows = {(c, r): {"metrics": {"rms_sprung_acc": 0.5, "rms_suspension_travel": 0.01,
                                 "max_dynamic_tire_load_ratio": 0.4},
                     "constraints": {}, "diverged": False}
            for c in names for r in ("bump", "iso-c")}
    margins = {"passive": {"delay_margin": None, "reason": "passive law: no feedback",
                           "method": "exact (linearised at rest)"},
               "adaptive": {"delay_margin": 0.1345, "method": "exact (linearised at rest)"},
               "lqr-predictor": {"delay_margin": None, "stable_below": 1.0,
                                 "method": "simulated: bump"}}
    comparison = Comparison(controllers=names, labels={c: CONTROLLERS[c].label for c in names},
                            roads=["bump", "iso-c"], rows=rows, margins=margins)
    fig = comparison.figure()
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[3]
    box = ax.get_window_extent(renderer)
    texts = [t for t in ax.texts if t.get_text()]
    assert {t.get_text() for t in texts} == {"none: passive law: no feedback", "> 1 s"}
    for text in texts:
        extent = text.get_window_extent(renderer)
        assert _inside(extent, box), (text.get_text(), extent, box)
        assert extent.x0 > box.x0 + 1  # off the y axis


def test_fig5_does_not_draw_unresolved_bins():
    """Review: 3 bins below 1 Hz at Δf = 0.305 Hz, the first 80 times the prediction."""
    from workbench.paper.frequency_study import welch_segment
    assert welch_segment(1_000_000) == 2**17 and welch_segment(200_000) == 2**15
    df = 1e4 / 2**15
    f = np.arange(1, 400) * df
    psd = {"omega": 2 * np.pi * f, "duration": 20.0, "backend": "python",
           "df_hz": df, "resolved_hz": 3 * df, "nperseg": 2**15,
           "simulated": {c: np.ones_like(f) for c in PAPER_CONTROLLERS},
           "linear": {c: np.ones_like(f) for c in PAPER_CONTROLLERS}}
    ax = fig5(psd).axes[0]
    simulated, linear = ax.get_lines()[0].get_xdata(), ax.get_lines()[1].get_xdata()
    assert simulated.min() >= 3 * df and linear.min() < 3 * df
    fig = ax.figure
    assert any("not resolved" in t.get_text() for t in fig.legends[0].get_texts())
    fig.canvas.draw()  # every legend entry inside the figure (review: one was cut)
    assert _inside(fig.legends[0].get_window_extent(fig.canvas.get_renderer()), fig.bbox)


@pytest.mark.parametrize("name", sorted(notebook_run.NOTEBOOKS))
def test_every_shipped_notebook_is_valid_nbformat(name):
    # nbformat warns (an error under this suite) on a cell without an id; reproduce reads
    # the notebooks the same way, so a missing id would fail every report.
    import nbformat
    nb = nbformat.read(notebook_run.notebook_path(name), as_version=4)
    nbformat.validate(nb)
    assert all(cell.get("id") for cell in nb.cells)


def test_an_interrupted_notebook_does_not_wait_for_a_clean_up_that_hangs():
    # nbclient's clean-up of a kernel killed while it started can block in zmq's
    # Context.term (seen for minutes on a loaded machine): once the kernel is dead, the
    # interrupted notebook gives up on its worker after the grace instead of hanging.
    import sys
    import threading
    kernel = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    hang = threading.Event()

    class Client:  # what _execute_interruptibly uses of nbclient's NotebookClient
        km = SimpleNamespace(provisioner=SimpleNamespace(process=kernel))

        async def async_execute(self, **_):
            hang.wait()  # a clean-up blocked in C: never returns by itself

        def _cleanup_kernel(self):
            pass

    outcome = []

    def notebook():
        try:
            notebook_run._execute_interruptibly(Client(), subprocess.DEVNULL)
        except RuntimeError as exc:
            outcome.append(str(exc))
    runner = threading.Thread(target=notebook, daemon=True)
    notebook_run._STOP.set()
    try:
        runner.start()
        runner.join(60 + notebook_run.STOP_GRACE)
        alive = runner.is_alive()
    finally:
        notebook_run._STOP.clear()
        hang.set()
        kernel.kill()
        kernel.wait()
    assert not alive, "the interrupted notebook waited for its worker's clean-up"
    assert outcome == ["stopped: the report was interrupted"]
    assert kernel.returncode == -9  # killed by the stop, not by this test's clean-up


def test_the_notebook_threads_find_ipython_imported_whole():
    # A kernel-spec lookup in a notebook thread imports IPython; half-imported, it broke
    # matplotlib's first figure in the main thread (seen under load). The runner imports
    # it in the main thread before its threads start.
    import sys
    probe = ("import sys\nfrom pathlib import Path\nfrom workbench.report import notebook_run\n"
             "assert 'IPython' not in sys.modules\n"
             "run = notebook_run.NotebookRun(Path('.'), True)\n"
             "print('IPython.paths' in sys.modules)\nrun.close()\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120)
    assert done.stdout.strip() == "True", done.stderr


def test_calibrate_and_the_report_read_one_git_state(tmp_path):
    # One provenance: calibrate's dirty flag is the report's state restricted to
    # workbench/ (a change elsewhere leaves calibrate's sources clean).
    import shutil

    from workbench.core.provenance import git_state
    if shutil.which("git") is None:
        pytest.skip("no git")
    root = tmp_path / "repo"
    (root / "workbench" / "core").mkdir(parents=True)
    (root / "workbench" / "core" / "provenance.py").write_text("# a workbench checkout\n")
    (root / "notebooks").mkdir()
    (root / "notebooks" / "a.ipynb").write_text("{}\n")
    env = {**os.environ, "GIT_CONFIG_NOSYSTEM": "1", "HOME": str(tmp_path)}
    subprocess.run(["git", "-C", str(root), "init", "-q"], env=env, check=True)
    subprocess.run(["git", "-C", str(root), "add", "-A"], env=env, check=True)
    subprocess.run(["git", "-C", str(root), "-c", "user.name=t", "-c", "user.email=t@t",
                    "commit", "-q", "-m", "x"], env=env, check=True)
    assert git_state(root).changed == () and not git_state(root).dirty_under("workbench")
    (root / "notebooks" / "a.ipynb").write_text("{ }\n")
    state = git_state(root)
    assert state.changed == ("notebooks/a.ipynb",)
    assert not state.dirty_under("workbench") and state.dirty_under("notebooks")
    (root / "workbench" / "new.py").write_text("x = 1\n")
    assert git_state(root).dirty_under("workbench")
    assert git_state(tmp_path) is None  # not a checkout
