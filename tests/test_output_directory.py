"""Output directories: written whole, own files replaced on a rerun, every other file kept."""

import json
import os

import pytest

from workbench.core import output_directory
from workbench.core.output_directory import MANIFEST, new_sibling, read_manifest, replace_directory


def _write(out, files):
    tmp = new_sibling(out)
    for name, text in files.items():
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp / name).write_text(text)
    replace_directory(tmp, out)


def _hidden_leftovers(parent):
    return [p.name for p in parent.iterdir() if p.name.startswith(".")]


def test_manifest_records_every_file_with_size_and_hash(tmp_path):
    import hashlib
    out = tmp_path / "out"
    _write(out, {"index.html": "one", "sub/data.json": "{}"})
    manifest = read_manifest(out)
    assert set(manifest) == {"index.html", "sub/data.json"}
    assert manifest["index.html"] == {"size": 3,
                                      "sha256": hashlib.sha256(b"one").hexdigest()}
    assert json.loads((out / MANIFEST).read_text())["tool"] == "suspension-workbench"


def test_rerun_replaces_own_files_and_keeps_foreign_ones(tmp_path):
    out = tmp_path / "out"
    _write(out, {"index.html": "one", "old.png": "figure"})
    (out / "my_settings.json").write_text("precious")
    (out / "notes").mkdir()
    (out / "notes" / "data.txt").write_text("precious too")
    _write(out, {"index.html": "two"})
    assert (out / "index.html").read_text() == "two"
    assert not (out / "old.png").exists()  # ours, no longer written: removed
    assert (out / "my_settings.json").read_text() == "precious"
    assert (out / "notes" / "data.txt").read_text() == "precious too"
    assert set(read_manifest(out)) == {"index.html"}
    assert _hidden_leftovers(tmp_path) == []


def test_a_foreign_file_with_an_output_name_is_refused_and_kept(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "index.html").write_text("the user's own page")
    tmp = new_sibling(out)
    (tmp / "index.html").write_text("report")
    with pytest.raises(ValueError, match=r"holds index.html, which this command did not"):
        replace_directory(tmp, out)
    assert (out / "index.html").read_text() == "the user's own page"
    assert sorted(p.name for p in out.iterdir()) == ["index.html"]
    with pytest.raises(ValueError, match=r"holds index\.html"):
        new_sibling(out, ("index.html",))  # the early check, before any work


def test_an_own_file_the_user_edited_is_no_longer_ours(tmp_path):
    out = tmp_path / "out"
    _write(out, {"index.html": "one", "fig.png": "figure"})
    (out / "index.html").write_text("edited by hand")
    tmp = new_sibling(out)
    (tmp / "index.html").write_text("two")
    with pytest.raises(ValueError, match=r"holds index\.html"):
        replace_directory(tmp, out)
    assert (out / "index.html").read_text() == "edited by hand"
    # Not written again: the edited file stays, even though the old manifest lists it.
    (out / "fig.png").write_text("edited too")
    _write(out, {"other.txt": "x"})
    assert (out / "fig.png").read_text() == "edited too"
    assert (out / "index.html").read_text() == "edited by hand"


@pytest.mark.parametrize("kind", ["symlink", "fifo", "directory"])
def test_special_entries_with_an_output_name_are_refused(tmp_path, kind):
    out = tmp_path / "out"
    out.mkdir()
    target = tmp_path / "elsewhere.txt"
    target.write_text("keep")
    if kind == "symlink":
        (out / "index.html").symlink_to(target)
    elif kind == "fifo":
        os.mkfifo(out / "index.html")
    else:
        (out / "index.html").mkdir()
    tmp = new_sibling(out)
    (tmp / "index.html").write_text("report")
    with pytest.raises(ValueError, match=r"holds index\.html"):
        replace_directory(tmp, out)
    assert target.read_text() == "keep"
    assert os.path.lexists(out / "index.html")


def test_a_manifest_cannot_claim_a_users_file(tmp_path):
    # A forged or stale manifest entry whose hash does not match is not ownership.
    out = tmp_path / "out"
    out.mkdir()
    (out / "thesis.png").write_text("years of work")
    (out / MANIFEST).write_text(json.dumps({"files": {"thesis.png": {"size": 1,
                                                                      "sha256": "0" * 64}}}))
    _write(out, {"index.html": "x"})
    assert (out / "thesis.png").read_text() == "years of work"


def test_failed_move_puts_the_old_output_back(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _write(out, {"index.html": "old", "a.txt": "old a"})
    tmp = new_sibling(out)
    (tmp / "index.html").write_text("new")
    (tmp / "a.txt").write_text("new a")
    real_replace = os.replace
    calls = []

    def replace(source, target):
        calls.append(source)
        if len(calls) == 5:  # in the middle of moving the new files in
            raise OSError("disk full")
        return real_replace(source, target)

    monkeypatch.setattr(output_directory.os, "replace", replace)
    with pytest.raises(ValueError, match=r"^out: cannot write .* \(disk full\)"):
        replace_directory(tmp, out)
    monkeypatch.undo()
    assert (out / "index.html").read_text() == "old"
    assert (out / "a.txt").read_text() == "old a"
    assert set(read_manifest(out)) == {"index.html", "a.txt"}
    assert not [p for p in tmp_path.iterdir() if ".old." in p.name]


def test_out_must_be_a_directory(tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(ValueError, match="out must be a directory"):
        new_sibling(target)


def test_codegen_keeps_the_files_of_the_defect_report(tmp_path, capsys):
    """Issue: bench_results_2024.csv, mylib.o and benchmarks/data.txt were deleted."""
    from workbench.cli import main
    out = tmp_path / "project"
    (out / "benchmarks").mkdir(parents=True)
    user = {"bench_results_2024.csv": "a,b", "mylib.o": "\x7fELF",
            "benchmarks/data.txt": "data"}
    for name, text in user.items():
        (out / name).write_text(text)
    assert main(["codegen", "--out", str(out)]) == 0
    assert main(["codegen", "--out", str(out), "--k1", "12"]) == 0  # a rerun
    for name, text in user.items():
        assert (out / name).read_text() == text
    assert (out / "adaptive_controller.h").exists() and (out / MANIFEST).exists()
    # A file the user put under an output's name stops the command before any work.
    other = tmp_path / "other"
    other.mkdir()
    (other / "Makefile").write_text("all:\n\techo mine\n")
    assert main(["codegen", "--out", str(other)]) == 2
    assert "holds Makefile" in capsys.readouterr().err
    assert sorted(p.name for p in other.iterdir()) == ["Makefile"]
    assert _hidden_leftovers(tmp_path) == []


@pytest.mark.parametrize("entry", ["../victim.txt", "/ABSOLUTE", "sub/../../victim.txt",
                                   "./victim.txt", "link/victim.txt"])
def test_a_manifest_cannot_reach_outside_its_directory(tmp_path, entry):
    import hashlib
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "out"
    _write(out, {"index.html": "x"})
    (out / "link").symlink_to(tmp_path)
    target = str(victim) if entry == "/ABSOLUTE" else entry
    record = {"size": victim.stat().st_size,
              "sha256": hashlib.sha256(victim.read_bytes()).hexdigest()}
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["files"][target] = record
    (out / MANIFEST).write_text(json.dumps(manifest))
    assert target not in read_manifest(out)
    _write(out, {"index.html": "y"})  # would delete a stale own file
    assert victim.read_text() == "keep me"


@pytest.mark.parametrize("kind", ["directory", "symlink"])
def test_a_users_entry_named_like_the_manifest_is_refused(tmp_path, kind):
    out = tmp_path / "out"
    out.mkdir()
    if kind == "directory":
        (out / MANIFEST).mkdir()
        (out / MANIFEST / "data.txt").write_text("keep")
    else:
        (tmp_path / "elsewhere").write_text("keep")
        (out / MANIFEST).symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ValueError, match=r"holds \.workbench-manifest\.json"):
        _write(out, {"index.html": "x"})
    assert os.path.lexists(out / MANIFEST)
    if kind == "directory":
        assert (out / MANIFEST / "data.txt").read_text() == "keep"


def test_existing_output_is_built_inside_it_and_a_concurrent_creation_merges(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    tmp = new_sibling(out)
    assert tmp.parent == out.resolve()  # same file system as the target, even a mount
    (tmp / "index.html").write_text("x")
    replace_directory(tmp, out)
    assert (out / "index.html").read_text() == "x" and not _hidden_leftovers(out)[1:]
    # Another run created the directory between our check and our rename.
    new = tmp_path / "new"
    tmp = new_sibling(new)
    (tmp / "a.txt").write_text("ours")
    new.mkdir()
    (new / "b.txt").write_text("theirs")
    replace_directory(tmp, new)
    assert (new / "a.txt").read_text() == "ours" and (new / "b.txt").read_text() == "theirs"


def test_unwritable_targets_are_one_line_errors(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(ValueError, match=r"^out"):
        new_sibling(afile / "sub")
    with pytest.raises(ValueError, match=r"^out: cannot write"):
        new_sibling(tmp_path / ("x" * 300))


def test_codegen_verify_builds_in_a_copy(tmp_path, capsys):
    from workbench.cli import main
    out = tmp_path / "pkg"
    out.mkdir()
    (out / "demo").write_text("#!/bin/sh\necho the user's own demo\n")
    assert main(["codegen", "--out", str(out), "--duration", "1.2", "--verify"]) == 0
    assert (out / "demo").read_text().startswith("#!/bin/sh")
    assert not list(out.glob("*.o")) and not (out / "demo_float").exists()
    assert "relative gap" in capsys.readouterr().out
