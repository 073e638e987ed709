"""MISRA C:2012: cppcheck's MISRA addon finds nothing in a package's controller outside the
deviation record (docs/misra.md, workbench/codegen/misra_deviations.txt), and the generated
law's form (bool registers, no float used as a condition: no -Wfloat-equal)."""

import fnmatch
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import needs_compiler, needs_tools

from workbench.closed_loop import ClosedLoop
from workbench.codegen.compiler import STRICT_FLAGS, find_compiler
from workbench.codegen.firmware_source import boolean_registers, misra_form
from workbench.codegen.misra import (
    DEVIATIONS,
    RULE_NUMBERS,
    cppcheck_version,
    deviations,
    misra_findings,
)
from workbench.codegen.package import write_package

ROOT = Path(__file__).resolve().parents[1]
needs_cppcheck = needs_tools(cppcheck_version() is None,
                             "cppcheck not installed (Debian: apt-get install cppcheck; "
                             ".ci/run installs it)")
#: (controller, precision) of the packages checked; the default prefix (the controller's
#: name) and one other, so that the record's globs are seen to match any prefix.
CASES = [("adaptive", "float"), ("adaptive", "double"), ("lqr", "float"), ("lqr", "double"),
         ("skyhook", "float")]


class _Packages:
    def __init__(self, root):
        self.root, self.built = root, {}

    def __call__(self, controller, precision, prefix=None):
        key = (controller, precision, prefix)
        if key not in self.built:
            self.built[key] = write_package(
                self.root / f"{controller}-{precision}-{prefix}",
                ClosedLoop.build(controller), precision, prefix=prefix)
        return self.built[key]


@pytest.fixture(scope="module")
def packages(tmp_path_factory):
    return _Packages(tmp_path_factory.mktemp("misra"))


def _table(findings):
    return "\n".join(f"{Path(f.file).name}:{f.line}:{f.column}: {f.id}" for f in findings)


# ---------------------------------------------------------------- cppcheck's MISRA addon

@pytest.mark.slow
@needs_cppcheck
@pytest.mark.parametrize(("controller", "precision"), CASES)
def test_no_finding_outside_the_deviation_record(packages, controller, precision):
    findings = misra_findings(packages(controller, precision))
    assert findings == [], "findings outside docs/misra.md:\n" + _table(findings)


@pytest.mark.slow
@needs_cppcheck
def test_the_record_matches_any_prefix_and_each_deviation_is_found(packages):
    package = packages("adaptive", "float", prefix="acme_susp")
    assert misra_findings(package) == []
    # Without the record the check fails, with exactly the record's deviations: none of
    # them is stale, and nothing else is hidden by it.
    found = misra_findings(package, with_deviations=False)
    record = deviations()
    unmatched = [f for f in found
                 if not any(f.id == rule and fnmatch.fnmatch(Path(f.file).name, glob)
                            for rule, glob in record)]
    assert unmatched == [], _table(unmatched)
    used = {(rule, glob) for rule, glob in record for f in found
            if f.id == rule and fnmatch.fnmatch(Path(f.file).name, glob)}
    assert used == set(record), f"stale deviations: {set(record) - used}"
    # the guard clauses of the API functions among them (Rule 15.5)
    assert sum(f.id == "misra-c2012-15.5" for f in found) >= 10


def test_the_record_is_documented_and_ships():
    doc = (ROOT / "docs" / "misra.md").read_text()
    for rule, glob in deviations():
        number = rule.removeprefix("misra-c2012-")
        assert re.search(rf"\bRule {re.escape(number)}\b", doc), rule
        assert f"`{glob}`" in doc, glob
    assert DEVIATIONS.is_file() and RULE_NUMBERS.is_file()
    numbers = RULE_NUMBERS.read_text()
    assert numbers.startswith("Appendix A") and "Rule 15.5\n" in numbers
    assert '"workbench.codegen" = ["c/*", "misra_*.txt"]' in (ROOT / "pyproject.toml").read_text()


def test_ci_installs_cppcheck():
    run = (ROOT / ".ci" / "run").read_text()
    assert "cppcheck" in run[:run.index("export WB_REQUIRE_FIRMWARE")]


# ---------------------------------------------------------------- the generated law's form

@needs_compiler
@pytest.mark.parametrize("precision", ["float", "double"])
def test_law_compiles_without_float_equal_warnings(packages, precision, tmp_path):
    package = packages("adaptive", precision)
    law = next(package.glob("*_control_gen.c"))
    text = law.read_text()
    # the adaptive law's projection compares and combines: its results are bools
    assert re.search(r"^  bool b\d+;$", text, flags=re.M)
    assert not re.search(r"\ba\d+=\(a\d+(<|<=|&&|\|\|)", text)  # no comparison in a real
    done = subprocess.run([find_compiler(), *STRICT_FLAGS, "-Wfloat-equal", "-Wconversion",
                           "-c", "-o", str(tmp_path / "law.o"), "-I", str(package), str(law)],
                          capture_output=True, text=True)
    assert done.returncode == 0 and "warning" not in done.stderr, done.stderr


@needs_compiler
def test_casadis_own_form_would_warn(tmp_path):
    # (so that the test above can fail) a comparison stored in a float, then tested
    law = tmp_path / "casadi.c"
    law.write_text("float f(float a, float b);\nfloat f(float a, float b) {\n"
                   "  float c=(a<b);\n  c=(!c);\n  return (c?a:0.f);\n}\n")
    done = subprocess.run([find_compiler(), "-std=c99", "-Wfloat-equal", "-c", "-o",
                           str(tmp_path / "c.o"), str(law)], capture_output=True, text=True)
    assert "-Wfloat-equal" in done.stderr
    assert shutil.which(find_compiler()) is not None


def test_a_statement_of_another_form_is_refused():
    body = "  float a0, a1;\n  a0=(a1%s);\n  return 0;\n"
    with pytest.raises(ValueError, match="does not know: a0=\\(a1%s\\);"):
        boolean_registers(body, "float", "1.0f", "0.0f")
    with pytest.raises(ValueError, match="reads the register a1 before"):
        boolean_registers("  float a0, a1;\n  a0=(a1+a1);\n", "float", "1.0f", "0.0f")
    with pytest.raises(ValueError, match="undeclared register a2"):
        boolean_registers("  float a0;\n  a2=1.f;\n", "float", "1.0f", "0.0f")
    with pytest.raises(ValueError, match="calls casadi_sign"):
        boolean_registers("  float a0;\n  a0=1.f;\n  a0=casadi_sign(a0);\n", "float", "1.0f",
                          "0.0f")


def test_an_unknown_helper_or_pre_c99_branch_is_refused():
    sign = ("#include <math.h>\nstatic float casadi_sign(float x) {\n"
            "  return x<0 ? -1 : x>0 ? 1 : x;\n}\n")
    with pytest.raises(ValueError, match="helper misra_form does not know: casadi_sign"):
        misra_form(sign, "float")
    with pytest.raises(ValueError, match="pre-C99 branch"):
        misra_form("#include <math.h>\n#if __STDC_VERSION__ < 199901L\n#endif\n", "float")


def test_bools_read_as_reals_and_reals_as_conditions():
    body = ("  double a0, a1, a2;\n  a0=arg[0]? arg[0][0] : 0;\n  a1=(a0<=2.);\n"
            "  a2=(a0?a1:0);\n  a1=(a1||a0);\n  if (res[0]!=0) res[0][0]=a1;\n  return 0;\n")
    out = boolean_registers(body, "double", "1.0", "0.0")
    assert out.splitlines() == [
        "  double a0;", "  double a2;", "  bool b1;",
        "  a0=(arg[0] != NULL) ? arg[0][0] : 0.0;",
        "  b1=(a0 <= 2.);",
        "  a2=((a0 != 0.0) ? (b1 ? 1.0 : 0.0) : 0.0);",
        "  b1=(b1 || (a0 != 0.0));",
        "  if (res[0] != NULL) { res[0][0]=(b1 ? 1.0 : 0.0); }",
        "  return 0;"]
