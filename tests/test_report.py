"""The report is complete or absent; the notebook runs (short mode)."""

import json

import pytest

from workbench.cli import main
from workbench.controllers.registry import CONTROLLERS
from workbench.study import report
from workbench.study.table3 import compute_table3 as _compute_table3


@pytest.mark.slow
def test_reproduce_short_writes_complete_report(tmp_path, capsys):
    out = tmp_path / "report"
    out.mkdir()
    # Issue: reproduce --out DIR deleted these; a user's files stay.
    user = {"my_settings.json": "{}", "figure_final_thesis.png": "png"}
    for name, text in user.items():
        (out / name).write_text(text)
    assert main(["reproduce", "--out", str(out), "--short"]) == 0
    for name, text in user.items():
        assert (out / name).read_text() == text
    names = {p.name for p in out.iterdir()} - set(user) - {".workbench-manifest.json"}
    assert names == {"index.html", "table3.md", "table3.csv", "table3.json",
                     "fig4a.png", "fig4b.png", "fig4c.png", "fig4d.png",
                     "01_time_domain.html", "02_derivations.html", "03_frequency.html",
                     "04_codegen.html", "05_compare.html", "06_sweeps.html", "fig3.png",
                     "fig5.png",
                     "frequency.json", "derive.json", "compare.png", "compare.md",
                     "compare.json"}
    index = (out / "index.html").read_text()
    for name in names - {"index.html"}:
        assert name in index
    assert len(json.loads((out / "table3.json").read_text())["cells"]) == 6
    compared = json.loads((out / "compare.json").read_text())["controllers"]
    assert [c["controller"] for c in compared] == list(CONTROLLERS)
    html = (out / "01_time_domain.html").read_text()
    assert "Short mode" in html and "Traceback" not in html
    derivation_html = (out / "02_derivations.html").read_text()
    assert "eq16-bound" in derivation_html and "not-established" in derivation_html
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_failed_reproduce_leaves_previous_report(tmp_path, monkeypatch, capsys):
    from workbench.core.output_directory import new_sibling, replace_directory
    out = tmp_path / "report"
    previous = new_sibling(out)  # a previous report: written by the command, with manifest
    (previous / "index.html").write_text("old")
    replace_directory(previous, out)

    def boom(*args, **kwargs):
        raise RuntimeError("notebook failed")

    monkeypatch.setattr(report, "execute_notebook", boom)
    monkeypatch.setattr("workbench.study.table3.compute_table3", lambda **kw: _tiny_table())
    with pytest.raises(RuntimeError, match="notebook failed"):
        report.write_report(out, short=True, progress=False)
    assert (out / "index.html").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["report"]


def test_failed_reproduce_creates_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "execute_notebook",
                        lambda *a, **k: (_ for _ in ()).throw(RuntimeError("x")))
    monkeypatch.setattr("workbench.study.table3.compute_table3", lambda **kw: _tiny_table())
    with pytest.raises(RuntimeError):
        report.write_report(tmp_path / "new", short=True, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_out_must_be_a_directory(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    assert main(["reproduce", "--out", str(target), "--short"]) == 2
    assert "out must be a directory" in capsys.readouterr().err


def _tiny_table():
    return _compute_table3(iso_duration=0.05, bump_duration=0.05)
