"""Certified delay bounds: sound (never beyond an exact margin), tight, verified after solving."""

import dataclasses
import json

import numpy as np
import pytest

from workbench.cli import main
from workbench.closed_loop import ClosedLoop
from workbench.lti.delay_certificate import (
    Bound,
    _Scaled,
    certified_bound,
    certify_equation,
    certify_loop,
    lift,
    lmi_blocks,
    scaled_system,
    verify,
)
from workbench.lti.linear_loop import linearize
from workbench.lti.spectral_roots import (
    DelayEquation,
    axis_crossings,
    delay_equation,
    delay_margin_from_roots,
)

BENCH_A = np.array([[-2.0, 0.0], [0.0, -0.9]])
BENCH_AD = np.array([[-1.0, 0.0], [-1.0, -1.0]])
#: Published: the exact delay margin of the benchmark, and its Jensen (N = 0) and
#: Wirtinger (N = 1) bounds (Seuret & Gouaisbaut, Automatica 2013 and SCL 2015).
BENCH_EXACT, BENCH_JENSEN, BENCH_WIRTINGER = 6.17258, 4.472, 6.059


@pytest.fixture(scope="module")
def bench():
    return certified_bound(BENCH_A, BENCH_AD, orders=range(0, 4), rtol=1e-4)


def test_benchmark_hierarchy_rises_and_stays_below_the_exact_margin(bench):
    bounds = [bench["orders"][n].bound for n in range(4)]
    assert all(b is not None for b in bounds)
    assert all(bench["orders"][n].verified for n in range(4))
    # Each order's search starts from the previous order's certificate, lifted (the
    # hierarchy is nested, test_lifted_certificates_verify_at_higher_orders): they cannot
    # fall, and they rise by more than the bisection's width until they meet the exact value.
    assert bounds == sorted(bounds)
    assert bounds[1] > bounds[0] * 1.3 and bounds[2] > bounds[1] * 1.01
    assert max(bounds) <= BENCH_EXACT
    assert bench["bound"] >= 6.0
    assert bench["exact_margin"] == pytest.approx(BENCH_EXACT, abs=5e-6)
    # The published Jensen and Wirtinger bounds, to the bisection's 1e-4 and the
    # published digits.
    assert bounds[0] == pytest.approx(BENCH_JENSEN, rel=1e-3)
    assert bounds[1] == pytest.approx(BENCH_WIRTINGER, rel=1e-3)


def test_the_certificate_verifies_again_and_covers_every_smaller_delay(bench):
    equation = DelayEquation(BENCH_A, BENCH_AD)
    scaled = scaled_system(equation)
    for n in (0, 2):
        found = bench["orders"][n]
        cert = found.certificate
        matrices = {k: cert[k] for k in ("p", "s", "r")}
        h = cert["scaled_delay"]
        assert h * cert["time_scale"] == found.bound
        assert verify(lmi_blocks(scaled, h, n, **matrices))["verified"]
        # The same matrices for the functional of window τ < h (the interval claim).
        for fraction in (0.5, 0.1, 0.01):
            assert verify(lmi_blocks(scaled, fraction * h, n, **matrices))["verified"]
        # Beyond the exact margin no matrices can verify (soundness): these do not.
        beyond = 1.05 * BENCH_EXACT / cert["time_scale"]
        assert not verify(lmi_blocks(scaled, beyond, n, **matrices))["verified"]
        # A broken certificate fails the check: S negated, or P scaled into indefiniteness.
        assert not verify(lmi_blocks(scaled, h, n, p=matrices["p"], s=-matrices["s"],
                                     r=matrices["r"]))["verified"]
        assert not verify(lmi_blocks(scaled, h, n, p=-matrices["p"], s=matrices["s"],
                                     r=matrices["r"]))["verified"]


#: A bound's keys, in their order (the JSON's of ``workbench certify``).
BOUND_KEYS = ["order", "bound", "verified", "status", "solver", "seconds", "solves",
              "verification", "reason", "certificate", "lifted_from"]


def test_a_bound_is_a_frozen_record_not_a_dict(bench):
    found = bench["orders"][1]
    assert isinstance(found, Bound) and dataclasses.is_dataclass(found)
    assert not isinstance(found, dict)
    with pytest.raises(dataclasses.FrozenInstanceError):
        found.bound = 0.0
    record = found.to_dict()
    assert list(record) == BOUND_KEYS
    assert {k: v for k, v in record.items() if k != "certificate"} == {
        key: getattr(found, key) for key in BOUND_KEYS if key != "certificate"}
    # JSON-ready: the certificate's matrices as lists, the same numbers.
    assert json.loads(json.dumps(record, allow_nan=False)) == record
    assert record["certificate"].keys() == found.certificate.keys()
    for key, value in found.certificate.items():
        np.testing.assert_array_equal(record["certificate"][key], value)
    record["certificate"]["p"][0][0] = 1e9  # a copy: the result stays what it was
    assert found.certificate["p"][0, 0] != 1e9
    hash(found)  # hashable (the matrices are left out)
    # Without a certificate (no delay certified): None, and the record is JSON too.
    none = certify_equation(DelayEquation([[0.5]], [[0.2]]), 1)
    assert none.certificate is None and none.to_dict()["certificate"] is None
    assert json.loads(json.dumps(none.to_dict(), allow_nan=False)) == none.to_dict()


def test_scaling_is_exact():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 4)) * np.array([1e3, 1.0, 1e-2, 10.0])[:, None]
    ad = rng.normal(size=(4, 4))
    scaled = _Scaled.of(DelayEquation(a, ad))
    d, t0 = scaled.state_scale, scaled.time_scale
    for value in (*d, t0):
        assert value == 2.0 ** round(np.log2(value))  # powers of two
    back = scaled.a / t0 * d[:, None] / d[None, :]
    np.testing.assert_array_equal(back, a)  # exactly: no rounding anywhere
    np.testing.assert_array_equal(scaled.ad / t0 * d[:, None] / d[None, :], ad)


def _random_systems(count: int):
    """Stable-at-zero random 2- and 3-state systems with a finite exact margin."""
    rng = np.random.default_rng(2024)
    found = []
    while len(found) < count:
        n = int(rng.integers(2, 4))
        a = rng.normal(size=(n, n)) - 1.5 * np.eye(n)
        ad = rng.normal(size=(n, n))
        exact = axis_crossings(a, ad)
        if exact["delay_margin"] is not None and 0.05 < exact["delay_margin"] < 20:
            found.append((a, ad, exact["delay_margin"]))
    return found


@pytest.mark.slow
def test_random_stable_systems_never_beyond_the_spectral_margin():
    for a, ad, exact in _random_systems(6):
        spectral = delay_margin_from_roots(DelayEquation(a, ad), 1.5 * exact,
                                           points=60)["delay_margin"]
        assert spectral == pytest.approx(exact, rel=1e-7)
        result = certified_bound(a, ad, orders=(1, 2), rtol=1e-2)
        assert result["verified"]
        assert 0 < result["bound"] <= spectral, (a, ad)
        # Tight enough to be worth having on such small systems.
        assert result["bound"] > 0.5 * spectral


def test_unstable_without_delay_gets_bound_zero():
    result = certified_bound([[0.5, 0.0], [0.0, -1.0]], [[0.2, 0.0], [0.0, 0.0]], order=1)
    assert result["bound"] == 0.0 and not result["verified"]
    assert "unstable without delay" in result["reason"]
    assert result["exact_reason"] == "unstable without delay"


def test_delay_independent_system_reaches_the_cap():
    # |A_d| < −A in the scalar case: stable for every delay; the search stops at its cap.
    result = certify_equation(DelayEquation([[-2.0]], [[1.0]]), 1, rtol=0.5)
    assert result.verified and result.bound >= 1000
    assert "search cap" in result.reason
    assert axis_crossings([[-2.0]], [[1.0]])["reason"] == "no crossing"


@pytest.mark.slow
def test_paper_loops_within_their_exact_margins():
    nocomp = certify_loop(linearize(ClosedLoop.build("adaptive-nocomp")), (1, 2), rtol=1e-3)
    assert nocomp["form"].startswith("standard")
    assert 0.9 * nocomp["exact_margin"] <= nocomp["bound"] <= nocomp["exact_margin"]
    compensated = certify_loop(linearize(ClosedLoop.build("adaptive")), (0, 1), rtol=1e-2)
    assert compensated["orders"][0].bound is None
    assert "Jensen" in compensated["orders"][0].reason
    assert compensated["form"].startswith("augmented")
    assert 0.9 * compensated["exact_margin"] <= compensated["bound"] \
        <= compensated["exact_margin"]


def test_the_spurious_mode_needs_the_hyperplane():
    # Without the invariant the augmented compensated loop is only marginally stable (its
    # s = 0 mode): no delay can be certified, which is why the hyperplane c = 0 is needed.
    equation = delay_equation(linearize(ClosedLoop.build("adaptive")))
    bare = DelayEquation(equation.a, equation.ad)
    result = certify_equation(bare, 1, rtol=0.5)
    assert result.bound == 0.0 and "unstable without delay" in result.reason


def test_passive_and_refused_laws():
    passive = certify_loop(linearize(ClosedLoop.build("passive")))
    assert passive["bound"] is None and passive["reason"].startswith("passive")


def test_bad_orders_and_tolerances():
    equation = DelayEquation(BENCH_A, BENCH_AD)
    for order in (-1, 11, 1.5):
        with pytest.raises(ValueError, match="order"):
            certify_equation(equation, order)
    with pytest.raises(ValueError, match="rtol"):
        certify_equation(equation, 1, rtol=0.0)


def test_certify_command_on_a_system_file(tmp_path, capsys):
    path = tmp_path / "bench.json"
    path.write_text(json.dumps({"A": BENCH_A.tolist(), "Ad": BENCH_AD.tolist()}))
    assert main(["certify", "--system", str(path), "--json", "--order", "1",
                 "--rtol", "1e-3"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"bound", "orders", "exact_margin"} <= doc.keys()
    assert 6.0 <= doc["bound"] <= BENCH_EXACT
    assert doc["exact_margin"] == pytest.approx(BENCH_EXACT, abs=5e-6)
    assert set(doc["orders"]) == {"0", "1"}
    assert all("certificate" not in b for b in doc["orders"].values())
    assert main(["certify", "--system", str(path), "--order", "0", "--rtol", "1e-2"]) == 0
    out = capsys.readouterr().out
    assert "| 0 |" in out and "exact delay margin 6.17258 s" in out


@pytest.mark.parametrize("content, message", [
    ("not json", "not JSON"),
    ('{"A": [[1]]}', "must hold"),
    ('{"A": [[1, 2]], "Ad": [[1, 2]]}', "square"),
    ('{"A": [[-1]], "Ad": [[-1, 0], [0, -1]]}', "one shape"),
    ('{"A": [["x"]], "Ad": [[1]]}', "finite numbers"),
    ('{"A": [[1e999]], "Ad": [[1]]}', "must be a finite number"),
])
def test_certify_command_refuses_bad_files(tmp_path, capsys, content, message):
    path = tmp_path / "system.json"
    path.write_text(content)
    assert main(["certify", "--system", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_certify_command_options(tmp_path, capsys):
    assert main(["certify", "--system", str(tmp_path / "missing.json")]) == 2
    assert "not a readable file" in capsys.readouterr().err
    assert main(["certify", "--order", "11"]) == 2
    assert "order" in capsys.readouterr().err
    assert main(["certify", "--controller", "passive,lqr-predictor", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["certificates"]
    assert doc["passive"]["bound"] is None and doc["lqr-predictor"]["bound"] is None
    assert "memory" in doc["lqr-predictor"]["reason"]


def test_the_fallback_solver_is_verified_too():
    # SCS alone (first-order, less accurate): still verified, still below the exact value.
    result = certified_bound(BENCH_A, BENCH_AD, orders=(0, 1), rtol=1e-2, solvers=("SCS",))
    for n in (0, 1):
        found = result["orders"][n]
        assert found.solver == "SCS" and found.verified
        assert 0.9 * (BENCH_JENSEN, BENCH_WIRTINGER)[n] < found.bound <= BENCH_EXACT


#: Stable for every delay (no crossing), yet the solver's order-1 search alone stopped
#: below order 0's bound (968.8 s against 779.6 s at rtol 1e-4): the hierarchy must lift.
NONMONOTONE_A = [[-0.3570151479607297, -5.406097690780631],
                 [5.406097690780631, -0.35701514796072975]]
NONMONOTONE_AD = [[-0.11833166103072756, -0.31467746194167096],
                  [0.11575553202926883, 0.3500758755753252]]


def test_lifted_certificates_verify_at_higher_orders(bench):
    # The nesting claim of `lift`, in floating point: order 0's matrices padded with zeros
    # are a certificate of orders 1 and 2 at the same delay; the same for order 1 → 3.
    scaled = scaled_system(DelayEquation(BENCH_A, BENCH_AD))
    for low, high in ((0, 1), (0, 2), (1, 3)):
        cert = bench["orders"][low].certificate
        lifted = lift(cert, high, 2)
        assert lifted["p"].shape == (2 * (high + 1),) * 2
        assert verify(lmi_blocks(scaled, cert["scaled_delay"], high, **lifted))["verified"]


def test_the_hierarchy_does_not_fall():
    result = certified_bound(NONMONOTONE_A, NONMONOTONE_AD, orders=(0, 1), rtol=1e-3)
    b0, b1 = (result["orders"][n] for n in (0, 1))
    assert b0.verified and b1.verified
    assert b1.bound >= b0.bound
    # Here the solver's own order-1 certificates stop below order 0's bound: the bound
    # is order 0's certificate, lifted.
    assert b1.lifted_from == 0 and b1.bound == b0.bound
    assert result["exact_reason"] == "no crossing"  # so no bound can be unsound here


def test_solver_failure_is_no_statement():
    # A solver that is not there: every SDP fails; that says nothing about the system
    # (None), unlike an unstable system's 0.0.
    result = certify_equation(DelayEquation(BENCH_A, BENCH_AD), 1, rtol=0.5,
                              solvers=("NO_SUCH_SOLVER",))
    assert result.bound is None and not result.verified
    assert result.reason.startswith("solver failed")


def test_tiny_matrices_are_not_called_unstable(tmp_path, capsys):
    # Stable for every delay; an absolute tolerance called −5e-15 "not negative".
    result = certify_equation(DelayEquation([[-1e-14]], [[0.5e-14]]), 1, rtol=0.5)
    assert result.verified and result.bound > 0
    assert "unstable" not in (result.reason or "")


def test_certify_command_refuses_overflow_and_mixed_options(tmp_path, capsys):
    path = tmp_path / "huge.json"
    path.write_text('{"A": [[1e308, 2], [3, 4]], "Ad": [[1e308, 0], [0, 0]]}')
    assert main(["certify", "--system", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: system: {str(path)!r}: entries of A and Ad must have "
                          "magnitude <= 1e+100") and len(err.strip().splitlines()) == 1
    path.write_text('{"A": [[-1]], "Ad": [[0.5]]}')
    assert main(["certify", "--system", str(path), "--controller", "lqr"]) == 2
    assert "--controller" in capsys.readouterr().err
