"""Results as files: simulate --out (CSV, NetCDF), freq --out (CSV) and --plot (PNG, SVG);
the frequency table against an independent solution of the linearised loop."""

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main
from workbench.core.params import SimulationSettings
from workbench.explore.exports import FREQUENCY_COLUMNS, SIGNAL_UNITS
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.sim.simulation import simulate


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _read_csv(path):
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return rows[0], rows[1:]


def test_simulate_csv_is_every_signal_with_its_unit(tmp_path, capsys):
    path = tmp_path / "run.csv"
    code, out, err = run(capsys, "simulate", "--controller", "adaptive", "--duration", "0.3",
                         "--json", "--out", str(path))
    assert code == 0 and "wrote 3000 samples" in err
    header, rows = _read_csv(path)
    names = [h.split(" [")[0] for h in header]
    assert names == ["t", "z_s", "zdot_s", "z_u", "zdot_u", "q", "qdot", "u", "u_applied",
                     "theta_hat", "e1", "e2", "sprung_acc", "suspension_travel",
                     "tire_load", "tire_deflection"]
    assert header[names.index("sprung_acc")] == "sprung_acc [m/s²]"
    assert all(h.endswith(f"[{SIGNAL_UNITS[n]}]") for h, n in zip(header, names, strict=True))
    data = np.array(rows, dtype=float)
    assert data.shape == (3000, len(names))
    # The same doubles as the run itself (17 significant digits read back exactly).
    result = simulate("adaptive", "bump", settings=SimulationSettings(duration=0.3))
    for name in ("sprung_acc", "u_applied", "theta_hat", "tire_load"):
        np.testing.assert_array_equal(data[:, names.index(name)], result.series[name])
    np.testing.assert_array_equal(data[:, names.index("q")], result.q)
    np.testing.assert_array_equal(data[:, 0], result.t)
    metrics = json.loads(out)["metrics"]
    assert math.sqrt(np.mean(data[:, names.index("sprung_acc")] ** 2)) == pytest.approx(
        metrics["rms_sprung_acc"], rel=1e-12)


def test_simulate_netcdf_with_units_and_attributes(tmp_path, capsys):
    import xarray as xr
    path = tmp_path / "run.nc"
    code, _, _ = run(capsys, "simulate", "--controller", "skyhook", "--duration", "0.2",
                     "--plant", "quarter-car-actuator", "--out", str(path))
    assert code == 0
    with xr.open_dataset(path, engine="scipy") as ds:
        assert ds["t"].attrs["units"] == "s" and ds.sizes["t"] == 2000
        # CF/UDUNITS spellings (review: "m/s²" is not parseable by CF tools).
        assert ds["f_a"].attrs["units"] == "N" and ds["sprung_acc"].attrs["units"] == "m s-2"
        assert ds["zdot_s"].attrs["units"] == "m s-1"
        for name in ds.variables:
            assert re.fullmatch(r"1|[A-Za-z]+(-?[0-9.]+)?( [A-Za-z]+(-?[0-9.]+)?)*",
                                ds[name].attrs["units"]), (name, ds[name].attrs["units"])
        result = simulate("skyhook", "bump", plant="quarter-car-actuator",
                          settings=SimulationSettings(duration=0.2))
        np.testing.assert_array_equal(ds["sprung_acc"].values, result.sprung_acc)
        assert json.loads(ds.attrs["metrics"])["rms_sprung_acc"] == pytest.approx(
            result.metrics()["rms_sprung_acc"], rel=1e-15)
        assert json.loads(ds.attrs["parameters"])["c_sky"] == 15400.0


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--duration", "0.1", "--out", "run.txt"],
     "out: the time-series file must end in .csv or .nc"),
    (["freq", "--points", "10", "--out", "f.json"], "out: the file must end in .csv"),
    (["freq", "--points", "10", "--plot", "f.pdf"], "plot: the file must end in .png or .svg"),
])
def test_bad_file_names_are_one_line_errors(tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, *argv)
    assert code == 2 and err.strip().startswith("error: ") and words in err
    assert len(err.strip().splitlines()) == 1 and not list(tmp_path.iterdir())


def test_out_refuses_a_directory_before_the_run(tmp_path, capsys):
    (tmp_path / "d.csv").mkdir()
    code, _, err = run(capsys, "simulate", "--out", str(tmp_path / "d.csv"))
    assert code == 2 and "is a directory" in err


def _passive_closed_form(vehicle: QuarterCarParameters, omega):
    """The passive quarter car's responses to q, typed from Newton's law (Eq. 2, the
    cubic term has no linear part): 2 × 2 complex solve per frequency."""
    v = vehicle
    out = {"sprung_acc": [], "suspension_travel": [], "tire_load": []}
    for w in omega:
        s = 1j * w
        m = np.array([[v.m_s * s**2 + v.c_s * s + v.k_s, -(v.c_s * s + v.k_s)],
                      [-(v.c_s * s + v.k_s), v.m_u * s**2 + (v.c_s + v.c_u) * s + v.k_s
                       + v.k_u]])
        zs, zu = np.linalg.solve(m, [0.0, v.c_u * s + v.k_u])
        out["sprung_acc"].append(s**2 * zs)
        out["suspension_travel"].append(zs - zu)
        out["tire_load"].append((v.c_u * s + v.k_u) * (zu - 1.0))
    return {k: np.array(x) for k, x in out.items()}


def _augmented_solution(linear, omega):
    """Responses of a LinearLoop by one (n+1)-unknown solve of plant and law together:
    (sI − A)x − b·e^{−sτ}u = e_q + s·e_q̇ and u − K x − k_I·(1 − e^{−sτ})/s·u = 0 (not the
    elimination of u that LinearLoop.response does)."""
    n, out = linear.n, []
    for w in omega:
        s = 1j * w
        z = np.exp(-s * linear.tau)
        m = np.zeros((n + 1, n + 1), dtype=complex)
        m[:n, :n] = s * np.eye(n) - linear.a
        m[:n, n] = -linear.b * z
        m[n, :n] = -linear.k
        m[n, n] = 1 - linear.k_i * (1 - z) / s
        rhs = np.concatenate([linear.e_q + s * linear.e_qd, [0.0]])
        sol = np.linalg.solve(m, rhs)
        x, u = sol[:n], sol[n]
        out.append(linear.c @ x + linear.d_u * z * u + linear.d_q + s * linear.d_qd)
    out = np.array(out)
    return {name: out[:, i] for i, name in enumerate(linear.outputs)}


def test_freq_csv_exact_rows_against_an_independent_solution(tmp_path, capsys):
    from workbench.paper.frequency_study import paper_loops
    path = tmp_path / "f.csv"
    code, out, _ = run(capsys, "freq", "--json", "--points", "120", "--pade-order", "8",
                       "--out", str(path))
    assert code == 0
    doc = json.loads(out)
    header, rows = _read_csv(path)
    assert tuple(header) == FREQUENCY_COLUMNS
    controllers = {r[0] for r in rows}
    assert controllers == {"passive", "adaptive", "adaptive-nocomp"}
    assert {r[1] for r in rows} == {"exact", "pade"}
    omega = np.array(doc["omega"])
    loops = paper_loops()
    checked = 0
    for controller in controllers:
        independent = _augmented_solution(loops[controller], omega)
        if controller == "passive":
            typed = _passive_closed_form(QuarterCarParameters(), omega)
            for k, v in typed.items():
                np.testing.assert_allclose(independent[k], v, rtol=1e-9)
        for output in ("sprung_acc", "suspension_travel", "tire_load"):
            mine = [r for r in rows if r[:3] == [controller, "exact", output]]
            w = np.array([float(r[3]) for r in mine])
            mag = np.array([float(r[4]) for r in mine])
            phase = np.array([float(r[5]) for r in mine])
            np.testing.assert_array_equal(w, omega)
            ref = independent[output]
            np.testing.assert_allclose(mag, np.abs(ref), rtol=1e-6)
            # Phases are unwrapped along ω in the file: equal modulo 360°.
            gap = (phase - np.degrees(np.angle(ref)) + 180.0) % 360.0 - 180.0
            assert np.max(np.abs(gap)) < 1e-6
            assert np.max(np.abs(np.diff(phase))) < 180.0  # unwrapped: no ±360° jumps
            # The JSON's exact magnitudes and phases are the file's.
            np.testing.assert_allclose(doc["exact"][controller][output], mag, rtol=1e-15)
            np.testing.assert_allclose(doc["exact_phase_deg"][controller][output], phase,
                                       rtol=1e-15)
            checked += 1
    assert checked == 9


def test_freq_plot_png_and_svg_one_controller(tmp_path, capsys):
    from workbench.explore.exports import bode_figure, write_figure
    png, svg, table = tmp_path / "b.png", tmp_path / "b.svg", tmp_path / "b.csv"
    code, _, _ = run(capsys, "freq", "--controller", "skyhook", "--points", "50",
                       "--pade-order", "6", "--plot", str(png), "--out", str(table))
    assert code == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    _, rows = _read_csv(table)
    assert {r[2] for r in rows} == {"sprung_acc", "suspension_travel", "tire_load",
                                    "tire_deflection"}
    assert len(rows) == 2 * 4 * 50
    omega = np.geomspace(1, 100, 20)
    fig = bode_figure({"x": {"exact": {"sprung_acc": 1 / (1j * omega + 1)}}}, omega)
    assert len(fig.axes) == 2  # a magnitude and a phase row
    write_figure(svg, fig)
    assert b"<svg" in svg.read_bytes()[:2000]


def test_table3_and_compare_tables_carry_the_comfort_metrics():
    from workbench.explore.compare import Comparison
    from workbench.paper.published import TABLE3
    from workbench.paper.table3 import Table3, Table3Cell
    from workbench.sim.metrics import COMFORT_KEYS
    comfort = {"wk_rms_sprung_acc": 0.55, "vdv_sprung_acc": 1.5, "mtvv_sprung_acc": 0.9,
               "crest_factor_sprung_acc": 4.0,
               "comfort": "a little uncomfortable / fairly uncomfortable"}
    cells = [Table3Cell(road, c, TABLE3[road][c], 0.5, comfort)
             for road in ("bump", "iso-c") for c in ("passive", "adaptive", "adaptive-nocomp")]
    table = Table3(cells, {})
    header, *rows = list(csv.reader(table.to_csv().splitlines()))
    # Units in the headers, full precision (review: 6 digits and no units).
    assert header == ["road", "controller", "paper_rms_sprung_acc [m/s²]",
                      "workbench_rms_sprung_acc [m/s²]", "gap_percent [%]",
                      "wk_rms_sprung_acc [m/s²]", "vdv_sprung_acc [m/s^1.75]",
                      "mtvv_sprung_acc [m/s²]", "crest_factor_sprung_acc [1]", "comfort"]
    assert len(rows) == 6 and set(COMFORT_KEYS) <= {h.split(" [")[0] for h in header}
    assert rows[0][-5:] == ["0.55", "1.5", "0.9", "4.0", comfort["comfort"]]
    assert float(rows[0][4]) == cells[0].gap_percent  # 17 digits: the same double
    assert rows[0][4] == repr(cells[0].gap_percent)
    assert "| Passive | Bump road | 0.55 | 1.5 | 0.9 | 4 | a little uncomfortable / fairly" \
        in table.to_markdown()
    assert table.to_dict()["cells"][0]["vdv_sprung_acc"] == 1.5
    row = {"metrics": {"rms_sprung_acc": 0.5, **{k: comfort[k] for k in COMFORT_KEYS}},
           "comfort": comfort["comfort"],
           "constraints": {"tire_load": True, "suspension_travel": False},
           "diverged": False, "diverged_at": None, "parameters": {}}
    comparison = Comparison(controllers=["skyhook"], labels={"skyhook": "Skyhook"},
                            roads=["bump"], rows={("skyhook", "bump"): row},
                            margins={"skyhook": {"delay_margin": 0.0353,
                                                 "method": "exact (linearised at rest)"}})
    header, line = list(csv.reader(comparison.to_csv().splitlines()))
    values = dict(zip(header, line, strict=True))
    assert values["vdv_sprung_acc [m/s^1.75]"] == "1.5"
    assert values["rms_sprung_acc [m/s²]"] == "0.5" and values["comfort"] == comfort["comfort"]
    assert values["suspension_travel_ok"] == "False" and values["delay_margin [s]"] == "0.0353"
    assert values["mtvv_ratio [1]"] == "" and "basic_method_sufficient" in header


@pytest.mark.parametrize("argv, target", [
    (["simulate", "--out", "{missing}/run.csv"], "workbench.sim.simulation.simulate"),
    (["freq", "--points", "10", "--out", "{missing}/f.csv"],
     "workbench.paper.frequency_study.fig3_data"),
    (["freq", "--points", "10", "--plot", "{missing}/f.png"],
     "workbench.paper.frequency_study.fig3_data"),
    (["table3", "--csv", "{missing}/t.csv"], "workbench.paper.table3.compute_table3"),
    (["compare", "--csv", "{missing}/c.csv"], "workbench.explore.compare.compare"),
    (["compare", "--out", "{missing}/c.png"], "workbench.explore.compare.compare"),
])
def test_a_missing_directory_is_refused_before_the_work(tmp_path, monkeypatch, capsys,
                                                        argv, target):
    """Review: a missing parent directory was reported only after the simulation."""
    def work(*args, **kwargs):
        raise AssertionError("the work ran before the output file was checked")
    monkeypatch.setattr(target, work)
    missing = tmp_path / "no" / "such"
    code, _, err = run(capsys, *(a.format(missing=missing) for a in argv))
    assert code == 2 and "cannot write" in err and "no directory" in err, err
    assert len(err.strip().splitlines()) == 1


def test_an_existing_regular_file_is_replaced_as_the_docs_say(tmp_path, capsys):
    from workbench.explore import exports
    path = tmp_path / "run.csv"
    path.write_text("old")
    assert exports.check_output_file(path, "out", (".csv",)) == path  # allowed: replaced
    code, _, _ = run(capsys, "simulate", "--duration", "0.05", "--out", str(path))
    assert code == 0 and path.read_text().startswith("t [s],")
    assert "existing *regular* file at the target is **replaced**" in exports.__doc__
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "replaces an existing regular file" in readme


def test_bode_uses_the_colours_of_fig3():
    """Review: freq --plot drew passive in matplotlib's blue, Fig. 3 in grey."""
    from matplotlib.colors import to_rgba

    from workbench.explore.exports import bode_figure
    from workbench.paper.figures import controller_colour
    omega = np.geomspace(1, 100, 10)
    h = 1 / (1j * omega + 1)
    responses = {c: {"exact": {"sprung_acc": h}} for c in ("passive", "adaptive",
                                                           "adaptive-nocomp", "mine")}
    fig = bode_figure(responses, omega)
    colours = [to_rgba(line.get_color()) for line in fig.axes[0].get_lines()]
    assert colours[:3] == [to_rgba(controller_colour(c)) for c in list(responses)[:3]]
    assert colours[0] == to_rgba("0.45")  # passive grey, as Fig. 3
    assert colours[3] not in colours[:3]
