"""A sweep's counts are checked before anything of their size exists, and its memory —
the runs of the chunks that run at once and its own share — is estimated and refused
before it is taken (one ``error:`` line naming the parameters, exit 2)."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from workbench.cli import main
from workbench.core.memory import BUDGET_ENV
from workbench.explore import sweep as sweep_module
from workbench.explore.sweep import (
    Axis,
    RandomAxis,
    SweepSpec,
    parse_axis,
    parse_seeds,
    run_sweep,
)
from workbench.roads import profiles

#: Most bytes a refusal may allocate: the parser and the messages, nothing of the sweep's
#: size (the payloads below would take 30 MB to 800 TB).
REFUSAL_BYTES = 8 * 2**20


def _peak(function, *args):
    """``(result or the ValueError raised, peak bytes allocated)`` of ``function(*args)``."""
    tracemalloc.start()
    try:
        try:
            result = function(*args)
        except ValueError as exc:
            result = exc
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _sweep_command(argv, tmp_path, capsys):
    status = main(["sweep", "--controller", "passive", *argv, "--out", str(tmp_path / "s.nc")])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return status, err.strip().splitlines()


@pytest.mark.parametrize("argv, words", [
    # The review's: the sample coordinate of 1e14 entries was built before the count.
    (["--random", "m_s=250:450", "--samples", "100000000000000"],
     "error: samples must be an integer in [1, 1000000] with --random"),
    (["--random", "m_s=250:450", "--samples", "1000000", "--values", "k_s=15000,20000"],
     "error: grid/values/samples: a sweep of 2000000 points (controller 1 × k_s 2 × sample "
     "1000000) is more than 1000000"),
    (["--road", "iso-c", "--seeds", "0:100000", "--grid", "m_s=250:450:100000"],
     "error: grid/values/seeds: a sweep of 10000000000 points"),
])
def test_counts_are_refused_before_anything_of_their_size(argv, words, tmp_path, capsys,
                                                          monkeypatch):
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    (status, err), peak = _peak(_sweep_command, argv, tmp_path, capsys)
    assert status == 2 and err[-1].startswith(words), err
    assert peak < REFUSAL_BYTES + 64 * 100_000 * 2, peak  # the two axes given, no more
    assert list(tmp_path.iterdir()) == []


def test_a_million_values_are_refused_before_they_are_split():
    text = "m_s=" + ",".join(["300"] * 1_000_000)
    error, peak = _peak(parse_axis, "values", text)
    assert isinstance(error, ValueError) and str(error).startswith(
        "values m_s: at most 100000 values (got 1000000)")
    assert peak < REFUSAL_BYTES, peak
    seeds = ",".join(str(i) for i in range(1_000_000))
    error, peak = _peak(parse_seeds, seeds)
    assert isinstance(error, ValueError) and str(error).startswith("seeds: at most 100000")
    assert peak < REFUSAL_BYTES, peak


def test_random_names_are_checked_before_the_samples_are_drawn():
    # 40 names that are no parameters and 200,000 samples: 128 MB of samples were drawn
    # before the first name was found wrong.
    spec = SweepSpec(controllers=("passive",), random=tuple(
        RandomAxis(f"a{i}", 0.0, 1.0) for i in range(40)), samples=200_000)
    error, peak = _peak(sweep_module.validate, spec)
    assert isinstance(error, ValueError) and str(error).startswith(
        "a0 is not a parameter of controller 'passive'")
    assert peak < REFUSAL_BYTES, peak


@pytest.mark.parametrize("name", ["sample", "seed", "controller"])
def test_an_axis_may_not_take_the_sweeps_own_dimension_names(name):
    spec = SweepSpec(controllers=("passive",), axes=(Axis(name, (1.0, 2.0)),))
    with pytest.raises(ValueError, match=f"^{name}: the name of one of the sweep's own"):
        sweep_module.validate(spec)


def test_a_long_horizon_is_refused_before_any_run(tmp_path, capsys, monkeypatch):
    # The review's: 1e8 steps per run were sampled (road and reference at every step) 29 s
    # into the sweep and died allocating 1.49 GiB; simulate refuses the same horizon.
    monkeypatch.setenv(BUDGET_ENV, "4G")
    monkeypatch.setattr(sweep_module, "_compute", lambda *a: pytest.fail("ran"))
    status, err = _sweep_command(["--values", "m_s=300,400", "--duration", "10000"],
                                 tmp_path, capsys)
    assert status == 2 and err == [
        "error: duration/dt: a sweep of 2 runs of up to 100000000 RK4 steps (delays of up "
        "to 100 control periods) needs about 24.2 GiB, more than the memory budget of 4 GiB "
        "(half the available memory, or $WORKBENCH_MEMORY_BUDGET); make it smaller"], err
    assert list(tmp_path.iterdir()) == []


class _Started(Exception):
    """Raised instead of running the chunks: the sweep got past its memory check."""


def _refuse_to_run(*args):
    raise _Started


@pytest.mark.parametrize("backend", ["c", "python"])
def test_the_chunks_running_at_once_are_counted(backend, tmp_path, monkeypatch):
    spec = SweepSpec(controllers=("passive",), backend=backend,
                     axes=(parse_axis("values", "m_s=300,400,500"),), fixed={"duration": 100})
    count, _, extent = sweep_module._validate(spec)
    chunk, parameters = sweep_module._chunk_bytes(spec, extent,
                                                  sweep_module._chunk_size(count, backend))
    own = sweep_module._driver_bytes(spec, count)
    assert parameters == "duration/dt" and chunk > 100 * 10_000 * 100  # ≥ 100 B per step
    monkeypatch.setenv(BUDGET_ENV, str(int(own + 1.5 * chunk)))  # one chunk fits, not two
    monkeypatch.setattr(sweep_module, "_compute", _refuse_to_run)
    with pytest.raises(ValueError, match=r"^duration/dt: a sweep of 3 runs of up to 1000000 "
                                         r"RK4 steps .*, 2 chunks at once \(--workers\), needs"):
        run_sweep(spec, tmp_path / "s.nc", workers=2)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match=r"2 chunks at once \(--workers\)"):
        sweep_module.validate(spec, workers=2)  # what the command line can check first
    assert sweep_module.validate(spec) == sweep_module.validate(spec, workers=1) == 3
    with pytest.raises(_Started):
        run_sweep(spec, tmp_path / "s.nc", workers=1)


def test_a_long_delay_names_its_parameters(monkeypatch):
    # τ = 1000 s at a 0.1 ms period: delay lines of 1e7 commands per lane.
    spec = SweepSpec(controllers=("passive",), backend="c",
                     axes=(parse_axis("values", "m_s=300,400"),),
                     fixed={"duration": 0.01, "tau": 1000.0})
    monkeypatch.setenv(BUDGET_ENV, "50M")
    with pytest.raises(ValueError, match=r"^tau/control_period: a sweep of 2 runs of up to "
                                         r"100 RK4 steps \(delays of up to 10000000 control "
                                         r"periods\) needs about 0.106 GiB"):
        sweep_module.validate(spec)


@pytest.mark.slow
@pytest.mark.parametrize("spec", [
    SweepSpec(controllers=("passive",), random=(RandomAxis("m_s", 250, 450),
              RandomAxis("k_s", 1e4, 2e4)), samples=10_000),
    SweepSpec(controllers=("passive", "skyhook"), axes=(
        Axis("m_s", tuple(250.0 + i for i in range(20))),
        Axis("k_s", tuple(1e4 + i for i in range(25))), Axis("c_s", (1e3, 2e3, 3e3, 4e3))),
        road="iso-c", seeds=(1, 2, 3, 4, 5)),
], ids=["random", "grid"])
def test_the_estimate_of_the_sweeps_own_share_holds(spec, tmp_path):
    # Everything the sweep's process holds of its size at the end — the sample table, the
    # results, the Dataset, the NetCDF payload, the CSV table — within the estimate that
    # is checked before the sample table is drawn.
    rng = np.random.default_rng(1)

    def finish(spec):
        count = int(np.prod(list(spec.sizes().values())))
        table = spec.sample_table()
        results = sweep_module._Results(count)
        for k in sweep_module.ROW_KEYS:
            results.values[k][:] = rng.random(count)
            if k in sweep_module._FLAGS:
                results.values[k][:] = results.values[k] > 0.5
        dataset = sweep_module._dataset(spec, results, "workbench sweep …", table)
        dataset.attrs["seconds"] = 1.0
        sweep_module._write_outputs(dataset, tmp_path / "s.nc", tmp_path / "s.csv")
    # Once small: the imports and the sampler's tables are the process's, not the points'.
    finish(SweepSpec(**{**spec.__dict__, "samples": 4 if spec.random else 0}))
    count = int(np.prod(list(spec.sizes().values())))
    _, peak = _peak(finish, spec)
    estimate = sweep_module._driver_bytes(spec, count)
    assert peak <= estimate, (peak / count, estimate / count)
    assert estimate <= 4 * peak, (peak / count, estimate / count)  # and not far above it


def test_a_chunk_builds_each_road_once(monkeypatch):
    # The points of a chunk that drive the same road share it (each built its own: an ISO
    # realisation holds up to 160 MB of harmonics).
    built, real = [], profiles.make_road
    monkeypatch.setattr(profiles, "make_road", lambda *a, **k: built.append(a) or real(*a, **k))
    spec = SweepSpec(controllers=("passive",), road="iso-c", backend="c", seeds=(2,),
                     axes=(parse_axis("values", "m_s=250,300,350,400"),),
                     fixed={"duration": 0.2})
    rows = sweep_module._run_chunk(spec, list(sweep_module.sweep_points(spec)))
    assert len(rows) == 4 and len(built) == 1


def test_the_roads_of_a_chunk_are_counted(monkeypatch):
    # At 1000 m/s for 1000 s an ISO realisation holds 2.8 million harmonics (90 MB), and a
    # chunk of many seeds holds as many: they were not counted.
    spec = SweepSpec(controllers=("passive",), road="iso-c", backend="c",
                     seeds=tuple(range(256)),
                     fixed={"duration": 1000.0, "dt": 1e-3, "speed": 1000.0})
    monkeypatch.setenv(BUDGET_ENV, "1T")
    count, _, extent = sweep_module._validate(spec)
    size = sweep_module._chunk_size(count, spec.backend)
    assert size > 1 and len(extent.roads) == size
    assert extent.road_bytes >= 32 * 2.8e6  # what the realisation keeps
    chunk, _ = sweep_module._chunk_bytes(spec, extent, size)
    without_half_the_roads = (sweep_module._driver_bytes(spec, count) + chunk
                              - size / 2 * extent.road_bytes)
    monkeypatch.setenv(BUDGET_ENV, str(int(without_half_the_roads)))
    with pytest.raises(ValueError, match=r"^duration/dt: a sweep of 256 runs of up to 1000000"):
        sweep_module.validate(spec)
