"""Sweeps: many runs of any plant and controller over a grid, as one labelled Dataset.

A sweep is the outer product of its axes — the controllers, every ``grid``/``values``
axis, the quasi-random ``samples`` (one dimension ``sample``, each sampled parameter a
coordinate along it) and the road ``seed`` — each point one :func:`simulate` run whose
``simulate --json`` metrics become the Dataset's variables (plus ``diverged``,
``diverged_at`` and the two constraints). A parameter is anything ``simulate`` accepts:
a field of the plant's or the controller's parameters, of the simulation settings
(``tau``, ``dt``, ``control_period``, ``duration``) or the road's ``speed``.

Engine: dask.distributed. By default an embedded local cluster (no server to start: one
process per core for the python backend, threads in one process for the compiled ones,
whose runs release the GIL); ``scheduler="tcp://HOST:PORT"`` runs the same chunks on an existing
cluster (the workers need this package and, for a plug-in, its file at the same path).
Chunks of points are the tasks; each finished chunk is written at once to
``OUT.partial/`` (complete files only), so an interrupt keeps every finished chunk and
``resume=True`` with the same arguments runs the rest; the output file is written whole,
only when every point is done, and the partial directory (ours) is then removed.

Examples
--------
>>> axis = parse_axis("grid", "m_s=250:450:3")
>>> axis.name, axis.values
('m_s', (250.0, 350.0, 450.0))
>>> parse_axis("grid", "k1=log:1:100:3").values
(1.0, 10.0, 100.0)
>>> parse_axis("values", "tau=0.005,0.01").values
(0.005, 0.01)
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from workbench.core.params import SimulationSettings
from workbench.sim.metrics import METRIC_KEYS

__all__ = ["MAX_POINTS", "Axis", "RandomAxis", "SweepSpec", "parse_axis", "parse_random",
           "parse_seeds", "run_sweep", "sweep_points"]

#: Most points in one sweep: a hundred thousand runs is hours even batched; more is a
#: mistake in a grid, not a study.
MAX_POINTS = 1_000_000
#: Most values along one axis (a typo such as 5:20:4000 is caught here).
MAX_AXIS = 100_000
#: Seconds to wait for a worker to join an existing scheduler.
WORKER_TIMEOUT = 30.0
#: The metrics of a run, in the order of ``simulate --json``.
METRICS = METRIC_KEYS
_SETTINGS = tuple(f.name for f in fields(SimulationSettings))


@dataclass(frozen=True)
class Axis:
    """One swept parameter and its values (``--grid`` or ``--values``)."""

    name: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class RandomAxis:
    """One parameter sampled in ``[low, high]`` (``--random``)."""

    name: str
    low: float
    high: float


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{what}: {text!r} is not a finite number")
    return value


def _split(kind: str, text: str) -> tuple[str, str]:
    name, sep, spec = text.partition("=")
    name = name.strip().replace("-", "_")
    if not sep or not name.isidentifier():
        raise ValueError(f"--{kind} must be NAME=… with NAME a parameter (got {text!r})")
    return name, spec.strip()


def parse_axis(kind: str, text: str) -> Axis:
    """``--grid NAME=start:stop:num`` (``NAME=log:start:stop:num`` for log spacing) or
    ``--values NAME=x,y,…`` as an :class:`Axis` (``ValueError`` on anything else)."""
    name, spec = _split(kind, text)
    what = f"--{kind} {name}"
    if kind == "values":
        values = tuple(_number(v, what) for v in spec.split(",") if v.strip())
        if not values:
            raise ValueError(f"{what}: no values (expected NAME=x,y,…)")
    else:
        log = spec.startswith("log:")
        parts = spec[4:].split(":") if log else spec.split(":")
        if len(parts) != 3:
            raise ValueError(f"{what}: expected start:stop:num or log:start:stop:num "
                             f"(got {spec!r})")
        start, stop = _number(parts[0], what), _number(parts[1], what)
        try:
            num = int(parts[2])
        except ValueError:
            raise ValueError(f"{what}: num must be an integer in [1, {MAX_AXIS}] "
                             f"(got {parts[2]!r})") from None
        if not 1 <= num <= MAX_AXIS:
            raise ValueError(f"{what}: num must be an integer in [1, {MAX_AXIS}] (got {num})")
        if log and not (start > 0 and stop > 0):
            raise ValueError(f"{what}: log spacing needs start > 0 and stop > 0")
        grid = np.geomspace(start, stop, num) if log else np.linspace(start, stop, num)
        values = tuple(float(v) for v in grid)
    if len(values) > MAX_AXIS:
        raise ValueError(f"{what}: at most {MAX_AXIS} values (got {len(values)})")
    if len(set(values)) < len(values):
        raise ValueError(f"{what}: values must be distinct (they label the axis)")
    return Axis(name, values)


def parse_random(text: str) -> RandomAxis:
    """``--random NAME=lo:hi`` as a :class:`RandomAxis`."""
    name, spec = _split("random", text)
    parts = spec.split(":")
    what = f"--random {name}"
    if len(parts) != 2:
        raise ValueError(f"{what}: expected lo:hi (got {spec!r})")
    low, high = _number(parts[0], what), _number(parts[1], what)
    if not low < high:
        raise ValueError(f"{what}: lo must be < hi (got {low:g}, {high:g})")
    return RandomAxis(name, low, high)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds a:b`` (a ≤ seed < b) or ``a,b,c`` as road seeds."""
    try:
        if ":" in text:
            a, b = (int(v) for v in text.split(":"))
            if b - a > MAX_AXIS:  # before building it: 1:1000000000 would fill the memory
                raise ValueError(f"seeds: at most {MAX_AXIS} (got {b - a})")
            seeds = tuple(range(a, b))
        else:
            seeds = tuple(int(v) for v in text.split(",")[:MAX_AXIS + 1])
            if len(seeds) > MAX_AXIS:
                raise ValueError(f"seeds: at most {MAX_AXIS}")
    except ValueError as exc:
        if str(exc).startswith("seeds:"):
            raise
        raise ValueError(f"seeds must be a:b or a,b,… of integers >= 0 (got {text!r})"
                         ) from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) < len(seeds):
        raise ValueError(f"seeds must be distinct integers >= 0, at least one (got {text!r})")
    return seeds


@dataclass(frozen=True)
class SweepSpec:
    """Everything that defines a sweep (picklable: names and numbers only).

    Attributes
    ----------
    controllers : tuple of str
        Controller names or ``PATH.py:NAME`` plug-ins (a dimension ``controller``).
    plant, road, backend : str
    axes : tuple of Axis
        Outer-product axes, a dimension each.
    random : tuple of RandomAxis
        Parameters sampled together along the dimension ``sample``.
    samples : int
        Number of random samples (0 without ``random``).
    sampler : {"sobol", "lhs"}
    sample_seed : int
        Seed of the sampler.
    seeds : tuple of int
        Road seeds (a dimension ``seed``), empty for the road's default.
    fixed : dict
        Parameters held fixed for every point (as ``simulate`` flags would set them).
    reference : str
        ``x1r(t)`` as ``simulate --reference`` takes it (the expression grammar of
        :mod:`workbench.core.expression`), common to every point; ``""``: zero.
    """

    controllers: tuple[str, ...]
    plant: str = "quarter-car"
    road: str = "bump"
    backend: str = "python"
    axes: tuple[Axis, ...] = ()
    random: tuple[RandomAxis, ...] = ()
    samples: int = 0
    sampler: str = "sobol"
    sample_seed: int = 0
    seeds: tuple[int, ...] = ()
    fixed: dict = field(default_factory=dict)
    reference: str = ""

    def key(self) -> str:
        """A hash of the spec, the plug-in files it names and the workbench's version: a
        partial sweep resumes only into the same sweep (an edited plug-in is another)."""
        from importlib.metadata import PackageNotFoundError, version
        files = {}
        for name in self.controllers:
            path = name.rpartition(":")[0] if ".py:" in name else ""
            if path and Path(path).is_file():
                files[name] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        try:
            release = version("suspension-workbench")
        except PackageNotFoundError:
            release = "?"
        text = json.dumps({"spec": asdict(self), "plug-ins": files, "version": release},
                          sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def dims(self) -> dict[str, list]:
        """Dimension names and coordinates, in order."""
        dims: dict[str, list] = {"controller": list(self.controllers)}
        for axis in self.axes:
            dims[axis.name] = list(axis.values)
        if self.random:
            dims["sample"] = list(range(self.samples))
        if self.seeds:
            dims["seed"] = list(self.seeds)
        return dims

    def sample_table(self) -> dict[str, np.ndarray]:
        """The random samples, one array of ``samples`` values per sampled parameter."""
        if not self.random:
            return {}
        import warnings

        from scipy.stats import qmc
        d = len(self.random)
        engine = (qmc.Sobol(d, scramble=True, seed=self.sample_seed) if self.sampler == "sobol"
                  else qmc.LatinHypercube(d, seed=self.sample_seed))
        with warnings.catch_warnings():
            # Sobol warns when n is not a power of 2 (balance): the user chose n.
            warnings.simplefilter("ignore", UserWarning)
            unit = engine.random(self.samples)
        scaled = qmc.scale(unit, [r.low for r in self.random], [r.high for r in self.random])
        return {r.name: scaled[:, i] for i, r in enumerate(self.random)}


def sweep_points(spec: SweepSpec):
    """Every point of the sweep in C order of :meth:`SweepSpec.dims`:
    ``(index tuple, controller, {parameter: value}, seed or None)``."""
    dims = spec.dims()
    table = spec.sample_table()
    names = list(dims)
    for index in itertools.product(*(range(len(v)) for v in dims.values())):
        where = dict(zip(names, index, strict=True))
        params = {a.name: a.values[where[a.name]] for a in spec.axes}
        if spec.random:
            params.update({k: float(v[where["sample"]]) for k, v in table.items()})
        seed = spec.seeds[where["seed"]] if spec.seeds else None
        yield index, spec.controllers[where["controller"]], params, seed


def _route(loop_parts, name: str):
    """Which part of a run a parameter belongs to: "plant", "controller", "settings",
    "road" (speed) — or None."""
    plant_cls, controller_cls = loop_parts
    if name in {f.name for f in fields(plant_cls)}:
        return "plant"
    if name in {f.name for f in fields(controller_cls)}:
        return "controller"
    if name in _SETTINGS:
        return "settings"
    if name == "speed":
        return "road"
    return None


def _parts(spec: SweepSpec, controller: str, params: dict):
    """(plant, controller, {"plant"|"controller"|"settings"|"road": {name: value}}) of one
    point: every parameter routed to the part that declares it."""
    from workbench.controllers.registry import get_controller
    from workbench.models.registry import get_plant
    from workbench.sim.roads import DEFAULT_ISO_DURATION
    plant, law = get_plant(spec.plant), get_controller(controller)
    parts: dict[str, dict] = {"plant": {}, "controller": {}, "settings": {}, "road": {}}
    for name, value in {**spec.fixed, **params}.items():
        where = _route((plant.parameters, law.parameters), name)
        if where is None:
            raise ValueError(f"{name} is not a parameter of controller {controller!r}, plant "
                             f"{plant.name!r}, the settings or the road")
        parts[where][name] = value
    settings = parts["settings"]
    settings.setdefault("duration", 5.0 if spec.road == "bump" else DEFAULT_ISO_DURATION)
    settings.setdefault("control_period", settings.get("dt", 1e-4))
    return plant, law, parts


def _build(spec: SweepSpec, controller: str, params: dict, seed):
    """(loop, road) of one point; ``ValueError`` naming the parameter if it is invalid."""
    from workbench.closed_loop import ClosedLoop
    from workbench.sim.roads import make_road
    plant, law, parts = _parts(spec, controller, params)
    if seed is not None and spec.road == "bump":
        raise ValueError("seeds apply to iso-* roads only (the bump has no seed)")
    loop = ClosedLoop(plant, law, plant.parameters(**parts["plant"]),
                      law.parameters(**parts["controller"]),
                      SimulationSettings(**parts["settings"]))
    road = make_road(spec.road, parts["road"].get("speed"), seed,
                     duration=loop.settings.duration)
    return loop, road


def _row(result) -> dict:
    metrics = result.metrics()
    row = {k: (math.nan if metrics[k] is None else float(metrics[k])) for k in METRICS}
    row.update({f"{k}_ok": bool(v) for k, v in result.constraints().items()})
    row["diverged"] = bool(result.diverged)
    row["diverged_at"] = math.nan if result.diverged_at is None else float(result.diverged_at)
    return row


def _reference(spec: SweepSpec):
    """The spec's reference as a :class:`workbench.sim.simulation.Reference`."""
    from workbench.sim.simulation import Reference
    return Reference(spec.reference or 0)


def _run_chunk(spec: SweepSpec, points: list) -> list[dict]:
    """Run a chunk of points (a dask task): ``[{"index": …, **row}]``.

    With the ``c`` backend the points that share a structure, a road and a horizon run as
    lanes of one batch (:func:`workbench.sim.batch.simulate_batch`: the same numbers as
    single runs, several times faster); otherwise one :func:`simulate` per point.
    """
    built = [(index, *_build(spec, controller, params, seed))
             for index, controller, params, seed in points]
    reference = _reference(spec)
    if spec.backend != "c":
        from workbench.sim.simulation import simulate
        return [{"index": list(index), **_row(simulate(loop, road, backend=spec.backend,
                                                        reference=reference))}
                for index, loop, road in built]
    from workbench.sim.batch import simulate_batch
    from workbench.sim.casadi_loop import structure
    groups: dict = {}
    for index, loop, road in built:
        s = loop.settings
        key = (structure(loop, period=False), s.steps, s.steps_per_control,
               s.control_period, road)
        groups.setdefault(key, []).append((index, loop))
    rows = {}
    for key, members in groups.items():
        runs = simulate_batch([loop for _, loop in members], key[-1], reference)
        for (index, _), run in zip(members, runs, strict=True):
            rows[tuple(index)] = {"index": list(index), **_row(run)}
    return [rows[tuple(index)] for index, _, _ in built]


def validate(spec: SweepSpec) -> int:
    """Build every point's parameters (and each controller's law once) before any run;
    the first invalid point is one ``ValueError`` naming it. Returns the point count."""
    if not spec.controllers:
        raise ValueError("controller: give at least one controller (a name or PATH.py:NAME)")
    _reference(spec)  # parsed (and checked on the grid) before any run
    count = math.prod(len(v) for v in spec.dims().values())
    if count > MAX_POINTS:
        raise ValueError(f"a sweep of {count} points is more than {MAX_POINTS}: split it")
    if spec.random and spec.samples < 1:
        raise ValueError("samples must be an integer >= 1 with --random")
    names = [a.name for a in spec.axes] + [r.name for r in spec.random]
    if len(set(names)) < len(names):
        raise ValueError("each parameter may be swept by one axis only")
    both = sorted(set(names) & set(spec.fixed))
    if both:
        raise ValueError(f"{', '.join(both)}: given both as a fixed value and as an axis")
    if len(set(spec.controllers)) < len(spec.controllers):
        raise ValueError("controller: each controller once (the names label a dimension)")
    if spec.samples and not spec.random:
        raise ValueError("samples: only with --random")
    for index, controller, params, seed in sweep_points(spec):
        try:
            if all(i == 0 for i in index[1:]):
                loop, _ = _build(spec, controller, params, seed)  # the law, once each
                if spec.reference:  # finite and within bounds on this grid (else ValueError)
                    _reference(spec).at_control_instants(loop.settings)
            else:
                _check_numbers(spec, controller, params, seed)
        except ValueError as exc:
            where = ", ".join(f"{k}={v:g}" for k, v in params.items())
            raise ValueError(f"sweep point ({controller}{', ' if where else ''}{where}"
                             f"{f', seed={seed}' if seed is not None else ''}): {exc}"
                             ) from None
    return count


def _check_numbers(spec: SweepSpec, controller: str, params: dict, seed) -> None:
    """The point's parameter dataclasses, built (validated) without building the law."""
    from workbench.core.params import Interval
    plant, law, parts = _parts(spec, controller, params)
    plant.parameters(**parts["plant"])
    law.parameters(**parts["controller"])
    SimulationSettings(**parts["settings"])
    if "speed" in parts["road"]:
        Interval(0.01, 1000.0, "m/s").check("speed", parts["road"]["speed"])


def _chunks(spec: SweepSpec, size: int) -> list[list]:
    points = list(sweep_points(spec))
    return [points[i:i + size] for i in range(0, len(points), size)]


def _partial_dir(out: Path) -> Path:
    return out.with_name(out.name + ".partial")


def _dataset(spec: SweepSpec, rows: list[dict], command: str):
    import xarray as xr

    import workbench
    dims = spec.dims()
    shape = tuple(len(v) for v in dims.values())
    names = [k for k in rows[0] if k != "index"]
    data = {k: np.full(shape, np.nan) for k in names}
    for row in rows:
        for k in names:
            data[k][tuple(row["index"])] = row[k]
    variables = {}
    for k in names:
        array = data[k].astype(bool) if k == "diverged" or k.endswith("_ok") else data[k]
        variables[k] = (list(dims), array)
    coords = {k: v for k, v in dims.items()}
    for name, values in spec.sample_table().items():
        coords[name] = ("sample", values)
    import dask
    import scipy
    attrs = {"plant": spec.plant, "road": spec.road, "backend": spec.backend,
             "fixed_parameters": json.dumps(spec.fixed, sort_keys=True),
             "command": command,
             "versions": json.dumps({"workbench": getattr(workbench, "__version__", "?"),
                                     "numpy": np.__version__, "xarray": xr.__version__,
                                     "dask": dask.__version__, "scipy": scipy.__version__}),
             "sampler": spec.sampler if spec.random else "", "sample_seed": spec.sample_seed}
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def run_sweep(spec: SweepSpec, out: Path | None = None, *, csv: Path | None = None,
              resume: bool = False, scheduler: str | None = None, workers: int | None = None,
              progress: bool = False, command: str = ""):
    """Run a sweep and return its ``xarray.Dataset`` (written to ``out`` if given).

    Parameters
    ----------
    spec : SweepSpec
    out : pathlib.Path, optional
        NetCDF file (written whole at the end; finished chunks wait in ``out.partial/``).
    csv : pathlib.Path, optional
        Also the long table (one row per point).
    resume : bool
        Finish a sweep interrupted with the same ``spec`` (its ``out.partial/``).
    scheduler : str, optional
        Address of an existing dask.distributed scheduler (default: a local cluster).
    workers : int, optional
        Local workers (default: the number of cores).
    progress : bool
        A progress bar with ETA on stderr.
    """
    from workbench.core.interruption import checkpoint
    from workbench.core.output_file import check_writable_target, write_file
    started = time.perf_counter()
    if out is not None and csv is not None and Path(out).absolute() == Path(csv).absolute():
        raise ValueError("csv: must not be the --out file")
    count = validate(spec)
    for path, name in ((out, "out"), (csv, "csv")):
        if path is not None:
            check_writable_target(Path(path), name)
            parent = Path(path).parent
            if not (parent.is_dir() and os.access(parent, os.W_OK | os.X_OK)):
                raise ValueError(f"{name}: cannot write {path} (its directory {parent} does "
                                 "not exist or is not writable)")
    workers = workers or os.cpu_count() or 1
    # Chunks from the spec alone (about 64, at most 256 points each): a resumed sweep finds
    # the same chunks whatever its number of workers or its cluster.
    size = max(1, min(256, math.ceil(count / 64)))
    chunks = _chunks(spec, size)
    partial = _partial_dir(Path(out)) if out is not None else None
    done: dict[int, list] = {}
    if partial is not None:
        done = _open_partial(partial, spec, resume)
    todo = [i for i in range(len(chunks)) if i not in done]
    if todo:
        try:
            _compute(spec, chunks, todo, done, partial, scheduler, workers, progress, count)
        except BaseException as exc:
            # A sweep that finished nothing (failed or interrupted) leaves nothing behind;
            # finished chunks stay for --resume.
            if partial is not None and not any(partial.glob("chunk-*.json")):
                shutil.rmtree(partial, ignore_errors=True)
            elif partial is not None and isinstance(exc, ValueError):
                raise ValueError(f"{exc} (the finished chunks are kept in {partial})"
                                 ) from exc
            raise
    checkpoint()
    rows = [row for i in range(len(chunks)) for row in done[i]]
    expected = {tuple(index) for index, *_ in sweep_points(spec)}
    if {tuple(row["index"]) for row in rows} != expected or len(rows) != len(expected):
        raise ValueError(f"out: the finished chunks in {partial} do not cover the sweep's "
                         "points exactly: remove that directory and run the sweep again")
    dataset = _dataset(spec, rows, command)
    dataset.attrs["parameters"] = json.dumps(_resolved_parameters(spec), sort_keys=True)
    dataset.attrs["seconds"] = time.perf_counter() - started  # not written: see below
    if out is not None:
        # The file holds no timing: a resumed sweep writes the same file as a whole one.
        written = dataset.copy()
        del written.attrs["seconds"]
        payload = written.to_netcdf(engine="scipy")
        write_file(out, lambda handle: handle.write(bytes(payload)), binary=True)
        shutil.rmtree(partial, ignore_errors=True)
    if csv is not None:
        frame = dataset.to_dataframe().reset_index()
        write_file(csv, lambda handle: frame.to_csv(handle, index=False), name="csv")
    return dataset


def _resolved_parameters(spec: SweepSpec) -> dict[str, dict]:
    """Per controller, every number of its first point's run that no axis sweeps (the
    plant's, the settings', the controller's, as ``simulate --json`` lists them): what the
    file holds even if a later version changes a default."""
    swept = {a.name for a in spec.axes} | {r.name for r in spec.random}
    out = {}
    for _, controller, params, seed in sweep_points(spec):
        if len(out) == len(spec.controllers):
            break
        if controller in out:
            continue
        loop, road = _build(spec, controller, params, seed)
        values = {**loop.parameters(), "speed": getattr(road, "speed", None)}
        out[controller] = {k: (v.tolist() if hasattr(v, "tolist") else v)
                           for k, v in values.items() if k not in swept}
        if spec.reference:
            out[controller]["reference"] = spec.reference
    return out


def _open_partial(partial: Path, spec: SweepSpec, resume: bool) -> dict[int, list]:
    """The finished chunks of an interrupted sweep (``resume``), or a fresh directory."""
    marker = partial / "sweep.json"
    if partial.exists() or partial.is_symlink():
        try:
            if partial.is_symlink() or not partial.is_dir():
                raise ValueError
            key = json.loads(marker.read_text())["key"]
        except (OSError, ValueError, KeyError, TypeError):
            raise ValueError(f"out: {partial} exists and is not a sweep's partial directory "
                             "(not ours: move it away)") from None
        if not resume:
            raise ValueError(f"out: {partial} holds an unfinished sweep: add --resume to "
                             "finish it (same arguments), or remove that directory")
        if key != spec.key():
            raise ValueError(f"out: {partial} belongs to a sweep with other arguments: "
                             "resume with the same ones, or remove that directory")
        done = {}
        for path in partial.glob("chunk-*.json"):
            done[int(path.stem.split("-")[1])] = json.loads(path.read_text())
        return done
    if resume:
        raise ValueError(f"out: nothing to resume ({partial} does not exist)")
    partial.mkdir()
    marker.write_text(json.dumps({"key": spec.key(), "spec": asdict(spec)}, default=str))
    return {}


def _save_chunk(partial: Path | None, index: int, rows: list) -> None:
    if partial is None:
        return
    from workbench.core.output_file import write_file
    text = json.dumps(rows)
    write_file(partial / f"chunk-{index:06d}.json", lambda h: h.write(text), name="out")


def _compute(spec, chunks, todo, done, partial, scheduler, workers, progress, count):
    """Run the chunks ``todo`` on dask.distributed; save each as it finishes."""
    from distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm
    own_cluster = None
    if scheduler is None:
        # Threads for the compiled backends (a run releases the GIL in C; one process
        # keeps one set of compiled forms warm: measured, processes were 2× slower on a
        # 200-run sweep, each paying its own start-up), processes for the python backend
        # (pure Python holds the GIL).
        import logging
        own_cluster = LocalCluster(n_workers=workers if spec.backend == "python" else 1,
                                   threads_per_worker=1 if spec.backend == "python"
                                   else workers, processes=spec.backend == "python",
                                   # The scheduler always serves HTTP (health routes):
                                   # loopback, any free port (8787 may be taken).
                                   dashboard_address="127.0.0.1:0",
                                   silence_logs=logging.CRITICAL,
                                   # Worker processes leave Ctrl-C to this process, which
                                   # closes them (else each prints a traceback).
                                   **({"preload": ["workbench.study.sweep_worker"]}
                                      if spec.backend == "python" else {}))
        client = Client(own_cluster)
    else:
        try:
            client = Client(scheduler, timeout=10)
        except OSError as exc:
            raise ValueError(f"scheduler: cannot connect to {scheduler} ({exc})") from None
        try:  # a scheduler without workers would wait forever, silently
            client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
        except TimeoutError:
            client.close()
            raise ValueError(f"scheduler: {scheduler} has no worker (none joined within "
                             f"{WORKER_TIMEOUT:g} s): start one, e.g. `dask worker "
                             f"{scheduler}`") from None
    bar = tqdm(total=count, initial=sum(len(chunks[i]) for i in done), unit="run",
               desc="sweep", disable=not progress)
    try:
        futures = {client.submit(_run_chunk, spec, chunks[i], pure=False): i for i in todo}
        for future in as_completed(futures):
            index = futures[future]
            rows = future.result()
            done[index] = rows
            _save_chunk(partial, index, rows)
            bar.update(len(rows))
    finally:
        bar.close()
        client.close()
        if own_cluster is not None:
            own_cluster.close()
