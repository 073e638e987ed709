"""Outputs are written whole and never delete what they did not write."""

from pathlib import Path

import pytest

from workbench.output_directory import new_sibling, replace_directory


def test_replaces_own_output_and_refuses_foreign(tmp_path):
    out = tmp_path / "out"
    first = new_sibling(out)
    (first / "index.html").write_text("one")
    replace_directory(first, out, ("index.html",))
    second = new_sibling(out, ("index.html",))
    (second / "index.html").write_text("two")
    replace_directory(second, out, ("index.html",))
    assert (out / "index.html").read_text() == "two"
    (out / "notes.txt").write_text("precious")
    with pytest.raises(ValueError, match="holds files this command did not write"):
        new_sibling(out, ("index.html",))
    third = new_sibling(out, ("*",))  # the final check is the one under test
    with pytest.raises(ValueError, match="holds files this command did not write"):
        replace_directory(third, out, ("index.html",))
    assert (out / "notes.txt").read_text() == "precious"


def test_failed_swap_puts_the_old_output_back(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "index.html").write_text("old")
    tmp = new_sibling(out, ("index.html",))
    real_rename = Path.rename

    def rename(self, target):
        if self == tmp:
            raise OSError("disk full")
        return real_rename(self, target)

    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(OSError, match="disk full"):
        replace_directory(tmp, out, ("index.html",))
    assert (out / "index.html").read_text() == "old"


def test_codegen_and_reproduce_keep_foreign_files(tmp_path, capsys):
    from workbench.cli import main
    project = tmp_path / "project"
    project.mkdir()
    (project / "notes.txt").write_text("precious")
    assert main(["codegen", "--out", str(project)]) == 2
    assert main(["reproduce", "--out", str(project), "--short"]) == 2
    err = capsys.readouterr().err
    assert err.count("holds files this command did not write") == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["project"]
    assert [p.name for p in project.iterdir()] == ["notes.txt"]
