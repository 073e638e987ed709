"""The Table 2 inverse problem (workbench.paper.gain_fit, ``workbench calibrate``): the
objective against a direct computation, the global stage against simulate, determinism for
a seed, the box's validation, the sensitivity estimator on a closed form, and a tiny run
end to end whose best point re-simulates to its reported cells."""

import json
import math

import numpy as np
import pytest
from conftest import needs_compiler

from workbench.cli import main
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.params import SimulationSettings
from workbench.paper import fit_search, fit_sensitivity, gain_fit
from workbench.paper.gain_fit import CELLS, FitBox, fit_gains, objective, table3_cells
from workbench.roads.profiles import Bump, IsoRoad
from workbench.sim.simulation import simulate

pytestmark = needs_compiler

#: Table 3 as printed in the paper (typed here again, not read from paper.published).
PUBLISHED = {"adaptive/bump": 0.0854, "adaptive-nocomp/bump": 0.1688,
             "adaptive/iso-c": 0.3446, "adaptive-nocomp/iso-c": 0.512}
#: Short horizons for the tests (the bump starts at 1 s).
SHORT = {"bump_duration": 1.5, "iso_duration": 1.0}
TINY = dict(local_evaluations=8, oat_points=2, starts=1, **SHORT)


def direct_cells(gains, bump_duration, iso_duration):
    """The four cells by simulate, with the roads built here (not by explore.scenarios)."""
    roads = {"bump": (Bump(), SimulationSettings(duration=bump_duration)),
             "iso-c": (IsoRoad("C", speed=19.0, seed=1), SimulationSettings(
                 duration=iso_duration))}
    out = {}
    for cell in CELLS:
        controller, road = cell.split("/")
        out[cell] = simulate(controller, roads[road][0], None, gains, roads[road][1],
                             backend="python").metrics()["rms_sprung_acc"]
    return out


@pytest.mark.slow
def test_objective_against_a_direct_computation():
    gains = AdaptiveParameters(k1=20.0, k2=5.0)
    cells = table3_cells(gains, **SHORT)  # c backend, table3's scenarios
    direct = direct_cells(gains, **SHORT)  # python backend, roads built here
    for c in CELLS:
        assert cells[c] == pytest.approx(direct[c], rel=1e-9)
    by_hand = sum(((direct[c] - PUBLISHED[c]) / PUBLISHED[c]) ** 2 for c in CELLS)
    assert objective(cells) == pytest.approx(by_hand, rel=1e-9)
    assert objective(PUBLISHED) == 0.0
    assert objective({**PUBLISHED, "adaptive/iso-c": None}) == math.inf


def test_box_maps_the_unit_cube_as_documented():
    box = FitBox()
    g = box.parameters([0.5, 0.0, 1.0, 0.0, 1.0, 0.25], "true")
    assert g.k1 == pytest.approx(math.sqrt(0.5 * 200.0))  # log: the geometric mean
    assert g.k2 == pytest.approx(0.5) and g.r == pytest.approx(1e-2)
    assert g.theta_min == pytest.approx(1 / 600) and g.theta_max == pytest.approx(1 / 200)
    assert g.theta_hat0 == pytest.approx(1 / 600 + 0.25 * (1 / 200 - 1 / 600))
    assert g.e2_theta == "true"
    x = np.array([0.1, 0.9, 0.3, 0.7, 0.2, 0.6])
    np.testing.assert_allclose(box.unit(box.parameters(x, "estimate")), x, atol=1e-12)
    # The stand-ins lie inside the default box; a gain beyond it does not.
    assert box.unit(AdaptiveParameters()) is not None
    assert box.unit(AdaptiveParameters(k1=500.0)) is None
    # Every point holds the true θ = 1/324 inside [θ_min, θ_max] (Eq. 3).
    for u in gain_fit.unit_points(64, "sobol", 3):
        g = box.parameters(u, "estimate")
        assert g.theta_min < 1 / 324 < g.theta_max


@pytest.mark.parametrize("changes, word", [
    ({"k1": (0.0, 10.0)}, "k1"),
    ({"k2": (10.0, 1.0)}, "k2"),
    ({"r": (1e-5, 1e4)}, "r"),
    ({"theta_min": (1 / 600, 1 / 300), "theta_max": (1 / 310, 1 / 200)}, "theta_min"),
    ({"e2_theta": ("estimate", "oracle")}, "e2_theta"),
    ({"e2_theta": ()}, "e2_theta"),
    ({"k1": ("a", 2)}, "k1"),
])
def test_box_validation(changes, word):
    with pytest.raises(ValueError, match=word):
        FitBox(**changes)


@pytest.mark.parametrize("kwargs, word", [({"budget": 3}, "budget"),
                                          ({"budget": 1.5}, "budget"),
                                          ({"sample_seed": -1}, "sample_seed"),
                                          ({"sampler": "grid"}, "sampler"),
                                          ({"local_evaluations": -1}, "local_evaluations")])
def test_bad_arguments_before_any_run(kwargs, word):
    with pytest.raises(ValueError, match=word):
        fit_gains(**{"budget": 4, **kwargs})


@pytest.mark.parametrize("budget", ["0", "2", "x", "-5", "200000"])
def test_command_line_refuses_a_bad_budget_with_one_message(capsys, budget):
    # --budget 0 used to say "must be >= 1" (argparse) and --budget 2 "[4, 131072]".
    assert main(["calibrate", "--budget", budget]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: budget must be an integer in [4, 131072] (got ")
    assert len(err.splitlines()) == 1


def test_no_compensation_ignores_the_reading_of_eq6():
    # The global stage runs adaptive-nocomp once for both readings: e2 without the
    # compensation integral holds no θ.
    settings = SimulationSettings(duration=1.5)
    a = simulate("adaptive-nocomp", "bump",
                 controller_params=AdaptiveParameters(e2_theta="estimate"),
                 settings=settings, backend="c").series["sprung_acc"]
    b = simulate("adaptive-nocomp", "bump", controller_params=AdaptiveParameters(e2_theta="true"),
                 settings=settings, backend="c").series["sprung_acc"]
    np.testing.assert_array_equal(a, b)


def test_first_order_indices_on_a_closed_form():
    # y = x0 + 2·x1 (x uniform, independent): S0 = 1/5, S1 = 4/5, S2 = 0.
    x = gain_fit.unit_points(4096, "sobol", 1)[:, :3]
    s = fit_sensitivity.first_order_indices(x, x[:, 0] + 2 * x[:, 1], bins=16)
    np.testing.assert_allclose(s, [0.2, 0.8, 0.0], atol=0.01)
    groups = [np.zeros(10), np.ones(10)]
    assert fit_sensitivity.factor_index(groups) == pytest.approx(1.0)


@pytest.mark.slow
def test_tiny_fit_is_deterministic_and_its_samples_are_simulate(tmp_path):
    a = fit_gains(8, 5, **TINY)
    b = fit_gains(8, 5, **TINY)
    da, db = a.to_dict(samples=True), b.to_dict(samples=True)
    da.pop("seconds"), db.pop("seconds")
    assert json.dumps(da, sort_keys=True) == json.dumps(db, sort_keys=True)
    other = fit_gains(8, 6, **TINY).samples["unit"]
    assert not np.allclose(other, a.samples["unit"])
    # Two points of the global stage (the sweep engine) against simulate directly.
    box = FitBox()
    for i in (0, 5):
        for reading in box.e2_theta:
            direct = table3_cells(box.parameters(a.samples["unit"][i], reading), **SHORT)
            for c in CELLS:
                got = a.samples["table3"][reading][c][i]
                if direct[c] is None:
                    assert got is None
                else:
                    assert got == pytest.approx(direct[c], rel=1e-12)
    d = a.document
    assert d["floor"] <= d["best"]["table3"]["adaptive/bump"]
    assert d["best"]["objective"] <= d["defaults"]["objective"]
    # The written result and samples carry their provenance and read back.
    gain_fit.write_fit(a, tmp_path / "fit.json", tmp_path / "fit.npz",
                       command="workbench calibrate test")
    written = json.loads((tmp_path / "fit.json").read_text())
    assert written["provenance"]["command"] == "workbench calibrate test"
    assert {"workbench_version", "date", "git_commit", "git_dirty", "source_hash"} <= set(
        written["provenance"])
    assert written["provenance"]["source_hash"] == gain_fit.source_hash()
    with np.load(tmp_path / "fit.npz") as data:
        np.testing.assert_array_equal(data["unit"], np.asarray(a.samples["unit"]))


@pytest.mark.slow
def test_calibrate_end_to_end_best_is_what_simulate_gives(capsys):
    # Table 3's real durations: best.table3 must be simulate's with best.parameters.
    assert main(["calibrate", "--budget", "4", "--starts", "1", "--local-evaluations", "8",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) >= {"best", "floor", "reachable", "bounds", "evaluations", "seconds"}
    assert set(doc["best"]["table3"]) == set(CELLS) == set(doc["best"]["gaps"])
    gains = AdaptiveParameters(**doc["best"]["parameters"])
    for cell, value in doc["best"]["table3"].items():
        controller, road = cell.split("/")
        again = simulate(controller, "bump" if road == "bump" else "iso-c", controller_params=gains,
                         settings=SimulationSettings(duration=5.0 if road == "bump"
                                                     else 20.0),
                         backend="python" if road == "bump" else "c")
        assert again.metrics()["rms_sprung_acc"] == pytest.approx(value, rel=1e-6)
        assert doc["best"]["gaps"][cell] == pytest.approx(
            100 * (value - PUBLISHED[cell]) / PUBLISHED[cell])
    assert doc["floor"] <= doc["best"]["table3"]["adaptive/bump"]
    assert doc["best"]["objective"] <= doc["defaults"]["objective"]
    assert doc["reachable"] is (max(abs(g) for g in doc["best"]["gaps"].values()) <= 5.0)


def test_the_shipped_result_is_not_stale():
    # The shipped result must come from the current calibrate and simulation code: when
    # this fails, regenerate it (the command is in its provenance; README, "calibrate").
    document, samples = gain_fit.cached_fit()
    provenance = document["provenance"]
    assert {"git_commit", "git_dirty", "source_hash"} <= set(provenance)
    assert provenance["source_hash"] == gain_fit.source_hash(), (
        "workbench/paper/data/gain_fit.json is stale: the sources of "
        f"{gain_fit.CALIBRATE_SOURCES} changed since it was made; regenerate it")
    assert samples["provenance"] == provenance


def test_source_hash_sees_code_not_comments(tmp_path):
    a = tmp_path / "a.py"
    a.write_text('"""doc"""\nx = 1  # one\n\ndef f():\n    """doc"""\n    return x\n')
    b = tmp_path / "b.py"
    b.write_text('"""other doc"""\n# a comment\nx = 1\ndef f():\n    return x\n')
    c = tmp_path / "c.py"
    c.write_text('x = 2\ndef f():\n    return x\n')
    norm = gain_fit._normalised_source
    assert norm(a) == norm(b) != norm(c)
    assert len(gain_fit.source_hash()) == 64


#: Modules a calibrate run imports that parse, store, report or register but compute none of
#: the fit's numbers (everything else it imports must be in CALIBRATE_SOURCES); and the
#: command line, every module of it (:data:`_COMMAND_LINE`).
_NOT_NUMBERS = {"__init__.py", "launcher.py", "core/__init__.py",
                "core/cache.py", "core/interruption.py", "core/json_output.py",
                "core/memory.py", "core/numerals.py", "core/output_file.py",
                "core/output_directory.py", "core/source_digest.py", "core/provenance.py",
                "core/extras.py", "core/deprecation.py", "codegen/__init__.py",
                "controllers/registry.py", "models/registry.py", "lti/__init__.py",
                "paper/__init__.py", "explore/__init__.py", "roads/__init__.py",
                "explore/exports.py"}
#: The package of the command line: it parses and prints, the library computes.
_COMMAND_LINE = "cli/"


@needs_compiler
def test_calibrate_sources_cover_what_a_calibrate_run_imports(tmp_path):
    # A module that decides the fit's numbers but is not hashed would let a stale result
    # pass for fresh. A new process with an empty cache (so the code generators run too).
    import os
    import subprocess
    import sys
    from pathlib import Path
    # The probe names its modules relative to the package it imported, and runs outside
    # the checkout, so that it imports the installed package as this test does (a plain
    # install copies the sources; ``-c`` would put the checkout first on the path).
    probe = ("import sys\nfrom pathlib import Path\nimport workbench\n"
             "from workbench.cli import main\ntry:\n"
             "    main(['calibrate', '--budget', '4', '--starts', '0', '--json'])\n"
             "except SystemExit:\n    pass\n"
             "root = Path(workbench.__file__).resolve().parent\n"
             "print('\\n'.join(sorted(Path(m.__file__).resolve().relative_to(root).as_posix()\n"
             "      for n, m in list(sys.modules.items())\n"
             "      if n.split('.')[0] == 'workbench' and getattr(m, '__file__', None))),"
             " file=sys.stderr)\n")
    env = {**os.environ, "WORKBENCH_CACHE": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          env=env, timeout=600, cwd=tmp_path)
    package = Path(gain_fit.__file__).resolve().parents[1]
    imported = {line for line in done.stderr.splitlines() if line.endswith(".py")}
    assert "paper/gain_fit.py" in imported and "codegen/lane_code.py" in imported, \
        done.stderr[-2000:]
    hashed = {p.relative_to(package).as_posix() for pattern in gain_fit.CALIBRATE_SOURCES
              for p in package.glob(pattern)}
    assert {m for m in imported - hashed - _NOT_NUMBERS
            if not m.startswith(_COMMAND_LINE)} == set()
    assert "cli/calibrate.py" in imported  # the control: the command line's modules are seen


def test_the_shipped_result_reproduces_and_names_its_provenance():
    document, samples = gain_fit.cached_fit()
    provenance = document["provenance"]
    assert provenance["command"].startswith("workbench calibrate")
    assert {"workbench_version", "date", "seconds"} <= set(provenance)
    assert samples["provenance"] == provenance
    gains = AdaptiveParameters(**document["best"]["parameters"])
    again = table3_cells(gains)  # Table 3's durations, c backend: four runs, ~0.1 s
    for cell, value in document["best"]["table3"].items():
        assert again[cell] == pytest.approx(value, rel=1e-6)
    n = len(samples["unit"])
    assert n == document["budget"]
    assert all(v.shape == (n,) for t in samples["table3"].values() for v in t.values())


# --- the review's findings (review 13) ------------------------------------------------------

#: Claims a search cannot make: impossibility, or a causal clause the numbers refute.
IMPOSSIBLE = ("out of reach on this cell alone", "at any parameters", "Not reachable in the box",
              "does not cancel it", "no point of the box lies")


@pytest.fixture(scope="module")
def tiny():
    """A tiny fit at short horizons (its floor is above the paper's bump value)."""
    return fit_gains(8, 5, **TINY)


@pytest.mark.slow
def test_answer_states_a_search_result_not_an_impossibility(tiny):
    d = tiny.document
    text = " ".join([d["answer"], *d["findings"]])
    for claim in IMPOSSIBLE:
        assert claim not in text
    assert d["answer"].startswith(f"Not found in {d['evaluations']} parameter sets")
    assert "upper bound" in text
    assert d["floor_is"].endswith("upper bound of the box's true floor")
    # The floor sentence follows the numbers: here the paper's value is below the floor.
    assert d["floor"] > PUBLISHED["adaptive/bump"]
    assert "not found in this search" in d["findings"][0]


@pytest.mark.slow
def test_delay_mismatch_wording_follows_the_numbers(tiny):
    d = tiny.document
    (finding,) = [f for f in d["findings"] if f.startswith("Delay mismatch")]
    m = d["best"]["delay_mismatch"]["adaptive/bump"]
    word = "offsets part of it" if m["rms_sprung_acc"] < m["rms_delay_residual"] else "adds to it"
    assert f"at the best point, adaptive/bump: residual {m['rms_delay_residual']:.3g}" in finding
    assert finding.split("at the best point, adaptive/bump:")[1].split(";")[0].endswith(word)
    # total² = residual² + rest² + 2ρ·residual·rest (the rest: z̈_s minus the residual).
    total2 = (m["rms_delay_residual"] ** 2 + m["rms_rest"] ** 2
              + 2 * m["correlation"] * m["rms_delay_residual"] * m["rms_rest"])
    assert math.sqrt(total2) == pytest.approx(m["rms_sprung_acc"], rel=1e-3)  # ρ: centred


def test_shipped_answer_matches_its_numbers():
    # The floor found (0.0806) is below the paper's 0.0854 while the residual there is
    # above it: the answer must say the bump alone is reachable, and never that the rest
    # of z̈_s "does not cancel" the residual.
    d, _ = gain_fit.cached_fit()
    assert d["floor"] < PUBLISHED["adaptive/bump"] and not d["paper_below_floor"]
    assert "the bump with compensation alone is reachable" in d["answer"]
    assert f"a point gives {d['floor']:.4g} m/s²" in d["answer"]
    for claim in IMPOSSIBLE:
        assert claim not in " ".join([d["answer"], *d["findings"]])
    fm = d["floor_point"]["delay_mismatch"]["adaptive/bump"]
    assert fm["rms_delay_residual"] > PUBLISHED["adaptive/bump"] > fm["rms_sprung_acc"]
    assert set(d["floor_point"]["table3"]) == set(CELLS)


def test_shipped_findings_name_the_ordering_break_and_the_shorter_delay():
    d, _ = gain_fit.cached_fit()
    best = d["best"]["table3"]
    assert best["adaptive/bump"] > best["adaptive-nocomp/bump"]  # the paper's order broken
    text = " ".join([d["answer"], *d["findings"]])
    assert (f"on the bump with compensation {best['adaptive/bump']:.3g}, without "
            f"{best['adaptive-nocomp/bump']:.3g}") in text
    (row,) = [r for r in d["delay_readings"] if r["tau"] == 0.005
              and r["parameters"] == "defaults"]
    assert row["objective"] < d["best"]["objective"]
    assert f"At τ = 5 ms the unrefitted stand-ins score {row['objective']:.3g}" in text


@pytest.mark.slow
def test_starts_zero_keeps_the_global_stage():
    # starts = 0 used to throw the global stage away: the best was the stand-ins.
    fit = fit_gains(8, 0, starts=0, oat_points=0, **SHORT)
    d = fit.document
    global_best = min(v for e in fit.samples["objective"].values() for v in e
                      if v is not None)
    assert global_best < d["defaults"]["objective"]
    assert d["best"]["source"] == "global"
    assert d["best"]["objective"] == pytest.approx(global_best, rel=1e-9)


@pytest.mark.slow
def test_counts_and_units_say_what_they_are(tiny):
    d = tiny.document
    assert d["best"]["gaps_percent"] == d["best"]["gaps"]
    assert d["defaults"]["gaps_percent"] == d["defaults"]["gaps"]
    r = d["ordering_and_ratios"]
    assert r["parameter_sets"] == 2 * d["budget"] and r["global_points"] == d["budget"]
    assert r["global_points_ordering_holds"] <= r["global_points_without_divergence"] <= 8
    assert r["ordering_holds"] <= r["points_without_divergence"] <= r["parameter_sets"]
    assert "parameter sets" in r["counted"]
    for entry in d["sensitivity"]["one_at_a_time"].values():
        for row in entry["points"]:
            if "diverged_cells" in row:
                assert (row["objective"] is None) == bool(row["diverged_cells"])


def _fake_fit(value=0.1):
    document = {"answer": "fake", "seconds": 0.0}
    samples = {"unit": [[0.5] * 6],
               "table3": {"estimate": {c: [value] for c in CELLS}}}
    return gain_fit.GainFit(document, samples, {"source_hash": "x"})


def test_out_and_samples_must_differ(tmp_path, capsys):
    path = tmp_path / "fit.json"
    assert main(["calibrate", "--budget", "4", "--out", str(path), "--samples-out",
                 str(path)]) == 2
    assert "same file" in capsys.readouterr().err and not path.exists()
    # The same file under two names (a hard link): refused too, nothing written.
    gain_fit.write_fit(_fake_fit(), path, tmp_path / "s.npz", command="workbench calibrate")
    (tmp_path / "link.npz").hardlink_to(path)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="same file"):
        gain_fit.write_fit(_fake_fit(0.2), path, tmp_path / "link.npz",
                           command="workbench calibrate")
    assert path.read_bytes() == before


def test_refuses_to_replace_a_file_calibrate_did_not_write(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    assert main(["calibrate", "--budget", "4", "--out", str(notes)]) == 2
    assert "not a previous calibrate output" in capsys.readouterr().err
    assert notes.read_text() == "my notes\n"
    npz = tmp_path / "other.npz"
    np.savez(npz, unit=np.zeros(3))
    with pytest.raises(ValueError, match=r"samples_out: .* not a previous calibrate output"):
        gain_fit.write_fit(_fake_fit(), None, npz, command="workbench calibrate")
    # Its own previous outputs are replaced.
    out, samples = tmp_path / "fit.json", tmp_path / "fit.npz"
    gain_fit.write_fit(_fake_fit(0.1), out, samples, command="workbench calibrate a")
    gain_fit.write_fit(_fake_fit(0.2), out, samples, command="workbench calibrate b")
    assert json.loads(out.read_text())["provenance"]["command"] == "workbench calibrate b"
    with np.load(samples) as data:
        assert data["estimate:adaptive/bump"][0] == 0.2


def _state(directory):
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def test_the_pair_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    out, samples = tmp_path / "fit.json", tmp_path / "fit.npz"
    gain_fit.write_fit(_fake_fit(0.1), out, samples, command="workbench calibrate old")
    before = _state(tmp_path)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    # An interrupt while the .npz is written: the old JSON stays (it used to be replaced).
    with monkeypatch.context() as m:
        m.setattr(np, "savez_compressed", interrupted)
        with pytest.raises(KeyboardInterrupt):
            gain_fit.write_fit(_fake_fit(0.2), out, samples, command="workbench calibrate x")
    assert _state(tmp_path) == before  # no temporary file left either
    # The second move fails: the first is put back.
    import os
    real, calls = os.replace, []

    def second_fails(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst)
    with monkeypatch.context() as m:
        m.setattr(os, "replace", second_fails)
        with pytest.raises(ValueError, match="No space left"):
            gain_fit.write_fit(_fake_fit(0.3), out, samples, command="workbench calibrate y")
    assert _state(tmp_path) == before


def test_progress_follows_stderr_not_json(monkeypatch, capsys):
    seen = {}

    class Stop(Exception):
        pass

    def fake(*args, progress=False, **kwargs):
        seen["progress"] = progress
        raise Stop
    monkeypatch.setattr(gain_fit, "fit_gains", fake)
    import sys
    for tty in (True, False):
        monkeypatch.setattr(sys.stderr, "isatty", lambda tty=tty: tty)
        with pytest.raises(Stop):
            main(["calibrate", "--json", "--budget", "4"])
        assert seen["progress"] is tty


def test_notebook_says_search_not_impossibility():
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "notebooks" / "08_calibration.ipynb"
            ).read_text(encoding="utf-8")
    for claim in IMPOSSIBLE:
        assert claim not in text


def _grouped(n: int) -> str:
    """17638 → "17 638" (SI style: four digits stay together)."""
    return str(n) if n < 10_000 else f"{n:,}".replace(",", " ")


def _signed(x: float, fmt: str) -> str:
    return format(x, fmt).replace("-", "−")


def test_readme_numbers_are_the_shipped_results():
    # The README's calibrate section is written by hand: every number it quotes must be
    # the shipped JSON's (regenerating the result without updating the README fails here).
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    start = text.index("The Table 2 inverse problem — which controller parameters")
    section = text[start:text.index("both are shown.", start)]
    d, _ = gain_fit.cached_fit()
    best, std = d["best"], d["defaults"]
    labels = {"adaptive/bump": "with compensation, bump", "adaptive-nocomp/bump":
              "without, bump", "adaptive/iso-c": "with compensation, C road",
              "adaptive-nocomp/iso-c": "without, C road"}
    expected = []
    for c, label in labels.items():
        expected.append(
            f"| {label} | {PUBLISHED[c]:.4f} | {std['table3'][c]:.4f} "
            f"({_signed(std['gaps'][c], '+.0f')} %) | {best['table3'][c]:.4f} "
            f"({_signed(best['gaps'][c], '+.0f')} %) |")
    r = d["ordering_and_ratios"]
    bump, iso = best["delay_mismatch"]["adaptive/bump"], best["delay_mismatch"]["adaptive/iso-c"]
    floor_m = d["floor_point"]["delay_mismatch"]["adaptive/bump"]
    (tau5,) = [x for x in d["delay_readings"] if x["tau"] == 0.005
               and x["parameters"] == "defaults"]
    t5 = tau5["table3"]
    margins = best["delay_margin"]
    floor_margins = d["floor_point"]["delay_margin"]
    expected += [
        f"{_grouped(d['evaluations'])} parameter sets",
        f"{_grouped(d['simulations'])} simulations",
        f"({best['objective']:.2f} against {std['objective']:.3g} at the",
        f"up to {best['gaps']['adaptive/iso-c']:+.0f} %",
        f"the floor found, {d['floor']:.3g} m/s²",
        f"**Floor**: {d['floor']:.3g} m/s²",
        f"C road with compensation is {d['floor_point']['gaps_percent']['adaptive/iso-c']:+.0f} %",
        f"with compensation {best['table3']['adaptive/bump']:.3g} > without "
        f"{best['table3']['adaptive-nocomp/bump']:.3g}",
        f"k1 = {best['parameters']['k1']:.2g}, k2 = {best['parameters']['k2']:.3g}",
        f"delay margins are {1000 * margins['adaptive']['delay_margin']:.0f} ms and "
        f"{1000 * margins['adaptive-nocomp']['delay_margin']:.0f} ms",
        f"(best {d['best_per_reading']['true']:.4g})",
        f"{bump['rms_delay_residual']:.3g} m/s² RMS on the bump",
        f"(total {bump['rms_sprung_acc']:.3g}: the anti-correlated rest, ρ = "
        f"{_signed(bump['correlation'], '.2f')}",
        f"{iso['rms_delay_residual']:.3g} on",
        f"(total {iso['rms_sprung_acc']:.3g}, ρ = {_signed(iso['correlation'], '.2f')})",
        f"at the floor point {floor_m['rms_delay_residual']:.3g}, yet the total is "
        f"{floor_m['rms_sprung_acc']:.3g}",
        f"(ρ = {_signed(floor_m['correlation'], '.2f')})",
        f"delay margin {1000 * floor_margins['adaptive']['delay_margin']:.1f} ms",
        f"has {1000 * floor_margins['adaptive-nocomp']['delay_margin']:.1f} ms",
        f"holds at {_grouped(r['ordering_holds'])} of "
        f"{_grouped(r['points_without_divergence'])}",
        f"{_grouped(r['global_points_ordering_holds'])} of "
        f"{_grouped(r['global_points_without_divergence'])} points",
        f"({r['paper']['bump']:.3f} bump, {r['paper']['iso-c']:.3f} C road)",
        f"stand-ins score {tau5['objective']:.3g}",
        f"({t5['adaptive/bump']:.3g} bump, {t5['adaptive/iso-c']:.3g} C road)",
        f"(ratios {t5['adaptive/bump'] / t5['adaptive-nocomp/bump']:.2f} and "
        f"{t5['adaptive/iso-c'] / t5['adaptive-nocomp/iso-c']:.2f}",
    ]
    first = d["sensitivity"]["first_order"]["objective"]["indices"]
    expected += [f"by k1 (first-order index of\nlog-objective {first['k1']:.2f})",
                 f"k2 ({first['k2']:.2f})"]
    oat = d["sensitivity"]["one_at_a_time"]
    for name in ("k2", "theta_min", "theta_hat0"):
        expected.append(f"{oat[name]['objective_min']:.2f}–{oat[name]['objective_max']:.2f}")
    nocomp_only = [p["value"] for p in oat["k1"]["points"]
                   if p["diverged_cells"] == ["adaptive-nocomp/bump", "adaptive-nocomp/iso-c"]]
    all_four = [p["value"] for p in oat["k1"]["points"] if len(p["diverged_cells"]) == 4]
    expected += [f"at k1 = {nocomp_only[0]:.3g} and {nocomp_only[1]:.3g} the law\n  without "
                 "compensation diverges",
                 f"at {all_four[0]:.3g} and {all_four[1]:.3g} all\n  four cells do"]
    flat = " ".join(section.split())  # line breaks and indents do not matter
    missing = [e for e in expected if " ".join(e.split()) not in flat]
    assert not missing, missing


# --- a margin that cannot be computed, and the workers' bound -------------------------------

def test_a_margin_that_cannot_be_computed_is_null_with_its_reason():
    # θ̂(0) on a bound of Eq. 3: the projection moves θ̂ to first order at rest, so the
    # linearisation refuses the law; the margin is None with the reason, not an error.
    g = AdaptiveParameters()
    margins = gain_fit.delay_margins(AdaptiveParameters(theta_hat0=g.theta_min))
    for c in ("adaptive", "adaptive-nocomp"):
        assert margins[c]["delay_margin"] is None and margins[c]["exceeds_tau"] is None
        assert margins[c]["computed"] is False
        assert margins[c]["reason"].startswith(f"not computed: controller {c}: its memory")
    inside = gain_fit.delay_margins(g)  # the stand-ins: computed, as before
    assert inside["adaptive"]["delay_margin"] > 0.01 and "computed" not in inside["adaptive"]
    json.dumps(margins, allow_nan=False)


@pytest.mark.slow
def test_a_fit_whose_best_point_has_no_margin_keeps_its_result(monkeypatch):
    # The review's `calibrate --budget 4`: minutes of search, then the margin of the best
    # point threw everything away. Here every margin fails: the result stands.
    import workbench.lti.margins as margins_module

    def refuse(loop, *args, **kwargs):
        raise ValueError(f"controller {loop.controller.name}: its memory (theta_hat) is a "
                         "dynamic state of the loop")
    monkeypatch.setattr(margins_module, "margin_summary", refuse)
    fit = fit_gains(4, 0, **TINY)
    doc = fit.to_dict()
    for block in (doc["best"]["delay_margin"], doc["floor_point"]["delay_margin"]):
        assert all(m["delay_margin"] is None and m["computed"] is False
                   and "dynamic state" in m["reason"] for m in block.values())
    assert any("could not be computed" in f for f in doc["findings"])
    json.dumps(doc, allow_nan=False)
    assert "Best point" in fit.to_markdown()


@pytest.mark.parametrize("threads", [0, -1, 1025, 10**6, 1.5, True])
def test_threads_are_bounded_before_any_run(threads, monkeypatch):
    # The global stage (fit_search) is the first step that runs anything.
    monkeypatch.setattr(fit_search, "run_sweep", lambda *a, **k: pytest.fail("a run started"))
    with pytest.raises(ValueError, match=r"^threads must be an integer in \[1, 1024\]"):
        fit_gains(4, threads=threads, **TINY)


def test_the_former_keywords_warn_and_the_json_keeps_the_former_key(monkeypatch):
    # fit_gains(seed=, workers=) are sample_seed= and threads= (as calibrate's options);
    # the result names the sampler's seed sample_seed, and keeps "seed" for a release.
    monkeypatch.setattr(fit_search, "run_sweep", lambda *a, **k: pytest.fail("a run started"))
    with pytest.warns(DeprecationWarning, match="workers= is deprecated, use threads="), \
            pytest.raises(ValueError, match=r"^threads must be"):
        fit_gains(4, workers=0, **TINY)
    with pytest.raises(ValueError, match="give sample_seed only"):
        fit_gains(4, 1, seed=1, **TINY)
    doc, _ = gain_fit.cached_fit()
    assert doc["sample_seed"] == doc["seed"] == 0


def test_command_line_refuses_too_many_workers(capsys):
    # The option may check its bound itself (argparse) or leave it to fit_gains: either
    # way one line naming threads and its range, before any run.
    assert main(["calibrate", "--budget", "4", "--threads", "100000"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "threads must be an integer in [1, " in err
    assert len(err.splitlines()) == 1


@pytest.mark.slow
def test_calibrate_budget_4_writes_its_result(tmp_path, capsys):
    # The review's payload as given: 4 is inside 4-131072, so a result is written (both
    # files) even though the best point cannot be linearised (its θ̂(0) is on a bound).
    out, samples = tmp_path / "fit.json", tmp_path / "fit.npz"
    assert main(["calibrate", "--budget", "4", "--out", str(out), "--samples-out",
                 str(samples), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert json.loads(out.read_text())["best"] == doc["best"] and samples.stat().st_size
    for m in doc["best"]["delay_margin"].values():
        assert (m["delay_margin"] is None) == (m.get("computed") is False)
