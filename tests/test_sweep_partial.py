"""A sweep's partial directory (``OUT.partial/``) is read only as far as it is this sweep's:
every file is checked before any run, none is read if it could block or is too large, and
anything else is one ``error: out: …`` line naming the file (exit 2) — never a traceback,
never a Dataset with other numbers, never a file of the user's removed."""

from __future__ import annotations

import json
import os
import shutil
import threading
import uuid
from pathlib import Path

import numpy as np
import pytest
from conftest import needs_compiler
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from workbench.cli import main
from workbench.core import output_file
from workbench.explore import sweep as sweep_module
from workbench.explore.sweep import SweepSpec, parse_axis, run_sweep

pytestmark = needs_compiler

MASSES = "m_s=250,275,300,325,350,375,400,425,450"  # nine points: nine chunks of one
ARGV = ["sweep", "--controller", "skyhook", "--values", MASSES, "--duration", "0.5"]
COMMAND = "workbench sweep …"
MARKER = "sweep.json"  # the partial directory's marker (its key and spec)


def the_spec() -> SweepSpec:
    """The spec the command line builds from ``ARGV``."""
    return SweepSpec(controllers=("skyhook",), backend="c",
                     axes=(parse_axis("values", MASSES),), fixed={"duration": 0.5})


def _interrupted_sweep(directory: Path, stop_after_chunks: int | None) -> Path:
    """``directory/s.nc.partial`` of a sweep stopped (as by Ctrl-C) after that many saved
    chunks, or (None) when it was about to write ``s.nc``: every chunk saved."""
    saved = []
    real_save, real_write = sweep_module._save_chunk, output_file.write_file

    def save(partial, index, rows):
        if stop_after_chunks is not None and len(saved) == stop_after_chunks:
            raise KeyboardInterrupt
        real_save(partial, index, rows)
        saved.append(index)

    def write(path, *args, **kwargs):
        if Path(path).name == "s.nc":
            raise KeyboardInterrupt
        return real_write(path, *args, **kwargs)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(sweep_module, "_save_chunk", save)
        patch.setattr(output_file, "write_file", write)
        with pytest.raises(KeyboardInterrupt):
            run_sweep(the_spec(), directory / "s.nc", workers=1, command=COMMAND)
    assert not (directory / "s.nc").exists()
    return directory / "s.nc.partial"


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """The whole sweep's file, a partial directory of three chunks, one of all nine."""
    root = tmp_path_factory.mktemp("partials")
    run_sweep(the_spec(), root / "whole.nc", command=COMMAND)
    (root / "three").mkdir()
    (root / "all").mkdir()
    return {"whole": (root / "whole.nc").read_bytes(),
            "three": _interrupted_sweep(root / "three", 3),
            "all": _interrupted_sweep(root / "all", None)}


def _copy(source: Path, directory: Path) -> Path:
    """A copy of the partial directory ``source`` as ``directory/s.nc.partial``."""
    target = directory / "s.nc.partial"
    shutil.copytree(source, target, symlinks=True)
    return target


def _resume_command(directory: Path, capsys) -> tuple[int, list[str]]:
    status = main([*ARGV, "--out", str(directory / "s.nc"), "--resume"])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return status, err.strip().splitlines()


def _chunk_rows(partial: Path, index: int) -> list:
    return json.loads((partial / f"chunk-{index:06d}.json").read_text())["rows"]


def _forged(partial: Path, index: int, rows: list, chunk: int | None = None,
            key: str | None = None) -> str:
    """A chunk document with a valid checksum over ``rows`` (what a forger or a bug could
    write): the checks of the rows themselves must still hold."""
    body = {"sweep": key or json.loads((partial / MARKER).read_text())["key"],
            "chunk": index if chunk is None else chunk, "rows": rows}
    return json.dumps({**body, "sha256": sweep_module._digest(body)})


def _without(rows: list, key: str) -> list:
    return [{k: v for k, v in row.items() if k != key} for row in rows]


def _changed(rows: list, key: str, value) -> list:
    return [{**row, key: value} for row in rows]


def _metric_removed(partial: Path) -> str:
    """The review's payload: one metric key removed from one chunk's rows (wherever the
    file keeps them)."""
    def without(value):
        if isinstance(value, dict):
            return {k: without(v) for k, v in value.items() if k != "vdv_sprung_acc"}
        return [without(v) for v in value] if isinstance(value, list) else value
    return json.dumps(without(json.loads((partial / "chunk-000001.json").read_text())))


PAYLOADS = {
    "a metric removed": _metric_removed,
    "a list of numbers": lambda p: "[1, 2]",
    "garbage": lambda p: "garbage",
    "random bytes": lambda p: bytes(np.random.default_rng(5).integers(0, 256, 3000,
                                                                       dtype=np.uint8)),
    "empty": lambda p: "",
    "NaN": lambda p: (p / "chunk-000001.json").read_text().replace("null", "NaN", 1),
    "-Infinity": lambda p: (p / "chunk-000001.json").read_text().replace(
        '"settling_time": 0.0', '"settling_time": -Infinity'),
    "a value edited": lambda p: (p / "chunk-000001.json").read_text().replace(
        '"settling_time": 0.0', '"settling_time": 0.5'),
    "deeply nested": lambda p: "[" * 1500 + "]" * 1500,  # within the size cap
    "a chunk of another sweep": lambda p: _forged(p, 1, _chunk_rows(p, 1), key="0" * 16),
    "another chunk's rows": lambda p: _forged(p, 1, _chunk_rows(p, 2)),
    "another chunk's number": lambda p: _forged(p, 1, _chunk_rows(p, 1), chunk=2),
    "forged without a key": lambda p: _forged(p, 1, _without(_chunk_rows(p, 1),
                                                             "diverged_at")),
    "forged with an extra key": lambda p: _forged(p, 1, _changed(_chunk_rows(p, 1),
                                                                 "comfort", "good")),
    "forged with a string": lambda p: _forged(p, 1, _changed(_chunk_rows(p, 1),
                                                             "rms_sprung_acc", "0.1")),
    "forged with an integer flag": lambda p: _forged(p, 1, _changed(_chunk_rows(p, 1),
                                                                    "diverged", 0)),
    "forged negative": lambda p: _forged(p, 1, _changed(_chunk_rows(p, 1),
                                                        "rms_sprung_acc", -1.0)),
    "forged index": lambda p: _forged(p, 1, _changed(_chunk_rows(p, 1), "index", [0, -8])),
    "forged divergence": lambda p: _forged(p, 1, _changed(_chunk_rows(p, 1), "diverged",
                                                          True)),
    "forged empty rows": lambda p: _forged(p, 1, []),
}


@pytest.mark.parametrize("payload", PAYLOADS)
def test_a_bad_chunk_is_one_error_line_before_any_run(payload, made, tmp_path, capsys,
                                                      monkeypatch):
    partial = _copy(made["three"], tmp_path)
    content = PAYLOADS[payload](partial)
    path = partial / "chunk-000001.json"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    before = sorted(os.listdir(partial))
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    status, err = _resume_command(tmp_path, capsys)
    assert status == 2 and err[-1].startswith(
        f"error: out: {path} is not a chunk of this sweep ("), err
    assert sum(line.startswith("error:") for line in err) == 1
    assert sorted(os.listdir(partial)) == before and not (tmp_path / "s.nc").exists()


def _chunk_replaced_by(kind: str, partial: Path) -> Path:
    path = partial / "chunk-000001.json"
    if kind == "directory":
        path.unlink()
        path.mkdir()
    elif kind == "symlink to a valid chunk":
        path.rename(partial.parent / "elsewhere.json")
        path.symlink_to(partial.parent / "elsewhere.json")
    elif kind == "huge":
        with open(path, "r+b") as handle:
            handle.truncate(2**33)  # sparse: 8 GiB that read() would try to hold
    elif kind == "badly named":
        path = partial / "chunk-abc.json"
        path.write_text("[]")
    elif kind == "unpadded name":
        path = partial / "chunk-1.json"
        shutil.copy(partial / "chunk-000001.json", path)
    elif kind == "beyond the last chunk":
        path = partial / "chunk-000009.json"
        shutil.copy(partial / "chunk-000001.json", path)
    elif kind == "a duplicate":
        path = partial / "chunk-000005.json"
        shutil.copy(partial / "chunk-000001.json", path)
    return path


@pytest.mark.parametrize("kind", ["directory", "symlink to a valid chunk", "huge",
                                  "badly named", "unpadded name", "beyond the last chunk",
                                  "a duplicate"])
def test_a_chunk_that_is_no_chunk_file_is_one_error_line(kind, made, tmp_path, capsys,
                                                         monkeypatch):
    partial = _copy(made["three"], tmp_path)
    path = _chunk_replaced_by(kind, partial)
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    status, err = _resume_command(tmp_path, capsys)
    assert status == 2 and err[-1].startswith(
        f"error: out: {path} is not a chunk of this sweep ("), err
    assert os.path.lexists(path)


class _WaitingWriter:
    """The writing end of a FIFO, opened by a thread: it gets past ``open`` only once
    somebody opens the FIFO for reading — so whether the sweep did is an event."""

    def __init__(self, fifo: Path) -> None:
        self.fifo, self.opened = fifo, threading.Event()
        self.thread = threading.Thread(target=self._write, daemon=True)
        self.thread.start()

    def _write(self) -> None:
        fd = os.open(self.fifo, os.O_WRONLY)
        self.opened.set()
        try:
            os.write(fd, b"{")
        finally:
            os.close(fd)

    def release(self) -> bool:
        """Whether a reader had opened the FIFO; then lets the thread finish."""
        had = self.opened.is_set()
        reader = os.open(self.fifo, os.O_RDONLY | os.O_NONBLOCK)
        try:
            self.opened.wait()
            self.thread.join()
        finally:
            os.close(reader)
        return had


@pytest.mark.parametrize("name", [MARKER, "chunk-000001.json"])
def test_a_fifo_in_the_partial_directory_is_never_opened(name, made, tmp_path, capsys,
                                                         monkeypatch):
    partial = _copy(made["three"], tmp_path)
    fifo = partial / name
    fifo.unlink()
    os.mkfifo(fifo)
    writer = _WaitingWriter(fifo)
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    try:
        status, err = _resume_command(tmp_path, capsys)
    finally:
        opened = writer.release()
    assert not opened, "the sweep opened the FIFO (it would block without a writer)"
    expected = (f"error: out: {partial} exists and is not a sweep's partial directory "
                f"({MARKER}: a FIFO" if name == MARKER else
                f"error: out: {fifo} is not a chunk of this sweep (a FIFO")
    assert status == 2 and err[-1].startswith(expected), err


@pytest.mark.parametrize("kind", ["file", "fifo", "symlink", "dangling symlink"])
def test_a_partial_path_that_is_no_directory_is_refused_and_kept(kind, made, tmp_path,
                                                                 capsys, monkeypatch):
    path = tmp_path / "s.nc.partial"
    if kind == "file":
        path.write_text("mine")
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "symlink":  # to a valid partial directory elsewhere
        (tmp_path / "elsewhere").mkdir()
        path.symlink_to(_copy(made["three"], tmp_path / "elsewhere"))
    else:
        path.symlink_to(tmp_path / "nowhere")
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    for resume in ([], ["--resume"]):
        status = main([*ARGV, "--out", str(tmp_path / "s.nc"), *resume])
        err = capsys.readouterr().err.strip().splitlines()
        assert status == 2 and err[-1].startswith(
            f"error: out: {path} exists and is not a sweep's partial directory"), err
    assert os.path.lexists(path) and not (tmp_path / "s.nc").exists()


def test_a_resume_keeps_the_users_files_and_removes_its_own(made, tmp_path):
    partial = _copy(made["three"], tmp_path)
    (partial / "notes.txt").write_text("mine")
    leftover = partial / ".chunk-000004.json.abc123.tmp"  # of a killed run
    leftover.write_text("half")
    run_sweep(the_spec(), tmp_path / "s.nc", resume=True, workers=1, command=COMMAND)
    assert (tmp_path / "s.nc").read_bytes() == made["whole"]
    assert os.listdir(partial) == ["notes.txt"]


def test_a_worker_of_another_version_is_refused(tmp_path, monkeypatch):
    # Rows that miss a metric (a worker running another version of the workbench) made a
    # file without that variable; now they are checked as a chunk file is.
    real = sweep_module._run_chunk

    def older(spec, points):
        return _without(real(spec, points), "mtvv_sprung_acc")
    monkeypatch.setattr(sweep_module, "_run_chunk", older)
    with pytest.raises(ValueError, match=r"^scheduler: a worker returned chunk \d+ in "
                                         r"another form \(a row without mtvv_sprung_acc\)"):
        run_sweep(the_spec(), tmp_path / "s.nc", workers=1)
    assert not (tmp_path / "s.nc").exists() and not (tmp_path / "s.nc.partial").exists()


def test_a_csv_inside_the_partial_directory_is_refused_before_any_run(made, tmp_path,
                                                                      monkeypatch):
    partial = _copy(made["three"], tmp_path)
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    for csv in (partial / "t.csv", partial / "chunk-000000.json", partial):
        with pytest.raises(ValueError, match=r"^csv: must not be .* or inside it"):
            run_sweep(the_spec(), tmp_path / "s.nc", csv=csv, resume=True)
    assert (partial / "chunk-000000.json").is_file() and not (partial / "t.csv").exists()


# -- fuzz: whatever a chunk file or the marker holds -------------------------------------------

JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.text(max_size=8)
                    | st.floats(allow_nan=False, allow_infinity=False),
                    lambda inner: st.lists(inner, max_size=4)
                    | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=30)
#: Strings a chunk document holds, and the near misses of its keys.
WORDS = st.sampled_from(["index", "rows", "sweep", "chunk", "sha256", "diverged",
                         "diverged_at", "rms_sprung_acc", "tire_load_ok", "NaN", ""])


def _paths(document, prefix=()):
    """Every path to a value inside a JSON document."""
    yield prefix
    if isinstance(document, dict):
        for k, v in document.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(document, list):
        for i, v in enumerate(document):
            yield from _paths(v, (*prefix, i))


def _mutated(document, path, value, delete: bool):
    """``document`` with the value at ``path`` replaced by ``value`` (or removed)."""
    if not path:
        return value
    copy = json.loads(json.dumps(document))
    parent = copy
    for step in path[:-1]:
        parent = parent[step]
    if delete:
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    return copy


@st.composite
def chunk_contents(draw, valid_text: str):
    """Bytes for a chunk file: anything, any JSON, or the valid document with one place
    replaced or removed (its checksum kept, or recomputed as a forger would)."""
    kind = draw(st.sampled_from(["bytes", "json", "mutation", "forged mutation", "same"]))
    if kind == "bytes":
        return draw(st.binary(max_size=300))
    if kind == "json":
        return json.dumps(draw(JSON)).encode()
    document = json.loads(valid_text)
    if kind == "same":
        return valid_text.encode()
    path = draw(st.sampled_from(list(_paths(document))))
    delete = bool(path) and draw(st.booleans())
    value = draw(JSON | WORDS | st.just(float("nan")) | st.just(float("inf")))
    changed = _mutated(document, path, value, delete)
    if kind == "forged mutation" and isinstance(changed, dict) and {
            "sweep", "chunk", "rows"} <= changed.keys():
        body = {k: changed[k] for k in ("sweep", "chunk", "rows")}
        try:
            changed["sha256"] = sweep_module._digest(body)
        except (TypeError, ValueError):
            pass
    return json.dumps(changed).encode()


def _resume_or_refuse(made, name: str, content: bytes, base: Path) -> None:
    """Resume the all-chunks partial with ``name`` holding ``content``: the file of the
    whole sweep, or one ``ValueError`` naming ``out`` and that file."""
    directory = base / uuid.uuid4().hex
    directory.mkdir()
    partial = _copy(made["all"], directory)
    (partial / name).write_bytes(content)
    try:
        dataset = run_sweep(the_spec(), directory / "s.nc", resume=True, workers=1,
                            command=COMMAND)
    except ValueError as exc:
        message = str(exc)
        event(f"refused: {message.split(' (', 1)[-1][:24]}")
        if name == MARKER:
            assert message.startswith((f"out: {partial} exists and is not a sweep's partial "
                                       "directory (", f"out: {partial} belongs to a sweep "
                                       "with other arguments")), message
        else:
            assert message.startswith(f"out: {partial / name} is not a chunk of this sweep "
                                      "("), message
        assert "\n" not in message and not (directory / "s.nc").exists()
        assert (partial / name).exists()
    else:
        # Accepted: then it is exactly what the sweep computed, or rows a forger made that
        # a run could have produced (each value of its type, in its range).
        whole = (directory / "s.nc").read_bytes() == made["whole"]
        forged = name != MARKER and json.loads(content)["sha256"] != json.loads(
            (made["all"] / name).read_text())["sha256"]
        assert whole or forged
        event("resumed: the whole sweep's file" if whole else "resumed: forged rows")
        assert dataset.sizes["m_s"] == 9 and set(dataset.data_vars) == set(
            sweep_module.ROW_KEYS)
    finally:
        shutil.rmtree(directory)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.data_too_large])
@given(data=st.data())
def test_fuzz_chunk_files_resume_correctly_or_are_refused(data, made, tmp_path_factory):
    valid = (made["all"] / "chunk-000001.json").read_text()
    content = data.draw(chunk_contents(valid))
    _resume_or_refuse(made, "chunk-000001.json", content, tmp_path_factory.getbasetemp())


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(content=st.binary(max_size=200) | JSON.map(lambda v: json.dumps(v).encode())
       | st.dictionaries(WORDS, JSON, max_size=3).map(lambda v: json.dumps(v).encode()))
def test_fuzz_the_marker_resumes_correctly_or_is_refused(content, made, tmp_path_factory):
    _resume_or_refuse(made, MARKER, content, tmp_path_factory.getbasetemp())
