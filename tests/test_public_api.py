"""The public API: ``import workbench as wb`` — lazy, complete, and the same numbers as
the engines behind it."""

import json
import subprocess
import sys

import numpy as np
import pytest

import workbench as wb
from workbench.closed_loop import ClosedLoop
from workbench.lti.delay_certificate import certify_loop
from workbench.lti.linear_loop import linearize
from workbench.lti.margins import delay_margin
from workbench.lti.spectral_roots import characteristic_roots

HEAVY = ("sympy", "scipy", "casadi", "xarray", "dask", "matplotlib", "cvxpy", "control",
         "numpy")


def test_importing_the_package_loads_nothing_heavy_and_lists_every_name():
    probe = ("import sys, json\nimport workbench as wb\n"
             f"heavy = [m for m in {HEAVY!r} if m in sys.modules]\n"
             "print(json.dumps([heavy, wb.__all__, sorted(dir(wb))]))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120, check=True)
    heavy, names, listed = json.loads(done.stdout)
    assert heavy == []
    assert {"Plant", "Controller", "ClosedLoop", "simulate", "sweep", "margins", "roots",
            "certify", "codegen"} <= set(names)
    assert set(names) <= set(listed)


@pytest.mark.parametrize("name", wb.__all__)
def test_every_public_name_resolves_to_a_documented_object(name):
    value = getattr(wb, name)
    assert (value.__doc__ or "").strip(), name


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError):
        wb.no_such_thing  # noqa: B018


def test_margins_are_the_crossing_method_s_numbers_typed():
    loop = ClosedLoop.build("lqr")
    m = wb.margins(loop, all_margins=True)
    exact = delay_margin(linearize(loop, loop.settings.tau))
    assert m.delay_margin == exact.delay_margin
    assert m.crossing_frequency == exact.crossing_frequency
    assert m.stable_without_delay is True and m.reason is None
    from workbench.lti.margins import DEFAULT_BAND, loop_margins
    classical = loop_margins(linearize(loop, loop.settings.tau), DEFAULT_BAND, stable=True)
    from workbench.core.json_output import standard
    assert m.to_dict()["loop_margins"] == standard(classical)
    with pytest.raises(TypeError):
        m.loop_margins["gain_margin"] = 0.0  # read-only, all the way down
    assert isinstance(m.loop_margins["band"], tuple)
    hash(m)  # a frozen result is hashable
    record = m.to_dict()
    assert {k: v for k, v in record.items() if k != "loop_margins"} == exact.to_dict()
    json.dumps(record)  # JSON-ready
    record["delay_margin"] = -1.0  # a copy: the result stays what it was
    assert m.to_dict()["delay_margin"] == exact.delay_margin
    with pytest.raises(AttributeError):
        m.delay_margin = 0.0  # frozen


def test_a_passive_loop_has_no_margin_and_says_why():
    m = wb.margins("passive")
    assert m.delay_margin is None and m.reason == "passive"


def test_roots_are_the_collocation_s_roots_typed():
    loop = ClosedLoop.build("lqr")
    tau = loop.settings.tau
    r = wb.roots(loop, count=6)
    raw = characteristic_roots(linearize(loop, tau), tau, count=6)
    assert r.tau == tau and r.verified is raw.verified
    assert r.to_dict() == raw.to_dict()  # the engine's record, to the last digit
    assert np.allclose([z.real for z in r.roots], [z[0] for z in raw.roots], rtol=0,
                       atol=1e-12 * max(1.0, abs(r.spectral_abscissa)))
    assert r.spectral_abscissa == max(z.real for z in r.roots)
    assert r.stable is (r.spectral_abscissa < 0)


def test_roots_when_none_was_found_have_no_abscissa(monkeypatch):
    # Newton may converge from none of the discretisation's eigenvalues: the engine's
    # record then has no abscissa (None) and says why; the typed result keeps that.
    import dataclasses

    from workbench.lti import spectral_roots
    found_nothing = {"roots": [], "spectral_abscissa": None, "stable": None,
                     "verified": False, "reason": "the roots could not be counted"}
    real = spectral_roots.characteristic_roots
    monkeypatch.setattr(spectral_roots, "characteristic_roots",
                        lambda *a, **k: dataclasses.replace(real(*a, **k), **found_nothing))
    r = wb.roots("lqr")
    assert r.roots == () and r.spectral_abscissa is None and r.stable is None
    assert not r.verified and r.reason == "the roots could not be counted"
    assert r.to_dict()["spectral_abscissa"] is None


def test_roots_and_margin_agree_on_stability_across_the_margin():
    # Independent engines: collocation roots just inside and just beyond the crossing
    # method's margin lie left and right of the imaginary axis.
    loop = ClosedLoop.build("lqr")
    margin = wb.margins(loop).delay_margin
    assert wb.roots(loop, tau=0.9 * margin).spectral_abscissa < 0
    assert wb.roots(loop, tau=1.1 * margin).spectral_abscissa > 0


def test_a_name_builds_the_loop_and_anything_else_is_a_value_error():
    assert wb.margins("lqr") == wb.margins(ClosedLoop.build("lqr"))
    with pytest.raises(ValueError, match="loop: a ClosedLoop or a controller name"):
        wb.margins(3.0)


@pytest.mark.slow
def test_certify_is_certify_loop_typed():
    loop = ClosedLoop.build("lqr")
    c = wb.certify(loop, orders=range(0, 1))
    raw = certify_loop(linearize(loop, loop.settings.tau), range(0, 1), 1e-4)
    assert c.bound == pytest.approx(raw["bound"], rel=1e-4)  # bisection to rtol
    assert c.verified and c.bound <= c.exact_margin
    assert c.ratio == pytest.approx(c.bound / c.exact_margin)
    record = json.loads(json.dumps(c.to_dict()))  # JSON-ready: matrices as lists
    assert record["bound"] == c.bound and set(record["orders"]) == {"0"}
    assert list(record["orders"]["0"]) == list(raw["orders"][0].to_dict())  # each a Bound's


def test_the_keyword_sweep_is_the_spec_s_sweep():
    from workbench.explore.sweep import Axis, SweepSpec, run_sweep
    fixed = {"duration": 0.05}
    data = wb.sweep("adaptive", grid={"m_s": [250.0, 450.0]}, backend="python", fixed=fixed)
    spec = SweepSpec(controllers=("adaptive",), backend="python", fixed=fixed,
                     axes=(Axis("m_s", (250.0, 450.0)),))
    again = run_sweep(spec)
    for name in again.data_vars:
        np.testing.assert_array_equal(data[name].values, again[name].values)


def test_the_readme_s_first_example_runs_and_prints_what_it_says():
    # The README's Python example is at most five lines, and its comments quote numbers
    # that a run must reproduce (to the digits quoted).
    import contextlib
    import io
    import re
    from pathlib import Path
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split("## In Python", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    lines = block.strip().splitlines()
    assert len(lines) <= 5
    printed = io.StringIO()
    scope: dict = {}
    with contextlib.redirect_stdout(printed):
        exec(compile(block, "README.md", "exec"), scope)  # our own documentation
    shown = [float(v) for v in printed.getvalue().split()]
    quoted = [re.search(r"# ([0-9.]+)\.\.\.", line).group(1) for line in lines[2:4]]
    for value, text in zip(shown, quoted, strict=True):
        assert str(value).startswith(text), (value, text)  # far from a rounding edge
    swept = scope["data"]["rms_sprung_acc"].values.ravel()
    expected = [float(v) for v in lines[4].split("rms_sprung_acc", 1)[1].split()]
    np.testing.assert_allclose(swept, expected, rtol=0, atol=5e-4)


def test_certify_s_record_is_json_and_bad_orders_are_value_errors():
    with pytest.raises(ValueError, match=r"orders must be integers"):
        wb.certify("lqr", orders=5)
    with pytest.raises(ValueError, match=r"orders must be at least one integer"):
        wb.certify("lqr", orders=[])
    with pytest.raises(ValueError, match=r"orders must be at least one integer"):
        wb.certify("lqr", orders=[True])


@pytest.mark.parametrize("call, message", [
    (lambda: wb.roots("lqr", tau="0.01"), "tau must be a number"),
    (lambda: wb.roots("lqr", tau=True), "tau must be a number"),
    (lambda: wb.roots("lqr", count=True), "count must be an integer"),
    (lambda: wb.margins("lqr", all_margins=True, band="ab"), "band must be two"),
    (lambda: wb.margins("lqr", all_margins=True, band=(10.0, 1.0)), "band must be two"),
    (lambda: wb.sweep("lqr", grid={"m_s": "345"}), r"grid\[m_s\] must be a sequence"),
    (lambda: wb.sweep("lqr", grid={"m_s": 250}), r"grid\[m_s\] must be a sequence"),
    (lambda: wb.sweep("lqr", grid={"m_s": ["a"]}), r"grid\[m_s\] must be a sequence"),
    (lambda: wb.sweep("lqr", grid={"m_s": []}), r"grid\[m_s\]: at least one value"),
    (lambda: wb.sweep("lqr", grid={"m_s": [250, 250]}), r"grid/values m_s: .*distinct"),
    (lambda: wb.sweep("lqr", road="iso-c", grid={"m_s": [250]}, seeds=[3, 3]),
     "seeds must be distinct integers >= 0"),
    (lambda: wb.sweep("lqr", road="iso-c", grid={"m_s": [250]}, seeds=[-1]),
     "seeds must be distinct integers >= 0"),
    (lambda: wb.sweep("lqr", grid=["m_s"]), "grid must be a mapping"),
    (lambda: wb.sweep(5), "controllers must be a name"),
    (lambda: wb.sweep(wb.SweepSpec(controllers=("lqr",)), grid={"m_s": [250]}),
     "grid must not be given beside it"),
    (lambda: wb.sweep("lqr", grid={"m_s": [250]}, seeds="12"), "seeds must be"),
    (lambda: wb.sweep("lqr", grid={"m_s": [250]}, seeds=5), "seeds must be"),
])
def test_bad_input_to_a_verb_is_a_value_error_naming_it(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_names_resolved_by_many_threads_at_once_are_whole():
    # First uses from many threads at once imported the same modules concurrently; the
    # import system then handed some thread a half-initialised module (an AttributeError
    # in 4 of 6 runs of 48 threads, before the names were resolved one at a time).
    probe = ("import threading\nimport workbench as wb\n"
             "names = list(wb.__all__) * 3\nerrors = []\n"
             "barrier = threading.Barrier(len(names))\n"
             "def get(name):\n    barrier.wait()\n    try:\n        getattr(wb, name)\n"
             "    except Exception as exc:\n        errors.append(repr(exc))\n"
             "threads = [threading.Thread(target=get, args=(n,)) for n in names]\n"
             "[t.start() for t in threads]\n[t.join() for t in threads]\nprint(errors)\n")
    for _ in range(3):
        done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                              timeout=300, check=True)
        assert done.stdout.strip() == "[]", done.stdout


def test_the_loops_former_keyword_and_attribute_warn_and_mean_the_same():
    # ClosedLoop's params is controller_params: the old name works for a release, with a
    # DeprecationWarning naming the new one; both names at once is an error.
    gains = wb.AdaptiveParameters(k1=7.0)
    loop = wb.ClosedLoop.build("adaptive", controller_params=gains)
    with pytest.warns(DeprecationWarning, match="params= is deprecated, use controller_params="):
        old = wb.ClosedLoop.build("adaptive", params=gains)
    assert old == loop and old.controller_params.k1 == 7.0
    with pytest.warns(DeprecationWarning, match="ClosedLoop: params is deprecated"):
        assert loop.params is loop.controller_params
    with pytest.warns(DeprecationWarning, match="ClosedLoop.replace: params="):
        other = loop.replace(params=wb.AdaptiveParameters(k1=9.0))
    assert other.controller_params.k1 == 9.0 and other.plant_params == loop.plant_params
    with pytest.raises(ValueError, match="give controller_params only"):
        wb.ClosedLoop.build("adaptive", params=gains, controller_params=gains)
    with pytest.raises(ValueError, match="give controller_params only"):
        loop.replace(params=gains, controller_params=gains)


def test_the_papers_parameters_are_public_and_validated():
    assert wb.QuarterCarParameters().m_s == 324.0
    assert wb.AdaptiveParameters().k1 == 10.0
    with pytest.raises(ValueError, match=r"m_s must be in \[0.001, 1e\+06\] kg"):
        wb.QuarterCarParameters(m_s=-1.0)
    assert issubclass(wb.QuarterCarParameters, wb.Parameters)


def test_a_sweep_spec_runs_through_the_verb_as_it_is():
    # The keywords cover grids; a SweepSpec (random axes, samples) runs through wb.sweep
    # too, and gives the points run_sweep gives.
    from workbench.explore.sweep import RandomAxis, run_sweep
    spec = wb.SweepSpec(controllers=("passive",), backend="python", samples=2,
                        random=(RandomAxis("m_s", 250.0, 450.0),), fixed={"duration": 0.05})
    data, same = wb.sweep(spec), run_sweep(spec)
    assert data.sizes["sample"] == 2
    np.testing.assert_array_equal(data["rms_sprung_acc"], same["rms_sprung_acc"])
