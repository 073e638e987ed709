"""Generated C against the symbolic model; the embedded package builds, runs and is clean."""

import os
import shutil
import subprocess

import pytest

from workbench.codegen import (
    CompilerNotFoundError,
    build_library,
    find_compiler,
    verify_generated_c,
)
from workbench.controllers import CONTROLLERS
from workbench.package import PACKAGE_FILES, build_demo, run_demo, write_package
from workbench.params import ControllerGains, SimulationSettings, Vehicle
from workbench.simulation import simulate

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")


@pytest.mark.parametrize("name", ["adaptive", "adaptive-nocomp"])
def test_generated_c_matches_sympy_at_random_points(name):
    # Compiled generated C against the sympy model evaluated by mpmath (30 digits).
    worst = verify_generated_c(points=1000, controller=name)
    assert set(worst) == {"wb_plant", "wb_outputs", "wb_control", "wb_adapt"}
    assert max(worst.values()) < 1e-12, worst


def test_compiled_library_is_cached(monkeypatch):
    settings = SimulationSettings(duration=0.1)
    build_library(CONTROLLERS["adaptive"], Vehicle(), ControllerGains(), settings)
    build_library.cache_clear()
    calls = []
    real_run = subprocess.run

    def spy(cmd, *a, **k):
        calls.append(cmd)
        return real_run(cmd, *a, **k)

    monkeypatch.setattr(subprocess, "run", spy)
    build_library(CONTROLLERS["adaptive"], Vehicle(), ControllerGains(), settings)
    assert not [c for c in calls if "-shared" in c], "recompiled an unchanged source"


def test_no_compiler_is_a_clear_error(monkeypatch, capsys):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(CompilerNotFoundError, match="no C compiler found"):
        find_compiler()
    from workbench.cli import main
    build_library.cache_clear()
    code = main(["simulate", "--backend", "c", "--duration", "0.1", "--k1", "11"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no C compiler found")


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    return write_package(tmp_path_factory.mktemp("pkg") / "controller")


def test_package_is_complete_and_demo_matches_python(package):
    assert sorted(p.name for p in package.iterdir()) == sorted(PACKAGE_FILES)
    demo = run_demo(build_demo(package, "demo"))
    reference = simulate("adaptive", "bump").metrics()["rms_sprung_acc"]
    assert demo["rms_sprung_acc"] == pytest.approx(reference, rel=1e-9)
    assert demo["sizeof_wb_ctrl_real"] == 8


def test_float_build(package):
    single = run_demo(build_demo(package, "demo_float"))
    reference = simulate("adaptive", "bump").metrics()["rms_sprung_acc"]
    assert single["sizeof_wb_ctrl_real"] == 4
    error = abs(single["rms_sprung_acc"] / reference - 1)
    assert 0 < error < 1e-4  # single precision differs, but only slightly


def test_package_sources_are_clean(package, tmp_path):
    sources = [package / n for n in PACKAGE_FILES if n.endswith(".c")]
    text = "\n".join(p.read_text() for p in sources + [package / n for n in PACKAGE_FILES
                                                       if n.endswith(".h")])
    for word in ("malloc", "calloc", "realloc", "free("):
        assert word not in text
    cc = find_compiler()
    for real in ("double", "float"):
        for source in sources:
            obj = tmp_path / f"{source.stem}-{real}.o"
            done = subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Wno-unused-parameter",
                                   "-Werror", f"-Dwb_ctrl_real={real}", "-c", str(source),
                                   "-o", str(obj)], capture_output=True, text=True)
            assert done.returncode == 0, done.stderr
            if shutil.which("nm"):
                symbols = subprocess.run(["nm", str(obj)], capture_output=True,
                                         text=True).stdout.split("\n")
                writable = [s for s in symbols if len(s.split()) == 3
                            and s.split()[1] in "bBdDcCgGsS"]
                assert not writable, f"writable static state in {source.name}: {writable}"
                undefined = {s.split()[-1] for s in symbols if " U " in s}
                assert not undefined & {"malloc", "calloc", "realloc", "free"}


@pytest.mark.slow
def test_demo_under_sanitizers(package, tmp_path):
    copy = tmp_path / "asan"
    shutil.copytree(package, copy)
    subprocess.run(["make", "-s", "-C", str(copy), "clean"], check=True)
    flags = "-O1 -g -fsanitize=address,undefined -fno-omit-frame-pointer " \
            "-fno-sanitize-recover=all"
    try:
        demo = build_demo(copy, "demo", extra_cflags=flags)
    except RuntimeError as exc:  # toolchain without the sanitizer runtimes
        pytest.skip(f"sanitizers unavailable: {exc}")
    env = {**os.environ, "ASAN_OPTIONS": "detect_leaks=1"}
    done = subprocess.run([str(demo)], capture_output=True, text=True, env=env)
    assert done.returncode == 0 and "runtime error" not in done.stderr, done.stderr
    assert "rms_sprung_acc=" in done.stdout


def test_write_package_refuses_passive_and_leaves_nothing(tmp_path):
    with pytest.raises(ValueError, match="controller must be an active one"):
        write_package(tmp_path / "p", "passive")
    assert list(tmp_path.iterdir()) == []


def test_codegen_command(tmp_path, capsys):
    from workbench.cli import main
    assert main(["codegen", "--out", str(tmp_path / "pkg"), "--tau", "0.005"]) == 0
    header = (tmp_path / "pkg" / "wb_controller.h").read_text()
    assert "#define WB_DELAY_STEPS 50 " in header
    assert main(["codegen", "--out", str(tmp_path / "x"), "--controller", "passive"]) == 2


def test_generated_controller_builds_without_defines(package, tmp_path):
    done = subprocess.run([find_compiler(), "-std=c99", "-Wall", "-Wextra",
                           "-Wno-unused-parameter", "-Werror", "-c",
                           str(package / "wb_control_gen.c"), "-o", str(tmp_path / "c.o")],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
