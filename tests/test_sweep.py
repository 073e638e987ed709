"""Sweeps (workbench.explore.sweep): every point equals simulate, the engine does not change
the numbers, an interrupted sweep resumes to the same file, bad grids are one error line."""

import json

import numpy as np
import pytest
import xarray as xr

from workbench.cli import main
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.params import SimulationSettings
from workbench.explore import sweep as sweep_module
from workbench.explore.sweep import SweepSpec, parse_axis, parse_random, run_sweep
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.sim.simulation import simulate

SHORT = {"duration": 1.5}  # the bump (from 1 s) is in


def spec(**changes):
    base = dict(controllers=("adaptive", "skyhook"), road="bump", backend="c",
                axes=(parse_axis("values", "m_s=250,450"), parse_axis("grid", "tau=0.005:0.02:2")),
                fixed=dict(SHORT))
    base.update(changes)
    return SweepSpec(**base)


def assert_same(a: xr.Dataset, b: xr.Dataset, rtol=0.0):
    assert a.sizes == b.sizes
    for name in a.data_vars:
        np.testing.assert_allclose(a[name].values.astype(float), b[name].values.astype(float),
                                   rtol=rtol, atol=0, equal_nan=True, err_msg=name)


def test_every_point_equals_simulate(tmp_path):
    ds = run_sweep(spec(), tmp_path / "s.nc", workers=2)
    assert dict(ds.sizes) == {"controller": 2, "m_s": 2, "tau": 2}
    for controller in ("adaptive", "skyhook"):
        for m_s in (250.0, 450.0):
            for tau in (0.005, 0.02):
                direct = simulate(controller, "bump", QuarterCarParameters(m_s=m_s), settings=
                                  SimulationSettings(tau=tau, **SHORT), backend="c").metrics()
                cell = ds.sel(controller=controller, m_s=m_s, tau=tau)
                for key, value in direct.items():
                    got = float(cell[key])
                    assert (np.isnan(got) if value is None
                            else got == pytest.approx(value, rel=1e-12, abs=0)), key
    on_disk = xr.open_dataset(tmp_path / "s.nc")  # the default engine reads it
    assert_same(ds, on_disk)
    assert json.loads(on_disk.attrs["fixed_parameters"]) == SHORT
    assert not (tmp_path / "s.nc.partial").exists()


def test_backends_and_random_samples_and_csv(tmp_path):
    s = spec(controllers=("adaptive",), axes=(), random=(parse_random("k1=5:20"),
             parse_random("m_s=250:450")), samples=4, sample_seed=3, backend="python")
    python = run_sweep(s, tmp_path / "p.nc", csv=tmp_path / "p.csv", workers=2)
    c = run_sweep(SweepSpec(**{**s.__dict__, "backend": "c"}), tmp_path / "c.nc")
    assert_same(python, c, rtol=1e-9)
    assert python["k1"].dims == ("sample",) and python.sizes["sample"] == 4
    assert 5 <= float(python["k1"].min()) and float(python["k1"].max()) <= 20
    k1, m_s = float(python["k1"][2]), float(python["m_s"][2])
    direct = simulate("adaptive", "bump", QuarterCarParameters(m_s=m_s), AdaptiveParameters(k1=k1),
                      SimulationSettings(**SHORT)).metrics()["rms_sprung_acc"]
    assert float(python["rms_sprung_acc"][0, 2]) == pytest.approx(direct, rel=1e-12)
    lines = (tmp_path / "p.csv").read_text().splitlines()
    assert len(lines) == 1 + 4 and "rms_sprung_acc" in lines[0]


def test_a_cluster_gives_the_same_numbers(tmp_path):
    from distributed import LocalCluster
    # Its HTTP server on loopback, any free port (8787 may be taken on this machine).
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                      dashboard_address="127.0.0.1:0") as cluster:
        remote = run_sweep(spec(), tmp_path / "r.nc", scheduler=cluster.scheduler_address)
    local = run_sweep(spec(), tmp_path / "l.nc")
    assert_same(remote, local)


def test_an_interrupted_sweep_resumes_to_the_same_result(tmp_path, monkeypatch):
    s = spec(axes=(parse_axis("values", "m_s=250,300,350,400,450"),), backend="python")
    whole = run_sweep(s, tmp_path / "whole.nc", workers=2)
    out = tmp_path / "s.nc"
    real, saved = sweep_module._save_chunk, []

    def interrupt_after_two(partial, index, rows):
        if len(saved) == 2:
            raise KeyboardInterrupt  # as a Ctrl-C between two chunks would
        real(partial, index, rows)
        saved.append(index)
    monkeypatch.setattr(sweep_module, "_save_chunk", interrupt_after_two)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(s, out, workers=2)
    monkeypatch.setattr(sweep_module, "_save_chunk", real)
    partial = tmp_path / "s.nc.partial"
    assert not out.exists() and len(list(partial.glob("chunk-*.json"))) == 2
    with pytest.raises(ValueError, match="holds an unfinished sweep: add --resume"):
        run_sweep(s, out)
    other = spec(axes=(parse_axis("values", "m_s=250,300"),), backend="python")
    with pytest.raises(ValueError, match="belongs to a sweep with other arguments"):
        run_sweep(other, out, resume=True)
    resumed = run_sweep(s, out, resume=True, workers=2)
    assert_same(resumed, whole)
    assert out.is_file() and not partial.exists()


def test_the_command(tmp_path, capsys):
    out = tmp_path / "s.nc"
    assert main(["sweep", "--controller", "adaptive", "--values", "m_s=250,450",
                 "--values", "tau=0.005,0.02", "--duration", "1.5", "--k1", "12",
                 "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["runs"] == 4 and doc["dims"] == {"controller": 1, "m_s": 2, "tau": 2}
    ds = xr.open_dataset(out)
    direct = simulate("adaptive", "bump", QuarterCarParameters(m_s=450), AdaptiveParameters(k1=12),
                      SimulationSettings(tau=0.02, duration=1.5), backend="c")
    assert float(ds.rms_sprung_acc.sel(controller="adaptive", m_s=450, tau=0.02)) == \
        pytest.approx(direct.metrics()["rms_sprung_acc"], rel=1e-12)
    assert "--k1 12" in ds.attrs["command"]


@pytest.mark.parametrize("argv, words", [
    (["--grid", "m_s=250:450"], "expected start:stop:num"),
    (["--grid", "m_s=250:450:0"], "num must be an integer in [1, 100000]"),
    (["--grid", "k1=log:0:10:3"], "log spacing needs start > 0"),
    (["--values", "m_s=250,abc"], "values m_s must be a number in ASCII decimal notation"),
    (["--values", "m_s=250,４５０"], "values m_s must be a number in ASCII decimal notation"),
    (["--grid", "m_s=250:450:1_0"], "num must be an integer in [1, 100000]"),
    (["--values", "m_s=250,250"], "values must be distinct"),
    (["--values", "m_s=-5,300"], "m_s must be in [0.001, 1e+06] kg (got -5.0)"),
    (["--values", "tau=0.01,0.00015"], "tau must be >= 0 and a whole multiple"),
    (["--values", "c_sky=1,2"], "c_sky is not a parameter of controller 'adaptive'"),
    (["--values", "nonsense=1,2"], "nonsense is not a parameter"),
    (["--random", "k1=5:20"], "--random needs --samples"),
    (["--random", "k1=20:5", "--samples", "4"], "lo must be < hi"),
    (["--seeds", "1:4"], "seeds apply to iso-* roads only"),
    (["--road", "iso-c", "--seeds", "3,3"], "seeds must be distinct integers >= 0 (got [3, 3])"),
    (["--road", "iso-c", "--seeds=-1,2"], "seeds must be distinct integers >= 0"),
    (["--grid", "m_s=250:450:1000", "--grid", "k1=1:20:1001"], "more than 1000000"),
    (["--values", "m_s=250,450", "--grid", "m_s=250:450:3"], "one axis only"),
])
def test_bad_grids_are_one_error_line_before_any_run(argv, words, tmp_path, capsys,
                                                     monkeypatch):
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    status = main(["sweep", "--controller", "adaptive", *argv, "--out",
                   str(tmp_path / "s.nc")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and err[-1].startswith("error: ") and words in err[-1], err
    assert not (tmp_path / "s.nc").exists() and not (tmp_path / "s.nc.partial").exists()


def test_resume_with_other_workers_and_same_file(tmp_path, monkeypatch):
    # Chunks come from the spec alone: a resumed sweep on another number of workers finds
    # the same chunks, and the file is byte for byte the uninterrupted one.
    s = spec(axes=(parse_axis("values", "m_s=250,275,300,325,350,375,400,425,450"),),
             controllers=("skyhook",), backend="python")
    run_sweep(s, tmp_path / "whole.nc", workers=2, command="workbench sweep …")
    real, saved = sweep_module._save_chunk, []

    def interrupt_after_three(partial, index, rows):
        if len(saved) == 3:
            raise KeyboardInterrupt
        real(partial, index, rows)
        saved.append(index)
    monkeypatch.setattr(sweep_module, "_save_chunk", interrupt_after_three)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(s, tmp_path / "s.nc", workers=2, command="workbench sweep …")
    monkeypatch.setattr(sweep_module, "_save_chunk", real)
    run_sweep(s, tmp_path / "s.nc", resume=True, workers=1, command="workbench sweep …")
    assert (tmp_path / "s.nc").read_bytes() == (tmp_path / "whole.nc").read_bytes()


@pytest.mark.parametrize("argv, words", [
    (["--values", "m_s=300,400", "--m-s", "350"], "m_s: given both as a fixed value"),
    (["--controller", "adaptive,adaptive", "--values", "m_s=300,400"], "each controller once"),
    (["--samples", "3"], "samples: only with --random"),
    (["--road", "iso-c", "--seeds", "1:1000000000"], "seeds: at most 100000"),
    (["--road", "iso-c", "--seed", "2", "--seeds", "1:3"], "not both"),
])
def test_more_bad_sweeps_are_one_error_line(argv, words, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    full = ["sweep", *([] if "--controller" in argv else ["--controller", "adaptive"]), *argv,
            "--out", str(tmp_path / "s.nc")]
    assert main(full) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and words in err[-1], err


def test_outputs_in_missing_directories_are_refused_before_any_run(tmp_path, capsys,
                                                                  monkeypatch):
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    for argv in (["--out", str(tmp_path / "no" / "s.nc")],
                 ["--out", str(tmp_path / "s.nc"), "--csv", str(tmp_path / "no" / "s.csv")]):
        assert main(["sweep", "--values", "m_s=300,400", *argv]) == 2
        assert "does not exist or is not writable" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    foreign = tmp_path / "s.nc.partial"
    foreign.mkdir()
    assert main(["sweep", "--values", "m_s=300,400", "--out", str(tmp_path / "s.nc")]) == 2
    assert "is not a sweep's partial directory" in capsys.readouterr().err


def test_road_seed_is_simulates(tmp_path):
    from workbench.roads.profiles import IsoRoad
    s = SweepSpec(controllers=("passive",), road="iso-c", backend="c", seeds=(2,),
                  fixed={"duration": 1.0})
    ds = run_sweep(s)
    direct = simulate("passive", IsoRoad("C", seed=2), settings=SimulationSettings(
        duration=1.0), backend="c").metrics()["rms_sprung_acc"]
    # The c backend's sweep runs batched lanes: the sums in time order, not numpy's
    # pairwise order (the state itself is the same bits: tests/test_batch.py).
    assert float(ds["rms_sprung_acc"].sel(controller="passive", seed=2)) == pytest.approx(
        direct, rel=1e-12)


def test_one_chunk_of_mixed_points_equals_simulate():
    # The c backend batches a chunk's points by structure, road and horizon: a chunk that
    # mixes controllers (the predictor's structure depends on the delay), delays, road
    # seeds and a reference must still give each point its own simulate numbers.
    from workbench.explore.sweep import _run_chunk, sweep_points
    from workbench.roads.profiles import make_road
    s = SweepSpec(controllers=("adaptive", "lqr-predictor", "skyhook"), road="iso-c",
                  backend="c", axes=(parse_axis("values", "tau=0,0.005,0.01"),),
                  seeds=(1, 2), fixed={"duration": 0.3}, reference="0.005*sin(3*t)")
    points = list(sweep_points(s))
    rows = {tuple(r["index"]): r for r in _run_chunk(s, points)}
    assert len(rows) == len(points) == 18
    for index, controller, params, seed in points:
        direct = simulate(controller, make_road("iso-c", None, seed, duration=0.3),
                          settings=SimulationSettings(duration=0.3, tau=params["tau"]),
                          backend="c", reference="0.005*sin(3*t)")
        for key, value in direct.metrics().items():
            got = rows[index][key]
            assert (np.isnan(got) if value is None
                    else got == pytest.approx(value, rel=1e-12, abs=1e-300)), (index, key)
        assert rows[index]["diverged"] == direct.diverged


def test_the_cluster_given_is_the_one_used(tmp_path):
    from distributed import LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address="127.0.0.1:0") as cluster:
        run_sweep(spec(controllers=("skyhook",)), scheduler=cluster.scheduler_address)
        assert "run_chunk" in cluster.scheduler.task_prefixes  # dask drops the "_"


def test_a_scheduler_without_workers_is_an_error(monkeypatch):
    from distributed import LocalCluster
    monkeypatch.setattr(sweep_module, "WORKER_TIMEOUT", 1.0)
    with LocalCluster(n_workers=0, processes=False, dashboard_address="127.0.0.1:0") as cluster:
        with pytest.raises(ValueError, match="has no worker"):
            run_sweep(spec(controllers=("skyhook",)), scheduler=cluster.scheduler_address)


def test_no_controller_and_one_file_for_two_outputs_are_refused(tmp_path):
    with pytest.raises(ValueError, match="at least one controller"):
        run_sweep(spec(controllers=()), tmp_path / "s.nc")
    with pytest.raises(ValueError, match="must not be the --out file"):
        run_sweep(spec(), tmp_path / "s.nc", csv=tmp_path / "s.nc")
    assert not list(tmp_path.iterdir())


def test_the_file_holds_every_number_of_the_runs(tmp_path):
    ds = run_sweep(spec(controllers=("skyhook",)), tmp_path / "s.nc")
    resolved = json.loads(xr.open_dataset(tmp_path / "s.nc").attrs["parameters"])
    assert resolved == json.loads(ds.attrs["parameters"])
    numbers = resolved["skyhook"]
    assert numbers["c_sky"] == 15400.0 and numbers["duration"] == 1.5
    assert "m_s" not in numbers and "tau" not in numbers  # swept: coordinates
