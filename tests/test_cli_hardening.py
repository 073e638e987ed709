"""The command line under hostile inputs and failing disks: one ``error:`` line naming the
option, exit status 2, no traceback, nothing a user owns lost, no debris.

Full disks are simulated in-process (``OSError(ENOSPC)`` from the writers' own system
calls, or casadi's silent truncation), so the tests run on any machine and as any user.
"""

import contextlib
import errno
import io
import json
import os
import shutil
import signal
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench import cli
from workbench.cli import main
from workbench.core import output_directory, output_file
from workbench.core.output_directory import MANIFEST
from workbench.report import build
from workbench.roads import profiles


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(code, err, *words):
    lines = err.strip().splitlines()
    return (code == 2 and len(lines) == 1 and lines[0].startswith("error: ")
            and "Traceback" not in err and all(w in lines[0] for w in words))


def debris(directory: Path) -> list[str]:
    """Temporary files and directories the writers make (``.NAME.*``), anywhere below."""
    return sorted(str(p.relative_to(directory)) for p in directory.rglob(".*")
                  if p.name != MANIFEST)


def no_space(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


# --- 5. a full disk: every output option, one line naming it -----------------------------

@pytest.fixture
def old_package(tmp_path, capsys):
    """A complete package from an earlier run, with its files' contents."""
    out = tmp_path / "pkg"
    assert main(["codegen", "--out", str(out)]) == 0
    capsys.readouterr()
    return out, {p.name: p.read_bytes() for p in out.iterdir()}


def test_codegen_on_a_full_disk_is_one_line_and_keeps_the_old_package(
        old_package, monkeypatch, capsys):
    out, before = old_package
    real = Path.write_text

    def write_text(self, *args, **kwargs):  # the package's own writes into its sibling
        if self.parent.name.startswith(".pkg."):
            no_space()
        return real(self, *args, **kwargs)
    monkeypatch.setattr(Path, "write_text", write_text)
    code, _, err = run(capsys, "codegen", "--out", str(out), "--k1", "12")
    assert one_error_line(code, err, f"out: cannot write {out.resolve()}",
                          "No space left on device"), err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert debris(out.parent) == []


def test_codegen_detects_casadis_silently_truncated_file(old_package, monkeypatch, capsys):
    # casadi's code generator writes a short or empty file on a full disk, without error.
    from workbench.codegen import package
    out, before = old_package
    real = package.generate_c

    def truncating(functions, stem, directory, **kwargs):
        real(functions, stem, directory, **kwargs)
        header = Path(directory) / f"{stem}.h"
        header.write_bytes(header.read_bytes()[:100])
    monkeypatch.setattr(package, "generate_c", truncating)
    code, _, err = run(capsys, "codegen", "--out", str(out), "--k1", "12")
    assert one_error_line(code, err, "out: cannot write", "incomplete wb_model.h"), err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert debris(out.parent) == []


class _Stub:
    """What table3 and compare return, without their minutes of simulations."""

    def to_csv(self):
        return "a,b\n1,2\n"

    def to_markdown(self):
        return "| a |\n"

    def to_dict(self):
        return {"a": 1}

    def to_json(self):
        return "{}"

    def findings(self):
        return []

    def figure(self):
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots()
        ax.plot([0, 1])
        return fig


SINGLE_FILE_OPTIONS = [
    (["road", "--out", "r.csv"], "out"),
    (["simulate", "--duration", "0.01", "--out", "s.csv"], "out"),
    (["simulate", "--duration", "0.01", "--out", "s.nc"], "out"),
    (["freq", "--controller", "skyhook", "--points", "20", "--out", "f.csv"], "out"),
    (["freq", "--controller", "skyhook", "--points", "20", "--plot", "f.png"], "plot"),
    (["freq", "--controller", "skyhook", "--points", "20", "--plot", "f.svg"], "plot"),
    (["table3", "--csv", "t.csv"], "csv"),
    (["compare", "--csv", "c.csv"], "csv"),
    (["compare", "--out", "c.png"], "out"),
]


@pytest.mark.parametrize("argv, option", SINGLE_FILE_OPTIONS,
                         ids=[" ".join(a) for a, _ in SINGLE_FILE_OPTIONS])
@pytest.mark.parametrize("failing", ["write", "fsync", "replace"])
def test_every_single_file_on_a_full_disk_names_its_option(tmp_path, monkeypatch, capsys,
                                                           argv, option, failing):
    from workbench.explore import compare
    from workbench.paper import table3
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(table3, "compute_table3", lambda *a, **k: _Stub())
    monkeypatch.setattr(compare, "compare", lambda *a, **k: _Stub())
    target = tmp_path / argv[-1]
    target.write_bytes(b"the previous output")
    if failing == "write":  # the data written through the temporary file's handle
        real = os.fdopen

        def fdopen(fd, mode="r", *args, **kwargs):
            handle = real(fd, mode, *args, **kwargs)
            handle.write = no_space
            return handle
        monkeypatch.setattr(output_file.os, "fdopen", fdopen)
    elif failing == "fsync":  # a file system that reports late (NFS, quotas)
        monkeypatch.setattr(output_file.os, "fsync", no_space)
    else:
        monkeypatch.setattr(output_file.os, "replace", no_space)
    code, _, err = run(capsys, *argv)
    assert one_error_line(code, err, f"{option}: cannot write {argv[-1]}",
                          "No space left on device"), err
    assert target.read_bytes() == b"the previous output"
    assert sorted(p.name for p in tmp_path.iterdir()) == [argv[-1]]


def test_reproduce_on_a_full_disk_names_out(tmp_path, monkeypatch, capsys):

    def write_report(out, **kwargs):
        with open(Path(out).parent / f".{Path(out).name}.x1", "w") as handle:
            handle.write = no_space
            handle.write("Table 3")  # write() on an open file: no file name
    monkeypatch.setattr(build, "write_report", write_report)
    code, _, err = run(capsys, "reproduce", "--out", str(tmp_path / "report"))
    assert one_error_line(code, err, "out: cannot write", "No space left on device"), err


def test_an_oserror_of_the_work_itself_is_not_blamed_on_out(tmp_path):
    # write_errors converts the output's errors only; another file's stays its own.
    with pytest.raises(FileNotFoundError):
        with output_directory.write_errors(tmp_path / "report", "out"):
            open(tmp_path / "elsewhere" / "input.txt")
    with pytest.raises(ValueError, match=r"^out: cannot write"):
        with output_directory.write_errors(tmp_path / "report", "out"):
            open(tmp_path / ".report.abc" / "index.html", "w")


@pytest.mark.parametrize("command", [["simulate", "--duration", "0.01"],
                                     ["simulate", "--duration", "0.01", "--json"],
                                     ["roots", "--count", "2"]])
def test_stdout_on_a_full_disk_is_one_line(command, monkeypatch, capsys):
    class Full(io.StringIO):
        def write(self, text):
            no_space()
    monkeypatch.setattr("sys.stdout", Full())
    code = main(command)
    err = capsys.readouterr().err
    assert one_error_line(code, err, "stdout: cannot write", "No space left on device"), err


@pytest.mark.parametrize("option", ["verify", "target"])
def test_codegen_without_a_usable_tmpdir(tmp_path, monkeypatch, capsys, option):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "no-such-tmp"))
    argv = ["codegen", "--out", str(tmp_path / "pkg")]
    argv += ["--verify"] if option == "verify" else ["--target", "cortex-m4f"]
    code, _, err = run(capsys, *argv)
    assert one_error_line(code, err, f"{option}: no scratch directory"), err
    assert (tmp_path / "pkg" / "adaptive_controller.c").is_file()  # the package itself: complete


def test_codegen_verify_with_a_full_tmpdir(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))

    def copytree(source, target, **kwargs):
        raise shutil.Error([(str(source), str(target), "[Errno 28] No space left on device")])
    monkeypatch.setattr(shutil, "copytree", copytree)
    code, _, err = run(capsys, "codegen", "--out", str(tmp_path / "pkg"), "--verify")
    assert one_error_line(code, err, "verify: cannot build in the scratch directory",
                          "No space left on device"), err
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("workbench-build-")]


def test_a_failing_demo_is_a_compiler_error_not_a_traceback(tmp_path):
    from workbench.codegen.compiler import CompilerError
    from workbench.codegen.package import run_demo
    demo = tmp_path / "demo"
    demo.write_text("#!/bin/sh\necho 'error: segmentation fault' >&2\nexit 139\n")
    demo.chmod(0o755)
    with pytest.raises(CompilerError, match=r"failed \(exit status 139\): error: segm"):
        run_demo(demo)
    demo.write_text("#!/bin/sh\necho hello\n")
    with pytest.raises(CompilerError, match="no key=value lines"):
        run_demo(demo)


# --- 10. memory that runs out anyway ---------------------------------------------------------

def test_memory_error_under_the_users_budget_is_one_line(tmp_path, monkeypatch, capsys):
    class Road:
        def sample(self, step, count):
            raise MemoryError("Unable to allocate 7.28 TiB for an array with shape "
                              "(1000000000001,) and data type int64")
    monkeypatch.setenv("WORKBENCH_MEMORY_BUDGET", "1e30")
    monkeypatch.setattr(profiles, "make_road", lambda *a, **k: Road())
    code, _, err = run(capsys, "road", "--out", str(tmp_path / "r.csv"), "--step", "1e-9",
                       "--duration", "1000")
    assert one_error_line(code, err, "out of memory", "Unable to allocate 7.28 TiB",
                          "$WORKBENCH_MEMORY_BUDGET=1e30"), err
    assert list(tmp_path.iterdir()) == []


# --- 11. number options: ASCII decimal notation only, every option of every command ------

LENIENT = ["１２", "1_0", "١٢", " 12\n", "nan", "inf", "1e-320", "4.9e-324", "0x10",
           "9" * 401, "1e99999", "+-1", "1.5.2", "\u200b1"]


def _number_options():
    """(command, option, type) of every option of every command whose value is a number."""
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    for name, sub in commands.items():
        for action in sub._actions:
            parse = action.type
            if parse is not None and getattr(parse, "__qualname__", "").split(".")[0] in (
                    "real", "integer") and parse.__module__ == "workbench.cli.option_types":
                yield name, action.option_strings[0], parse


NUMBER_OPTIONS = list(_number_options())


def test_no_option_parses_numbers_with_float_or_int():
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    for name, sub in commands.items():
        for action in sub._actions:
            assert action.type not in (int, float), (name, action.option_strings)
    assert len(NUMBER_OPTIONS) > 100  # the parameter flags of every command included


@pytest.mark.parametrize("text", LENIENT)
def test_every_number_option_refuses_what_float_and_int_would_take(text):
    for command, option, parse in NUMBER_OPTIONS:
        with pytest.raises(Exception) as caught:
            parse(text)
        message = str(caught.value)
        assert "\n" not in message and parse.__name__ in message, (command, option, message)


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--tau", "１２"], "argument --tau: tau must be a number in ASCII decimal"),
    (["simulate", "--tau", "1_0"], "argument --tau: tau must be a number in ASCII decimal"),
    (["simulate", "--tau", "1e-320"], "tau must be 0 or of magnitude >= 2.22507e-308"),
    (["margin", "--tau", "1e-320"], "tau must be 0 or of magnitude >= 2.22507e-308"),
    (["simulate", "--road", "iso-c", "--seed", "1_0"], "seed must be an integer in [0, 2^63"),
    (["simulate", "--repeat", "１"], "repeat must be an integer in [1, 1000]"),
    (["roots", "--count", "٣"], "count must be an integer in [1, 200]"),
    (["certify", "--order", "1_0"], "order must be an integer in [0, "),
    (["freq", "--points", "9" * 400], "points must be an integer in [2, 1000000000000] "
                                      "(got one of 400 digits)"),
    (["freq", "--points", "1"], "points must be an integer >= 2"),
    (["freq", "--pade-order", "1_0"], "pade_order must be an integer >= 1"),
    (["sweep", "--out", "s.nc", "--workers", "100000"], "workers must be an integer in [1, "),
    (["calibrate", "--threads", "1_0"], "threads must be an integer in [1, "),
    (["calibrate", "--budget", "１２"], "budget must be an integer in [4, 131072]"),
    (["calibrate", "--budget", "1_0"], "budget must be an integer in [4, 131072]"),
])
def test_lenient_numbers_are_one_error_line(tmp_path, monkeypatch, capsys, argv, words):
    from workbench.explore import sweep
    from workbench.lti import delay_certificate
    from workbench.paper import gain_fit
    monkeypatch.chdir(tmp_path)
    for module, name in ((gain_fit, "fit_gains"), (sweep, "_compute"),
                         (delay_certificate, "certify_loop")):  # (order 10: hours)
        monkeypatch.setattr(module, name, lambda *a, **k: pytest.fail("ran"))
    code, _, err = run(capsys, *argv)
    assert one_error_line(code, err, words), err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, words", [
    (["road", "--out", "r.txt"], "out: the road profile must end in .csv (got 'r.txt')"),
    (["compare", "--out", "c.txt"], "out: the figure must end in .png"),
    (["sweep", "--out", "s.csv"], "out: the sweep's file must end in .nc"),
    (["sweep", "--out", "s.nc", "--csv", "s.txt"], "csv: the table must end in .csv"),
    (["calibrate", "--out", "fit.txt"], "out: the result must end in .json"),
    (["calibrate", "--samples-out", "s.json"], "samples_out: the samples must end in .npz"),
])
def test_every_single_file_checks_its_suffix_before_any_work(tmp_path, monkeypatch, capsys,
                                                            argv, words):
    from workbench.explore import compare, sweep
    from workbench.paper import gain_fit
    monkeypatch.chdir(tmp_path)
    for module, name in ((compare, "compare"), (gain_fit, "fit_gains"), (sweep, "_compute"),
                         (profiles, "make_road")):
        monkeypatch.setattr(module, name, lambda *a, **k: pytest.fail("worked"))
    code, _, err = run(capsys, *argv)
    assert one_error_line(code, err, words), err
    assert list(tmp_path.iterdir()) == []


# --- 7. roots: tiny delays ----------------------------------------------------------------

def test_roots_refuses_a_delay_below_its_bound(capsys):
    code, _, err = run(capsys, "roots", "--tau", "1e-300")
    assert one_error_line(code, err, "tau must be in [1e-290, 100] s"), err


@pytest.mark.parametrize("json_output", [False, True])
def test_roots_without_any_root_found_is_no_verdict(capsys, json_output):
    # τ = 1e-200 s: inside the range, far below the loop's time scale; nothing resolved.
    code, out, err = run(capsys, "roots", "--tau", "1e-200", *(["--json"] * json_output))
    assert code == 0 and "Traceback" not in err, err
    if json_output:
        doc = json.loads(out)
        assert doc["stable"] is None and doc["verified"] is False and doc["reason"]
    else:
        assert "spectral abscissa none found: unverified" in out


# --- 6. certify --system: bounded JSON -----------------------------------------------------

@pytest.mark.parametrize("content, words", [
    ('{"A": [[' + "1" * 401 + ']], "Ad": [[0]]}', "a number of 401 characters"),
    ('{"A": [[' + "1" * 5000 + ']], "Ad": [[0]]}', "a number of 5000 characters"),
    ('{"A": [[' + "9" * 350 + ']], "Ad": [[0]]}', "must be a finite number"),
    ('{"A": ' + "[" * 100_000 + "]" * 100_000 + ', "Ad": [[0]]}', "nested 100001 levels"),
    ('{"A": [[NaN]], "Ad": [[0]]}', "NaN is not a JSON number"),
    ('{"A": [[-Infinity]], "Ad": [[0]]}', "-Infinity is not a JSON number"),
    ('{"A": [[1e-320]], "Ad": [[0]]}', "0 or of magnitude >= 2.22507e-308"),
    ('{"A": [[true]], "Ad": [[0]]}', "square list of lists of finite numbers"),
    ('{"A": [["1"]], "Ad": [[0]]}', "square list of lists of finite numbers"),
    ('[1, 2]', "must hold an object"),
    ('{"A": [[1]], "Ad": [[0]]', "is not JSON"),
    (b"\xff\xfe{}", "not UTF-8 text"),
    ("x" * 1_000_001, "larger than 1 MB"),
    ('{"A": ' + json.dumps(np.eye(13).tolist()) + ', "Ad": [[0]]}', "1 to 12 rows"),
])
def test_certify_system_files_are_bounded(tmp_path, capsys, content, words):
    path = tmp_path / "system.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    code, _, err = run(capsys, "certify", "--system", str(path))
    assert one_error_line(code, err, f"system: {str(path)!r}", words), err


def test_certify_system_that_is_no_regular_file(tmp_path, capsys):
    os.mkfifo(tmp_path / "fifo.json")  # would block a reader forever
    for path in (tmp_path / "fifo.json", tmp_path):
        code, _, err = run(capsys, "certify", "--system", str(path))
        assert one_error_line(code, err, "system: ", "not a readable file"), err


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False)
    | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
        st.sampled_from(["A", "Ad", "x"]), inner, max_size=3),
    max_leaves=30)
#: Near-systems: the two keys with square-ish lists of odd numbers.
_NUMBERS = st.one_of(st.integers(min_value=-10**420, max_value=10**420),
                     st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                     st.just("1"))
_NEAR = st.integers(1, 3).flatmap(lambda n: st.fixed_dictionaries({
    "A": st.lists(st.lists(_NUMBERS, min_size=n, max_size=n), min_size=n, max_size=n),
    "Ad": st.lists(st.lists(_NUMBERS, min_size=n, max_size=n), min_size=1, max_size=n)}))


def _certify_text(path: Path) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["certify", "--system", str(path), "--json"])
    return code, err.getvalue()


@pytest.fixture(scope="module")
def fuzz_dir():
    with tempfile.TemporaryDirectory() as directory:
        yield Path(directory)


def _stub_bound(a, ad, orders, rtol):  # the reading is under test, not the LMIs
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(ad)) and a.shape == ad.shape
    return {"bound": None, "orders": {}, "exact_margin": None, "reason": "stub"}


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(document=st.one_of(_JSON, _NEAR), raw=st.booleans())
def test_any_json_system_gives_a_result_or_one_error_line(fuzz_dir, document, raw):
    from workbench.lti import delay_certificate
    path = fuzz_dir / "system.json"
    text = json.dumps(document) if raw else json.dumps(document, indent=1)
    path.write_text(text)
    patch = pytest.MonkeyPatch()
    try:
        patch.setattr(delay_certificate, "certified_bound", _stub_bound)
        code, err = _certify_text(path)
    finally:
        patch.undo()
    assert code in (0, 2) and "Traceback" not in err, err
    if code == 2:
        assert one_error_line(code, err, "system: "), err


@settings(max_examples=150, deadline=None)
@given(data=st.binary(max_size=300))
def test_any_bytes_as_system_give_one_error_line(fuzz_dir, data):
    from workbench.lti import delay_certificate
    path = fuzz_dir / "bytes.json"
    path.write_bytes(data)
    patch = pytest.MonkeyPatch()
    try:
        patch.setattr(delay_certificate, "certified_bound", _stub_bound)
        code, err = _certify_text(path)
    finally:
        patch.undo()
    assert code in (0, 2) and "Traceback" not in err, err
    if code == 2:
        assert one_error_line(code, err, "system: "), err


# --- interrupts: codegen, freq, roots, certify -----------------------------------------------

def _interrupting(module, name):
    """``module.name`` replaced by a function that delivers SIGINT to this process when
    called (the handler of ``main`` raises at once: no timing involved)."""
    def interrupt(*args, **kwargs):
        signal.raise_signal(signal.SIGINT)
        pytest.fail("the interrupt did not end the command")
    return module, name, interrupt


@pytest.mark.parametrize("stage", ["_generate", "configuration_id"])
def test_codegen_interrupted_keeps_the_old_package_and_leaves_nothing(
        old_package, monkeypatch, capsys, stage):
    from workbench.codegen import package
    out, before = old_package
    monkeypatch.setattr(*_interrupting(package, stage))
    code, _, err = run(capsys, "codegen", "--out", str(out), "--k1", "12")
    assert code == 130 and err.strip() == "error: interrupted (SIGINT)", err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert debris(out.parent) == []


def test_freq_interrupted_while_writing_leaves_the_old_file(tmp_path, monkeypatch, capsys):
    from workbench.explore import exports
    target = tmp_path / "f.csv"
    target.write_text("the previous table")
    monkeypatch.setattr(*_interrupting(exports, "frequency_rows"))
    code, _, err = run(capsys, "freq", "--controller", "skyhook", "--points", "20",
                       "--out", str(target))
    assert code == 130 and "Traceback" not in err, err
    assert target.read_text() == "the previous table"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.csv"]


@pytest.mark.parametrize("argv, module, name", [
    (["roots"], "workbench.lti.spectral_roots", "_winding"),
    (["certify", "--controller", "skyhook", "--order", "0"],
     "workbench.lti.delay_certificate", "certify_loop"),
])
def test_roots_and_certify_interrupted_are_one_line(monkeypatch, capsys, argv, module, name):
    import importlib
    monkeypatch.setattr(*_interrupting(importlib.import_module(module), name))
    code, out, err = run(capsys, *argv)
    assert code == 130 and err.strip() == "error: interrupted (SIGINT)" and not out, err


# --- output directories: late write errors, manifests that are no manifests ----------------

def test_a_write_error_reported_at_fsync_stops_the_move(tmp_path, monkeypatch):
    out = tmp_path / "out"
    with output_directory.building(out) as tmp:
        (tmp / "index.html").write_text("old")
    monkeypatch.setattr(output_directory.os, "fsync",
                        lambda fd: (_ for _ in ()).throw(OSError(errno.EIO, "I/O error")))
    with pytest.raises(ValueError, match=r"^out: cannot write .* \(I/O error\)"):
        with output_directory.building(out) as tmp:
            (tmp / "index.html").write_text("new")
    assert (out / "index.html").read_text() == "old" and debris(tmp_path) == []


@pytest.mark.parametrize("manifest", [
    '{"files": ' + "[" * 100_000 + "]" * 100_000 + "}",  # RecursionError in json
    '{"files": {"a": {"size": ' + "9" * 5000 + ', "sha256": "x"}}}',  # int limit
    "\xff not text",
])
def test_a_manifest_that_cannot_be_read_owns_nothing(tmp_path, manifest):
    out = tmp_path / "out"
    out.mkdir()
    (out / "a").write_text("the user's")
    (out / MANIFEST).write_text(manifest, errors="surrogateescape")
    assert output_directory.read_manifest(out) == {}
    with pytest.raises(ValueError, match="holds a, which this command did not write"):
        with output_directory.building(out, ("a",)):
            pass
    assert (out / "a").read_text() == "the user's"


def test_a_huge_manifest_is_not_read(tmp_path, monkeypatch):
    out = tmp_path / "out"
    with output_directory.building(out) as tmp:
        (tmp / "a").write_text("ours")
    monkeypatch.setattr(output_directory, "MAX_MANIFEST_BYTES", 10)
    assert output_directory.read_manifest(out) == {}


@pytest.mark.parametrize("old, new, value", [("--seed", "--sample-seed", "3"),
                                             ("--workers", "--threads", "1")])
def test_a_renamed_calibrate_option_still_works_and_says_it_is_deprecated(
        monkeypatch, capsys, old, new, value):
    # One vocabulary: calibrate's sampler seed is --sample-seed (as in sweep) and its
    # threads --threads (sweep's --workers are its cluster's); the old names stay for a
    # release, each use one warning line, the same value reaching the fit.
    from workbench.paper import gain_fit
    seen = {}

    def fit(budget, sample_seed, **kwargs):
        seen.update(sample_seed=sample_seed, threads=kwargs["threads"])
        raise ValueError("stop here")
    monkeypatch.setattr(gain_fit, "fit_gains", fit)
    assert main(["calibrate", "--budget", "4", old, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == (f"warning: {old} is deprecated, use {new} (the old name goes in "
                      "0.3.0)")
    assert err[1:] == ["error: stop here"]
    through_old = dict(seen)
    assert main(["calibrate", "--budget", "4", new, value]) == 2
    assert capsys.readouterr().err.strip().splitlines() == ["error: stop here"]
    assert seen == through_old


def test_the_renamed_options_are_hidden_from_help_but_listed_in_the_changelog(capsys):
    from pathlib import Path
    with pytest.raises(SystemExit):
        main(["calibrate", "--help"])
    shown = capsys.readouterr().out
    changelog = (Path(__file__).resolve().parents[1] / "CHANGELOG.md").read_text()
    for old, new in (("--seed", "--sample-seed"), ("--workers", "--threads"),
                     ("--samples", "--samples-out")):
        assert f"{new} " in shown and f"{old} " not in shown
        assert f"`{old}`" in changelog and f"`{new}`" in changelog


@pytest.mark.parametrize("argv", [["--seed", "3", "--sample-seed", "5"],
                                  ["--sample-seed", "5", "--seed", "3"],
                                  ["--threads", "1", "--workers", "2"],
                                  ["--samples-out", "a.npz", "--samples", "b.npz"]])
def test_an_option_under_both_its_names_is_refused(capsys, argv):
    assert main(["calibrate", "--budget", "4", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "are one option" in err[-1]
    assert "give it once" in err[-1]
