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
from workbench.package import (
    MAX_PACKAGE_DELAY_STEPS,
    PACKAGE_FILES,
    build_demo,
    run_demo,
    write_package,
)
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
    # (a hidden file next to them is the output directory's bookkeeping, not the package's)
    assert sorted(p.name for p in package.iterdir() if not p.name.startswith(".")) \
        == sorted(PACKAGE_FILES)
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
                writable = {s.split()[2] for s in symbols if len(s.split()) == 3
                            and s.split()[1] in "bBdDcCgGsS"}
                # The demo is application code: its static array is the controller's ring
                # storage, and nothing else may be writable there.
                allowed = {"demo_ring"} if source.name == "demo.c" else set()
                assert writable == allowed, f"writable static state in {source.name}: " \
                                            f"{writable}"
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


def _check_storage_source() -> str:
    """A C program exercising wb_controller_init's storage checks (prints key=value)."""
    return r"""
#include <stdio.h>
#include "wb_controller.h"

#define STEPS (3L * WB_RING_SIZE + 7)
static wb_ctrl_real guarded[WB_RING_SIZE + 2]; /* the ring with a guard on each side */
static wb_ctrl_real exact[WB_RING_SIZE];       /* exactly WB_RING_SIZE (for sanitizers) */
static wb_ctrl_real sent[STEPS];

int main(void) {
  wb_controller c;
  wb_ctrl_real x[4] = {0.001, 0.01, 0.0005, 0.02}, ref[3] = {0, 0, 0}, arriving = 1, u;
  long k, late = 0;
  printf("ring_size=%d\n", WB_RING_SIZE);
  printf("ring_bytes=%d\n", (int)WB_RING_BYTES);
  printf("err_storage=%d\nerr_controller=%d\nok=%d\n", WB_ERR_STORAGE,
         WB_ERR_CONTROLLER, WB_OK);
  printf("null_storage=%d\n", wb_controller_init(&c, NULL, WB_RING_SIZE));
  u = wb_controller_step(&c, x, ref, &arriving);
  printf("not_ready_u=%g\nnot_ready_arriving=%g\n", (double)u, (double)arriving);
  printf("short_storage=%d\n", wb_controller_init(&c, exact, WB_RING_SIZE - 1));
  printf("zero_length=%d\n", wb_controller_init(&c, exact, 0));
  printf("null_controller=%d\n", wb_controller_init(NULL, exact, WB_RING_SIZE));
  printf("longer=%d\n", wb_controller_init(&c, guarded, WB_RING_SIZE + 2));
  printf("exact=%d\n", wb_controller_init(&c, exact, WB_RING_SIZE));
  for (k = 0; k < STEPS; ++k) { /* every arriving command is the one sent d periods ago */
    x[0] = (wb_ctrl_real)(1e-3 * (double)(k % 17));
    sent[k] = wb_controller_step(&c, x, ref, &arriving);
    if (arriving != (k >= WB_DELAY_STEPS ? sent[k - WB_DELAY_STEPS] : 0)) ++late;
  }
  printf("wrong_arrivals=%ld\nnonzero_command=%d\n", late, sent[STEPS - 1] != 0);
  guarded[0] = 12345; guarded[WB_RING_SIZE + 1] = 54321;
  printf("guarded=%d\n", wb_controller_init(&c, guarded + 1, WB_RING_SIZE));
  for (k = 0; k < STEPS; ++k) wb_controller_step(&c, x, ref, NULL);
  printf("guards_intact=%d\n", guarded[0] == 12345 && guarded[WB_RING_SIZE + 1] == 54321);
  return 0;
}
"""


def _compile(sources, include, executable, real: str) -> None:
    """Strict C99 build, under ASan and UBSan if the toolchain has their runtimes."""
    strict = [find_compiler(), "-std=c99", "-Wall", "-Wextra", "-Wno-unused-parameter",
              "-Werror", f"-Dwb_ctrl_real={real}", "-I", str(include)]
    sanitizers = ["-O1", "-g", "-fsanitize=address,undefined", "-fno-omit-frame-pointer",
                  "-fno-sanitize-recover=all"]
    for flags in (sanitizers, ["-O2"]):  # a real error fails both; then the second is shown
        done = subprocess.run([*strict, *flags, "-o", str(executable), *map(str, sources),
                               "-lm"], capture_output=True, text=True)
        if done.returncode == 0:
            return
    raise AssertionError(f"building {executable.name} failed:\n{done.stderr}")


@pytest.mark.parametrize("tau", [0.0, 0.005])
@pytest.mark.parametrize("real", ["double", "float"])
def test_init_checks_the_ring_storage(tau, real, tmp_path):
    package = write_package(tmp_path / "p", settings=SimulationSettings(tau=tau, duration=0.1))
    program = tmp_path / "check.c"
    program.write_text(_check_storage_source())
    exe = tmp_path / f"check_{real}"
    _compile([program, package / "wb_controller.c", package / "wb_control_gen.c"], package,
             exe, real)
    out = run_demo(exe)
    size = max(round(tau / 1e-4), 1)
    assert out["ring_size"] == size
    assert out["ring_bytes"] == size * (8 if real == "double" else 4)
    assert (out["ok"], out["err_storage"], out["err_controller"]) == (0, -1, -2)
    for case in ("null_storage", "short_storage", "zero_length"):
        assert out[case] == out["err_storage"], case
    assert out["null_controller"] == out["err_controller"]
    assert out["not_ready_u"] == 0 and out["not_ready_arriving"] == 0
    assert out["longer"] == out["exact"] == out["guarded"] == 0
    assert out["wrong_arrivals"] == 0 and out["nonzero_command"] == 1
    assert out["guards_intact"] == 1


@pytest.mark.parametrize(("dt", "control_period", "limit"),
                         [(1e-4, None, "10 s"), (1e-4, 1e-3, "100 s")])
def test_package_refuses_a_delay_line_beyond_the_cap(tmp_path, dt, control_period, limit):
    period = control_period or dt
    settings = SimulationSettings(dt=dt, control_period=control_period,
                                  tau=(MAX_PACKAGE_DELAY_STEPS + 1) * period, duration=0.1)
    with pytest.raises(ValueError) as caught:
        write_package(tmp_path / "p", settings=settings)
    message = str(caught.value)
    assert message.startswith(f"tau must be <= {limit} for the C package at control_period "
                              f"{period:g} s")
    assert f"at most {MAX_PACKAGE_DELAY_STEPS} periods" in message and "\n" not in message
    assert list(tmp_path.iterdir()) == []


def test_codegen_command_refuses_a_long_delay(tmp_path, capsys):
    from workbench.cli import main
    assert main(["codegen", "--out", str(tmp_path / "p"), "--tau", "110"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: tau must be <= 10 s"), err
    assert "got 110)" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_package_with_a_long_delay_line_runs_and_matches_python(tmp_path):
    # 50 000 periods in the ring (400 kB in double); the duration is long enough for the
    # commands sent during the bump (from 1 s) to reach the plant after tau = 5 s, and the
    # ring wraps once.
    settings = SimulationSettings(tau=5.0, duration=6.5)
    package = write_package(tmp_path / "p", settings=settings)
    assert "#define WB_DELAY_STEPS 50000 " in (package / "wb_controller.h").read_text()
    demo = run_demo(build_demo(package, "demo"))
    reference = simulate("adaptive", "bump", settings=settings).metrics()
    assert demo["rms_sprung_acc"] == pytest.approx(reference["rms_sprung_acc"], rel=1e-9)
    assert demo["max_suspension_travel"] == pytest.approx(reference["max_suspension_travel"],
                                                          rel=1e-9)
    # The delayed commands change the response (not a passive run in disguise).
    early = simulate("adaptive", "bump", settings=SimulationSettings(tau=5.0, duration=5.5))
    assert reference["rms_sprung_acc"] > 1.2 * early.metrics()["rms_sprung_acc"]
    single = run_demo(build_demo(package, "demo_float"))
    assert 0 < abs(single["rms_sprung_acc"] / reference["rms_sprung_acc"] - 1) < 1e-4


def test_package_at_the_cap_runs(tmp_path):
    settings = SimulationSettings(tau=MAX_PACKAGE_DELAY_STEPS * 1e-4, duration=0.01)
    package = write_package(tmp_path / "p", settings=settings)
    header = (package / "wb_controller.h").read_text()
    assert f"#define WB_DELAY_STEPS {MAX_PACKAGE_DELAY_STEPS} " in header
    assert run_demo(build_demo(package, "demo"))["rms_sprung_acc"] == 0  # before the bump
