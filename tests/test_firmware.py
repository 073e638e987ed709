"""The embedded package as firmware: single precision only on a Cortex-M4F, robust state,
the API's statuses, C++ linkage, precisions that cannot be mixed, adaptation in float."""

import functools
import math
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import needs_compiler

from workbench.closed_loop import ClosedLoop
from workbench.codegen.compiler import STRICT_FLAGS, compiler_command, generate_c, template
from workbench.codegen.firmware_build import (
    DOUBLE_HELPER,
    DOUBLE_HELPER_ERE,
    build_firmware,
    cross_compiler,
    instructions_per_step,
    qemu,
)
from workbench.codegen.firmware_source import (
    CASADI_OPTIONS,
    firmware_source,
    single_precision_literals,
    unused_parameters_cast,
)
from workbench.codegen.package import (
    build_demo,
    package_control_function,
    run_demo,
    write_package,
)
from workbench.core.params import SimulationSettings
from workbench.roads.profiles import make_road


def needs_tools(missing: bool, reason: str, required: bool | None = None):
    """A test's decorator: skip when a tool is ``missing`` — or, where the firmware tests
    are required (``WB_REQUIRE_FIRMWARE=1``, exported by ``.ci/run`` where it has or could
    install the toolchain), fail: a CI whose toolchain install failed must not pass by
    skipping them."""
    if required is None:
        required = os.environ.get("WB_REQUIRE_FIRMWARE") == "1"
    if not missing:
        return lambda test: test
    if not required:
        return pytest.mark.skip(reason=reason)

    def decorate(test):
        @functools.wraps(test)
        def failing(*args, **kwargs):
            pytest.fail(f"WB_REQUIRE_FIRMWARE=1, but {reason}")
        return failing
    return decorate


needs_arm = needs_tools(cross_compiler() is None,
                        "arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi and "
                        "libnewlib-arm-none-eabi; .ci/run installs them)")
needs_qemu = needs_tools(cross_compiler() is None or qemu() is None,
                         "qemu-arm (Debian: qemu-user) or arm-none-eabi-gcc not installed")
STRICT = list(STRICT_FLAGS)
#: Every built-in controller that commands a force.
ACTIVE = ["adaptive", "adaptive-nocomp", "skyhook", "lqr", "lqr-predictor"]


class _Packages:
    def __init__(self, root):
        self.root, self.built = root, {}

    def __call__(self, controller: str, precision: str):
        key = (controller, precision)
        if key not in self.built:
            self.built[key] = write_package(self.root / f"{controller}-{precision}",
                                            ClosedLoop.build(controller), precision)
        return self.built[key]


@pytest.fixture(scope="module")
def packages(tmp_path_factory):
    return _Packages(tmp_path_factory.mktemp("firmware"))


# ---------------------------------------------------------------- the source transformation

def test_single_precision_literals_leave_identifiers_comments_and_integers():
    code = 'a1=2.; b=1.5e-03*a1; c=3; d=1e5; /* 2.5 */ s="0.5"; e=x12.5;'
    assert single_precision_literals(code) == \
        'a1=2.f; b=1.5e-03f*a1; c=3; d=1e5f; /* 2.5 */ s="0.5"; e=x12.5;'


def test_unused_parameters_are_cast_only_where_unused():
    code = "static int f(const double** arg, double* w, int mem) {\n  return arg[0][0] > 0;\n}\n"
    out = unused_parameters_cast(code)
    assert "(void)w; (void)mem;" in out and "(void)arg" not in out


def test_float_source_has_no_double_left():
    loop = ClosedLoop.build("adaptive")
    with tempfile.TemporaryDirectory() as tmp:
        generate_c([package_control_function(loop, "wb_control_f32")], "g", Path(tmp),
                   options={**CASADI_OPTIONS, "casadi_real": "wb_ctrl_real", "prefix": "g"})
        raw_c, raw_h = (Path(tmp) / "g.c").read_text(), (Path(tmp) / "g.h").read_text()
    assert "fmax(" in raw_c and "casadi_int int" in raw_h  # what casadi writes (its option)
    c, h = firmware_source(raw_c, raw_h, "g", "wb_ctrl_real", "float", "wb_precision.h")
    code = re.sub(r"/\*.*?\*/", "", c, flags=re.S)
    assert not re.search(r"\bfm(ax|in)\(", code) and "fmaxf(" in code
    literals = re.findall(r"(?<![\w.])\d+\.\d*(?:[eE][+-]?\d+)?f?", code)
    assert literals and all(v.endswith("f") for v in literals), literals
    assert not re.search(r"\bcasadi_(real|int)\b|\blong\b", c + h)
    assert h.startswith("#ifndef G_H\n#define G_H\n") and c.startswith('#include "g.h"')
    assert "CASADI_PREFIX" not in c and "__casadi" not in c + h


# ---------------------------------------------------------------- the double-helper check

#: Symbols of double-precision arithmetic, and single-precision or integer ones that are not.
DOUBLE_NAMES = ["__aeabi_dadd", "__aeabi_dmul", "__aeabi_d2f", "__aeabi_d2iz", "__aeabi_f2d",
                "__aeabi_i2d", "__aeabi_ui2d", "__aeabi_l2d", "__aeabi_cdcmple",
                "__aeabi_cdrcmple", "__adddf3", "__muldf3", "__divdf3", "__eqdf2", "__unorddf2",
                "__extendsfdf2", "__truncdfsf2", "__fixdfsi", "__fixunsdfsi", "__floatsidf",
                "__floatunsidf", "__ieee754_log", "__math_invalid", "__kernel_sin",
                "__fpclassifyd", "fmax", "sqrt", "log", "pow"]
NOT_DOUBLE = ["__math_invalidf", "__math_oflowf", "__aeabi_lmul", "__aeabi_ldivmod",
              "__aeabi_uldivmod", "__aeabi_llsl", "__aeabi_idiv", "__aeabi_fadd", "__addsf3",
              "__ieee754_logf", "__kernel_sinf", "__fpclassifyf", "fmaxf", "sqrtf", "logf",
              "powf", "__aeabi_f2iz"]


def test_double_helper_pattern_is_anchored():
    # logf/powf/sqrtf pull in newlib's __math_invalidf, and 64-bit integer arithmetic
    # __aeabi_lmul/__aeabi_ldivmod: single precision and integers, not double.
    assert [n for n in DOUBLE_NAMES if not DOUBLE_HELPER.match(n)] == []
    assert [n for n in NOT_DOUBLE if DOUBLE_HELPER.match(n)] == []


@pytest.mark.skipif(shutil.which("grep") is None, reason="no grep")
def test_makefile_greps_the_same_pattern(packages, tmp_path):
    makefile = (packages("lqr", "float") / "Makefile").read_text()
    assert f"DOUBLE_HELPER = {DOUBLE_HELPER_ERE}\n" in makefile
    assert "grep -E ' ($(DOUBLE_HELPER))$$'" in makefile
    nm_output = "".join(f"00000000 T {n}\n" for n in DOUBLE_NAMES + NOT_DOUBLE)
    done = subprocess.run(["grep", "-E", f" ({DOUBLE_HELPER_ERE})$"], input=nm_output,
                          capture_output=True, text=True)
    assert sorted(line.split()[-1] for line in done.stdout.splitlines()) == sorted(DOUBLE_NAMES)


def test_missing_tools_fail_where_required():
    def probe():
        return "ran"
    assert needs_tools(False, "x", required=True)(probe)() == "ran"
    skip = needs_tools(True, "no tool", required=False)
    assert skip.name == "skip"
    with pytest.raises(pytest.fail.Exception, match="WB_REQUIRE_FIRMWARE=1, but no tool"):
        needs_tools(True, "no tool", required=True)(probe)()


def test_ci_requires_the_firmware_tests_where_it_has_the_toolchain():
    run = (Path(__file__).resolve().parents[1] / ".ci" / "run").read_text()
    assert 'export WB_REQUIRE_FIRMWARE="${WB_REQUIRE_FIRMWARE:-$require_firmware}"' in run
    # set where the tools are there, and where the script installs them (root, apt-get)
    assert run.count("require_firmware=1") == 2
    assert run.index("export WB_REQUIRE_FIRMWARE") < run.index("pytest")


# ---------------------------------------------------------------- Cortex-M4F

#: A plug-in law with log, sqrt, exp, tanh, cos, pow (newlib's float versions call
#: __math_invalidf) and a memory: the CLI's --target cortex-m4f must accept its float build.
_LIBM_PLUGIN = '''
from dataclasses import dataclass
from typing import ClassVar

import sympy as sp

from workbench.controllers.controller import Controller, Law
from workbench.core.params import Interval, Parameters


@dataclass(frozen=True)
class P(Parameters):
    k: float = 1000.0
    ranges: ClassVar[dict[str, Interval]] = {"k": Interval(0.0, 1e6, "")}


def build(plant, plant_params, params, settings):
    s = {str(x): x for x in plant.states}
    m = sp.Symbol("m")
    zs, vs, zu, vu = s["z_s"], s["zdot_s"], s["z_u"], s["zdot_u"]
    u = sp.Float(params.k) * (sp.tanh(vs) + sp.sqrt(zs**2 + sp.Float(1e-6))
                              + sp.exp(-sp.Abs(zu)) + sp.log(1 + zs**2) + m * sp.cos(zs)
                              + (zs + 1)**sp.Float(2.5))
    update = m + sp.Float(1e-4) * sp.sin(zs) * sp.tanh(vu * 10)
    return Law(command=u, memory=(m,), update=(update,), initial=(0.5,))


libm = Controller("libm", "libm law", build, P, "log, sqrt, pow, exp in the law")
'''


@needs_arm
def test_cli_target_cortex_m4f_with_a_libm_plugin(tmp_path, capsys):
    from workbench.cli import main
    plugin = tmp_path / "libm_law.py"
    plugin.write_text(_LIBM_PLUGIN)
    out = tmp_path / "pkg"
    assert main(["codegen", "--controller", f"{plugin}:libm", "--precision", "float",
                 "--out", str(out), "--target", "cortex-m4f"]) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "double-precision helpers: none" in printed
    assert re.search(r"stack per step \d+ B \(wb_controller_step_f32_[0-9a-f]{8} > ", printed)
    assert not (out / "firmware").exists()  # built in a copy
    # the package's own Makefile agrees (its grep is the same pattern)
    done = subprocess.run(["make", "-s", "-C", str(out), "firmware"], capture_output=True,
                          text=True, env={**os.environ, "ARM_CC": cross_compiler()})
    assert done.returncode == 0, done.stderr
    # and the double build is refused by neither, only reported
    assert main(["codegen", "--controller", "lqr", "--precision", "double", "--out",
                 str(tmp_path / "d"), "--target", "cortex-m4f"]) == 0
    printed = capsys.readouterr().out
    assert "double-precision helpers: " in printed and "__aeabi_dmul" in printed


@needs_arm
@pytest.mark.parametrize("controller", ACTIVE)
def test_float_firmware_links_no_double_helper(packages, controller, capsys):
    built = build_firmware(packages(controller, "float"))
    assert built["make_returncode"] == 0
    assert built["double_symbols"] == [], built["double_symbols"]
    controller_size = built["controller"]
    assert controller_size["data"] == 0 and controller_size["bss"] == 0  # no static state
    assert 0 < controller_size["text"] < 16_000
    assert re.fullmatch(r"wb_controller_step_f32_[0-9a-f]{8}", built["stack_path"][0])
    assert 0 < built["stack_per_step_bytes"] < 1024
    with capsys.disabled():
        print(f"\n{controller} float Cortex-M4F: text {controller_size['text']} B, RAM "
              f"{built['ram_bytes']} B, stack/step {built['stack_per_step_bytes']} B")


@needs_arm
def test_double_firmware_shows_its_helpers(packages):
    # The check can fail: the same controller in double calls the EABI double helpers.
    built = build_firmware(packages("adaptive", "double"))
    assert "__aeabi_dmul" in built["double_symbols"] and "fmax" in built["double_symbols"]
    assert built["make_returncode"] == 0  # double is allowed, only reported
    assert all(DOUBLE_HELPER.match(s) for s in built["double_symbols"])


@needs_arm
def test_ram_is_the_struct_and_the_ring(packages):
    built = build_firmware(packages("adaptive", "float"))
    # struct: the line (ring pointer, size, head: 3 words; 4 floats), capacity, limits (4
    # words), memory, memory error, 3 signals, last command, 2 counters = 20 words
    assert built["ram_bytes"] == 4 * 20 + 4 * 100


@needs_qemu
def test_instructions_per_step_under_qemu(packages):
    counts = instructions_per_step(packages("adaptive", "float"), steps=100)
    assert 50 < counts["total"] < 1000, counts
    assert not [n for n in counts if DOUBLE_HELPER.match(n)], counts


# ---------------------------------------------------------------- host: C++, mixing, guards

@needs_compiler
@pytest.mark.skipif(shutil.which("g++") is None, reason="no C++ compiler")
@pytest.mark.parametrize("controller", ["adaptive", "lqr"])
def test_links_from_cpp(packages, controller, tmp_path):
    package = packages(controller, "float")
    objects = []
    for name in ("wb_controller.c", "wb_control_gen.c", "wb_model.c"):
        obj = tmp_path / f"{name}.o"
        subprocess.run([*compiler_command(), *STRICT, "-O2", "-c", str(package / name), "-o",
                        str(obj)], check=True)
        objects.append(obj)
    main = tmp_path / "main.cpp"
    main.write_text(r"""
#include <cstdio>
#include "wb_delay_line.h"
#include "wb_controller.h"
#include "wb_control_gen.h"
#include "wb_model.h"
#include "wb_controller.h"
static wb_ctrl_real ring[WB_RING_SIZE];
int main() {
  wb_controller c;
  const wb_ctrl_real low[WB_MEMORY_SIZE] = WB_MEMORY_MIN, high[WB_MEMORY_SIZE] = WB_MEMORY_MAX;
  wb_ctrl_real x[WB_NX] = {0.01f}, ref[3] = {0, 0, 0}, u = 0;
  if (wb_controller_init(&c, ring, WB_RING_SIZE, nullptr) != WB_OK) return 1;
  int status = wb_controller_step(&c, x, ref, &u, nullptr);
  std::printf("status=%d\nu=%.9g\n", status, static_cast<double>(u));
  std::printf("ring_bytes=%zu\noldest=%g\nbounds_ordered=%d\n", WB_RING_BYTES,
              static_cast<double>(wb_delay_line_oldest(&c.line)), low[0] <= high[0]);
  return 0;
}
""")
    exe = tmp_path / "main"
    # -Wold-style-cast: the headers' inline functions and macros compile in C++ as written
    done = subprocess.run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Wold-style-cast",
                           "-Wdouble-promotion", "-Wfloat-conversion", "-Werror", "-I",
                           str(package), "-o", str(exe), str(main), *map(str, objects), "-lm"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    out = run_demo(exe)
    assert out["status"] == 0 and out["u"] != 0 and math.isfinite(out["u"])
    assert out["ring_bytes"] == 4 * 100 and out["bounds_ordered"] == 1


def _symbol_suffix(package) -> str:
    return re.search(r'#define WB_SYMBOL_SUFFIX "(\w+)"',
                     (package / "wb_precision.h").read_text()).group(1)


@needs_compiler
def test_a_header_links_only_with_its_own_package(packages, tmp_path):
    # The header of adaptive (a memory, 3 signals) with the objects of lqr (none): the
    # struct layouts differ, so it must not link (it used to, and overflowed the stack).
    app = tmp_path / "app.c"
    app.write_text('#include "wb_controller.h"\nstatic wb_ctrl_real ring[WB_RING_SIZE];\n'
                   "int main(void) { wb_controller c; wb_ctrl_real x[WB_NX] = {0}, r[3] = {0},"
                   " u;\n  if (wb_controller_init(&c, ring, WB_RING_SIZE, 0)) return 1;\n"
                   "  return wb_controller_step(&c, x, r, &u, 0) < 0; }\n")
    adaptive, lqr = packages("adaptive", "float"), packages("lqr", "float")
    other_tau = write_package(tmp_path / "tau5", ClosedLoop.build(
        "adaptive", settings=SimulationSettings(tau=0.005)),
                              "float")
    suffixes = {_symbol_suffix(p) for p in (adaptive, lqr, other_tau)}
    assert len(suffixes) == 3 and all(re.fullmatch(r"f32_[0-9a-f]{8}", x) for x in suffixes)
    cc = compiler_command()
    for objects, name in ((adaptive, "ok"), (lqr, "other_law"), (other_tau, "other_delay")):
        done = subprocess.run([*cc, "-std=c99", "-I", str(adaptive), "-o", str(tmp_path / name),
                               str(app), str(objects / "wb_controller.c"),
                               str(objects / "wb_control_gen.c"), "-lm"],
                              capture_output=True, text=True)
        if name == "ok":
            assert done.returncode == 0, done.stderr
            assert subprocess.run([str(tmp_path / name)]).returncode == 0
        else:
            assert done.returncode != 0, name
            assert f"wb_controller_init_{_symbol_suffix(adaptive)}" in done.stderr
    # The same loop generated twice: the same id (the package is reproducible).
    again = write_package(tmp_path / "again", ClosedLoop.build("adaptive"), "float")
    assert _symbol_suffix(again) == _symbol_suffix(adaptive)


@needs_compiler
@pytest.mark.parametrize("precision", ["float", "double"])
def test_delay_line_header_first_keeps_the_layout(packages, precision, tmp_path):
    package = packages("adaptive", precision)
    sizes = []
    for order in (("wb_delay_line.h", "wb_controller.h"), ("wb_controller.h",
                                                           "wb_delay_line.h")):
        source = tmp_path / "order.c"
        source.write_text("".join(f'#include "{h}"\n' for h in order)
                          + "#include <stdio.h>\nint main(void) { printf(\"size=%u\\n\", "
                          "(unsigned)sizeof(wb_controller)); return 0; }\n")
        exe = tmp_path / "order"
        subprocess.run([*compiler_command(), *STRICT, "-I", str(package), "-o", str(exe),
                        str(source)], check=True)
        sizes.append(run_demo(exe)["size"])
    assert sizes[0] == sizes[1]
    # Another real type for the package's delay line, or another copy of the header
    # included first: an error, not another struct.
    source = tmp_path / "bad.c"
    for prelude in ("#define WB_DELAY_LINE_REAL double\n#include \"wb_delay_line.h\"\n",
                    "#define WB_DELAY_LINE_REAL double\n#include \"shared/wb_delay_line.h\"\n"):
        (tmp_path / "shared").mkdir(exist_ok=True)
        (tmp_path / "shared" / "wb_delay_line.h").write_text(template("wb_delay_line.h"))
        source.write_text(prelude + '#include "wb_controller.h"\nint f(void);\n'
                          "int f(void) { return (int)sizeof(wb_controller); }\n")
        done = subprocess.run([*compiler_command(), *STRICT, "-I", str(package), "-I",
                               str(tmp_path), "-c", str(source), "-o", str(tmp_path / "b.o")],
                              capture_output=True, text=True)
        assert done.returncode != 0 and "#error" in done.stderr, prelude


@needs_compiler
def test_precisions_cannot_be_mixed(packages, tmp_path):
    # An application built against the double header, linked to float objects: no link.
    double, single = packages("adaptive", "double"), packages("adaptive", "float")
    app = tmp_path / "app.c"
    app.write_text('#include "wb_controller.h"\nstatic wb_ctrl_real ring[WB_RING_SIZE];\n'
                   "int main(void) { wb_controller c;\n"
                   "  return wb_controller_init(&c, ring, WB_RING_SIZE, 0); }\n")
    cc = compiler_command()
    for package, name in ((double, "ok"), (single, "mixed")):
        done = subprocess.run([*cc, "-std=c99", "-I", str(double), "-o", str(tmp_path / name),
                               str(app), str(package / "wb_controller.c"),
                               str(package / "wb_control_gen.c"), "-lm"],
                              capture_output=True, text=True)
        if name == "ok":
            assert done.returncode == 0, done.stderr
        else:
            assert done.returncode != 0
            assert "wb_controller_init_f64" in done.stderr


@needs_compiler
@pytest.mark.parametrize("precision", ["float", "double"])
def test_headers_guarded_and_only_the_api_exported(packages, precision, tmp_path):
    package = packages("adaptive", precision)
    both = tmp_path / "both.c"
    both.write_text("".join(f'#include "{h}"\n' for h in (
        "wb_model.h", "wb_control_gen.h", "wb_controller.h", "wb_model.h",
        "wb_control_gen.h", "wb_controller.h", "wb_delay_line.h", "wb_precision.h"))
        + "int both(void);\nint both(void) { return (int)sizeof(wb_controller); }\n")
    done = subprocess.run([*compiler_command(), *STRICT, "-I", str(package), "-c", str(both),
                           "-o", str(tmp_path / "both.o")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    if shutil.which("nm") is None:
        pytest.skip("no nm")
    suffix = _symbol_suffix(package)
    assert suffix.startswith("f32_" if precision == "float" else "f64_")
    for name, allowed in (
            ("wb_controller.c", {f"wb_controller_{f}_{suffix}" for f in
                                 ("init", "reset", "step", "missed", "default_limits")}),
            ("wb_control_gen.c", None)):
        obj = tmp_path / f"{name}.o"
        subprocess.run([*compiler_command(), *STRICT, "-c", str(package / name), "-o", str(obj)],
                       check=True)
        exported = {line.split()[-1] for line in subprocess.run(
            ["nm", "-g", "--defined-only", str(obj)], capture_output=True,
            text=True).stdout.splitlines()}
        if allowed is not None:
            assert exported == allowed
        else:  # casadi's API of the one function; its helpers are static
            assert exported and all(s.startswith((f"wb_control_{suffix}", "wb_control_gen_"))
                                    for s in exported), exported
            assert not {"casadi_sq", "casadi_fmax", "casadi_fmin", "casadi_f0"} & exported


# ---------------------------------------------------------------- robust state and the API

_ROBUSTNESS = r"""
#include <float.h>
#include <math.h>
#include <stdio.h>
#include "wb_controller.h"
#include "wb_control_gen.h"

#if WB_PRECISION_BYTES == 4
#define NO_BOUND FLT_MAX
#else
#define NO_BOUND DBL_MAX
#endif
#define STEPS (4L * WB_RING_SIZE + 20)
static wb_ctrl_real ring_a[WB_RING_SIZE], ring_b[WB_RING_SIZE];
static wb_ctrl_real u_a[STEPS], u_b[STEPS];

static void inputs(long k, wb_ctrl_real* x, wb_ctrl_real* ref) {
  int i;
  for (i = 0; i < WB_NX; ++i) x[i] = (wb_ctrl_real)(1e-3 * (double)((k * 7 + 3 * i) % 17));
  ref[0] = (wb_ctrl_real)(1e-4 * (double)(k % 5)); ref[1] = 0; ref[2] = 0;
}

int main(void) {
  wb_controller a, b;
  wb_controller_limits limits = wb_controller_default_limits();
  wb_ctrl_real x[WB_NX], ref[3], u, arriving, before[WB_MEMORY_SIZE], mem[WB_MEMORY_SIZE];
  long k, k0 = WB_RING_SIZE / 2 + 3, bad = 0, nonfinite = 0, late = 0;
  int i, status, flags_or = 0;
  double max_u = 0, max_du = 0, previous = 0;
  /* A: a NaN measurement at k0; B: the same, the period reported as missed instead. */
  wb_controller_init(&a, ring_a, WB_RING_SIZE, NULL);
  wb_controller_init(&b, ring_b, WB_RING_SIZE, NULL);
  for (k = 0; k < STEPS; ++k) {
    inputs(k, x, ref);
    if (k == k0) {
      for (i = 0; i < WB_MEMORY_SIZE; ++i) before[i] = a.memory[i];
      x[0] = (wb_ctrl_real)NAN;
      status = wb_controller_step(&a, x, ref, &u_a[k], NULL);
      printf("nan_status=%d\nnan_command_held=%d\n", status, u_a[k] == u_a[k - 1]);
      for (i = 0; i < WB_NM; ++i) bad += a.memory[i] != before[i];
      printf("nan_memory_changed=%ld\n", bad);
      wb_controller_missed(&b);
      u_b[k] = u_a[k];
    } else {
      wb_controller_step(&a, x, ref, &u_a[k], NULL);
      wb_controller_step(&b, x, ref, &u_b[k], NULL);
    }
  }
  for (k = k0 + 1; k < STEPS; ++k) {
    nonfinite += !isfinite(u_a[k]);
    if (u_a[k] != u_b[k]) ++late;
  }
  printf("after_nan_nonfinite=%ld\nafter_nan_differs=%ld\n", nonfinite, late);
  printf("in_flight_finite=%d\n", (int)isfinite(a.line.in_flight));
  /* hold, then the safe command, then recovery */
  inputs(0, x, ref);
  x[1] = (wb_ctrl_real)INFINITY;
  for (k = 0; k < (long)WB_DEFAULT_HOLD_PERIODS + 3; ++k) {
    status = wb_controller_step(&a, x, ref, &u, NULL);
    if (k == 0) printf("hold_first_status=%d\nhold_first_u_is_last=%d\n", status,
                       u == u_a[STEPS - 1]);
  }
  printf("hold_last_status=%d\nhold_last_u=%g\n", status, (double)u);
  inputs(1, x, ref);
  printf("recovered_status=%d\n", wb_controller_step(&a, x, ref, &u, NULL));
  /* limits */
  limits.u_min = -50; limits.u_max = 50; limits.rate_max = 10;
  printf("limits_init=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  for (k = 0; k < STEPS; ++k) {
    inputs(k, x, ref);
    for (i = 0; i < WB_NX; ++i) x[i] = (wb_ctrl_real)(x[i] * 10);
    flags_or |= wb_controller_step(&a, x, ref, &u, &arriving);
    if (fabs((double)u) > max_u) max_u = fabs((double)u);
    if (fabs((double)u - previous) > max_du) max_du = fabs((double)u - previous);
    previous = (double)u;
  }
  printf("limited_max_u=%.9g\nlimited_max_du=%.9g\nlimited_flags=%d\n", max_u, max_du,
         flags_or);
  limits.u_min = 60;
  printf("bad_limits_order=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits.u_min = -50; limits.rate_max = 0;
  printf("bad_limits_rate=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits.rate_max = (wb_ctrl_real)NAN;
  printf("bad_limits_nan=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  printf("step_after_bad_init=%d\n", wb_controller_step(&a, x, ref, &u, NULL));
  /* limits that leave no finite command */
  limits.rate_max = 10; limits.u_min = limits.u_max = (wb_ctrl_real)INFINITY;
  printf("limits_plus_inf=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits.u_min = limits.u_max = -(wb_ctrl_real)INFINITY;
  printf("limits_minus_inf=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  /* limits corrupted in the struct after init: still no non-finite command */
  wb_controller_init(&a, ring_a, WB_RING_SIZE, NULL);
  a.limits.u_min = a.limits.u_max = (wb_ctrl_real)INFINITY;
  inputs(3, x, ref);
  status = wb_controller_step(&a, x, ref, &u, NULL);
  printf("corrupt_limits_status=%d\ncorrupt_limits_u_finite=%d\n", status, (int)isfinite(u));
  /* 0 outside the limits: init starts from (and the safe command is) the nearest limit */
  limits = wb_controller_default_limits();
  limits.u_min = 10; limits.u_max = 20; limits.hold_periods = 2;
  printf("positive_limits_init=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  printf("positive_limits_start=%g\n", (double)a.last_command);
  /* missed periods count towards hold_periods */
  inputs(2, x, ref);
  wb_controller_step(&a, x, ref, &u, NULL);
  printf("missed_1=%d\n", wb_controller_missed(&a));
  printf("missed_2=%d\n", wb_controller_missed(&a));
  printf("missed_3=%d\n", wb_controller_missed(&a));
  x[0] = (wb_ctrl_real)NAN;
  status = wb_controller_step(&a, x, ref, &u, NULL);
  printf("after_missed_fault_status=%d\nafter_missed_fault_u=%g\n", status, (double)u);
  inputs(2, x, ref);
  printf("after_missed_good_status=%d\n", wb_controller_step(&a, x, ref, &u, NULL) & 7);
  /* reset: a warm start outside the limits, one whose ring sum overflows */
  limits = wb_controller_default_limits();
  limits.u_min = -50; limits.u_max = 50;
  wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits);
  printf("reset_outside_limits=%d\n", wb_controller_reset(&a, NULL, 100));
  printf("reset_at_limit=%d\n", wb_controller_reset(&a, NULL, 50));
  wb_controller_init(&a, ring_a, WB_RING_SIZE, NULL);
  printf("reset_overflow=%d\n", wb_controller_reset(&a, NULL, NO_BOUND / 2));
  printf("reset_overflow_in_flight_finite=%d\n", (int)isfinite(a.line.in_flight));
  /* reset: memory outside the law's bounds (theta_hat 0, -1, above theta_max) */
  {
    const wb_ctrl_real low[WB_MEMORY_SIZE] = WB_MEMORY_MIN, high[WB_MEMORY_SIZE] = WB_MEMORY_MAX;
    const wb_ctrl_real initial[WB_MEMORY_SIZE] = WB_INITIAL_MEMORY;
    int refused = 0, accepted = 0, bounded = 0;
    for (i = 0; i < WB_NM; ++i) {
      wb_ctrl_real m2[WB_MEMORY_SIZE];
      int j;
      if (low[i] == -NO_BOUND) continue;
      ++bounded;
      for (j = 0; j < WB_MEMORY_SIZE; ++j) m2[j] = initial[j];
      m2[i] = 0; refused += wb_controller_reset(&a, m2, 0) == WB_ERR_ARGUMENT;
      m2[i] = -1; refused += wb_controller_reset(&a, m2, 0) == WB_ERR_ARGUMENT;
      m2[i] = high[i] * 2; refused += wb_controller_reset(&a, m2, 0) == WB_ERR_ARGUMENT;
      m2[i] = low[i]; accepted += wb_controller_reset(&a, m2, 0) == WB_OK;
      m2[i] = high[i]; accepted += wb_controller_reset(&a, m2, 0) == WB_OK;
    }
    printf("bounded_memories=%d\nbad_memory_refused=%d\nbound_memory_accepted=%d\n",
           bounded, refused, accepted);
  }
  /* reset with a memory and a warm start of the delay line */
  wb_controller_init(&a, ring_a, WB_RING_SIZE, NULL);
  for (i = 0; i < WB_MEMORY_SIZE; ++i) mem[i] = (wb_ctrl_real)(0.003 + 0.001 * i);
  printf("reset=%d\n", wb_controller_reset(&a, mem, 100));
  for (i = 0, bad = 0; i < WB_NM; ++i) bad += a.memory[i] != mem[i];
  printf("reset_memory_wrong=%ld\n", bad);
  printf("reset_in_flight=%.9g\n", (double)a.line.in_flight);
  for (k = 0, late = 0; k < WB_DELAY_STEPS; ++k) {
    inputs(k, x, ref);
    wb_controller_step(&a, x, ref, &u, &arriving);
    late += arriving != 100;
  }
  printf("warm_arrivals_wrong=%ld\n", late);
  mem[0] = (wb_ctrl_real)NAN;
  for (i = 0; i < WB_MEMORY_SIZE; ++i) before[i] = a.memory[i];
  printf("reset_nan=%d\n", wb_controller_reset(&a, WB_NM ? mem : NULL, (wb_ctrl_real)NAN));
  for (i = 0, bad = 0; i < WB_NM; ++i) bad += a.memory[i] != before[i];
  printf("reset_nan_changed=%ld\n", bad);
  /* a corrupt ring index is refused, not followed */
  a.line.head = (size_t)WB_RING_SIZE + 5;
  u = 1;
  status = wb_controller_step(&a, x, ref, &u, NULL);
  printf("corrupt_status=%d\ncorrupt_u=%g\n", status, (double)u);
  printf("null_x=%d\n", wb_controller_step(&b, NULL, ref, &u, NULL));
  printf("int_size=%d\n", wb_control_gen_casadi_int_size());
  return 0;
}
"""


def _build(package, source_text, tmp_path, name):
    source = tmp_path / f"{name}.c"
    source.write_text(source_text)
    exe = tmp_path / name
    base = [*compiler_command(), *STRICT, "-I", str(package), "-o", str(exe), str(source),
            str(package / "wb_controller.c"), str(package / "wb_control_gen.c"), "-lm"]
    sanitizers = ["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
    for flags in (sanitizers, ["-O2"]):  # the sanitizers where the toolchain has them
        done = subprocess.run([*base, *flags], capture_output=True, text=True)
        if done.returncode == 0:
            return exe
    raise AssertionError(done.stderr)


@needs_compiler
@pytest.mark.parametrize(("controller", "precision"),
                         [("adaptive", "float"), ("adaptive", "double"), ("lqr", "float")])
def test_robust_state_and_statuses(packages, controller, precision, tmp_path):
    out = run_demo(_build(packages(controller, precision), _ROBUSTNESS, tmp_path, "robust"))
    # A NaN measurement: flagged, the last command held, the memory kept; the state is not
    # poisoned: every later command is the one of a run that skipped that period.
    assert out["nan_status"] == 1 and out["nan_command_held"] == 1
    assert out["nan_memory_changed"] == 0
    assert out["after_nan_nonfinite"] == 0 and out["after_nan_differs"] == 0
    assert out["in_flight_finite"] == 1
    # Hold for hold_periods, then the safe command 0 (flag 4); the next good sample resumes.
    assert out["hold_first_status"] == 1 and out["hold_first_u_is_last"] == 1
    assert out["hold_last_status"] == 1 | 4 and out["hold_last_u"] == 0
    assert out["recovered_status"] == 0
    # Saturation and rate limit.
    assert out["limits_init"] == 0
    assert out["limited_max_u"] <= 50 and out["limited_max_du"] <= 10 * (1 + 1e-6)
    assert int(out["limited_flags"]) & 8 and int(out["limited_flags"]) & 16
    for case in ("bad_limits_order", "bad_limits_rate", "bad_limits_nan"):
        assert out[case] == -3, case
    assert out["step_after_bad_init"] == -4
    # No finite command in [u_min, u_max]: refused; limits corrupted later: no inf sent.
    assert out["limits_plus_inf"] == -3 and out["limits_minus_inf"] == -3
    assert out["corrupt_limits_u_finite"] == 1 and int(out["corrupt_limits_status"]) & 2
    # Missed periods count as faulty ones: the (hold_periods + 1)-th reports the safe
    # command; a faulty step then commands it (0, or the nearest limit), a good one resumes.
    assert out["positive_limits_init"] == 0 and out["positive_limits_start"] == 10
    assert (out["missed_1"], out["missed_2"], out["missed_3"]) == (0, 0, 4)
    assert out["after_missed_fault_status"] == 1 | 4
    assert out["after_missed_fault_u"] == 10
    assert out["after_missed_good_status"] == 0
    # Reset refuses a warm start outside the limits or one whose ring sum overflows.
    assert out["reset_outside_limits"] == -5 and out["reset_at_limit"] == 0
    assert out["reset_overflow"] == -5 and out["reset_overflow_in_flight_finite"] == 1
    # ... and a memory outside the law's bounds (adaptive: theta_min <= theta_hat <= theta_max)
    assert out["bounded_memories"] == (1 if controller == "adaptive" else 0)
    assert out["bad_memory_refused"] == 3 * out["bounded_memories"]
    assert out["bound_memory_accepted"] == 2 * out["bounded_memories"]
    # Reset: memory and warm start; a non-finite value is refused and changes nothing.
    assert out["reset"] == 0 and out["reset_memory_wrong"] == 0
    assert out["reset_in_flight"] == pytest.approx(100 * 100, rel=1e-6)
    assert out["warm_arrivals_wrong"] == 0
    assert out["reset_nan"] == -5 and out["reset_nan_changed"] == 0
    assert out["corrupt_status"] == -4 and out["corrupt_u"] == 0
    assert out["null_x"] == -5
    assert out["int_size"] == 4  # casadi_int is int (casadi's option)


_DELAY_LINE = r"""
#include <math.h>
#include <stdio.h>
#define WB_DELAY_LINE_REAL float
#include "wb_delay_line.h"
#define D 100
static float ring_n[D], ring_c[D];
int main(void) {
  wb_delay_line naive, compensated;
  unsigned long state = 12345;
  long k, i;
  double exact_n = 0, exact_c = 0;
  wb_delay_line_init(&naive, ring_n, D);
  wb_delay_line_init(&compensated, ring_c, D);
  for (k = 0; k < 1000000; ++k) { /* commands of ~1 kN with a slow mean */
    float u;
    state = state * 6364136223846793005UL + 1442695040888963407UL;
    u = (float)(1000.0 * ((double)(state >> 11) / 9007199254740992.0 - 0.3));
    wb_delay_line_exchange(&naive, u);
    wb_delay_line_exchange_compensated(&compensated, u);
    if (k == 500000L + 37) { /* stop half-way through a revolution */
      for (i = 0; i < D; ++i) { exact_n += (double)ring_n[i]; exact_c += (double)ring_c[i]; }
      printf("naive_error=%.9g\ncompensated_error=%.9g\nulp=%.9g\n",
             fabs((double)naive.in_flight - exact_n),
             fabs((double)compensated.in_flight - exact_c),
             (double)(nextafterf(fabsf(compensated.in_flight), INFINITY)
                      - fabsf(compensated.in_flight)));
    }
  }
  /* a NaN command: the naive sum latches it, the compensated one recovers */
  wb_delay_line_exchange(&naive, NAN);
  wb_delay_line_exchange_compensated(&compensated, NAN);
  for (k = 0; k < 2 * D; ++k) {
    wb_delay_line_exchange(&naive, 1.0f);
    wb_delay_line_exchange_compensated(&compensated, 1.0f);
  }
  printf("naive_after_nan=%g\ncompensated_after_nan=%.9g\n", (double)naive.in_flight,
         (double)compensated.in_flight);
  printf("valid=%d\n", wb_delay_line_valid(&compensated));
  compensated.head = D;
  printf("invalid=%d\n", wb_delay_line_valid(&compensated));
  return 0;
}
"""


@needs_compiler
def test_window_sum_cannot_drift_or_latch(tmp_path):
    (tmp_path / "wb_delay_line.h").write_text(template("wb_delay_line.h"))
    source = tmp_path / "line.c"
    source.write_text(_DELAY_LINE)
    exe = tmp_path / "line"
    subprocess.run([*compiler_command(), *STRICT, "-O2", "-I", str(tmp_path), "-o", str(exe),
                    str(source), "-lm"], check=True)
    out = run_demo(exe)
    # Within one ulp of the sum (~2e-3 N at 20 kN); the plain running sum drifts (its
    # rounding errors add up over half a million exchanges).
    assert out["compensated_error"] <= out["ulp"]
    assert out["naive_error"] > 20 * out["ulp"]
    assert math.isnan(out["naive_after_nan"]) and out["compensated_after_nan"] == 100
    assert out["valid"] == 1 and out["invalid"] == 0


# ---------------------------------------------------------------- adaptation in float

def _road_file(path, loop):
    """The C road of Table 3 at dt/2, as ``workbench road`` writes it (17 digits)."""
    s = loop.settings
    count = 2 * s.steps + 1
    q, qdot = make_road("iso-c", duration=s.duration).sample(s.dt / 2, count)
    t = np.arange(count) * (s.dt / 2)
    with open(path, "w") as handle:
        handle.write("t,q,qdot\n")
        for row in zip(t, q, qdot, strict=True):
            handle.write(",".join(f"{v:.17g}" for v in row) + "\n")


def _net_change(demo) -> float:
    return demo["memory_exact_0"] - demo["memory_initial_0"]


@needs_compiler
def test_float_adaptation_matches_double(packages, tmp_path):
    loop = ClosedLoop.build("adaptive")
    road = tmp_path / "iso-c.csv"
    _road_file(road, loop)
    single_package = packages("adaptive", "float")
    double, single = (build_demo(packages("adaptive", p), "demo") for p in ("double", "float"))
    # The check can fail: the same float package with θ̂ += increment in plain float.
    plain = tmp_path / "plain"
    shutil.copytree(single_package, plain)
    source = (plain / "wb_controller.c").read_text()
    kahan = "wb_delay_line_add(&c->memory[i], &c->memory_error[i], increment[i]);"
    assert kahan in source
    (plain / "wb_controller.c").write_text(source.replace(kahan, "c->memory[i] += increment[i];"))
    plain_demo = build_demo(plain, "demo")
    gaps = {}
    for name, argument in (("bump", None), ("iso-c", road)):
        reference, got, lost = (_net_change(_run(exe, argument))
                                for exe in (double, single, plain_demo))
        gaps[name] = (abs(got / reference - 1), abs(lost / reference - 1))
        assert reference < 0  # θ̂ moves (towards the true 1/m_s)
    print(f"\nnet change of theta_hat, float vs double: {gaps}")
    for name, (gap, plain_gap) in gaps.items():
        assert gap < 0.01, (name, gap)
        assert plain_gap > 0.01, (name, plain_gap)  # plain float addition loses > 1 %


def _run(executable, road=None):
    done = subprocess.run([str(executable), *([str(road)] if road else [])],
                          capture_output=True, text=True, check=True)
    return {k: float(v) for k, v in (line.split("=", 1) for line in done.stdout.split())}
