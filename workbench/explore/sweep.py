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
``resume=True`` with the same arguments runs the rest; the output files are written whole,
only when every point is done, and then what the sweep put in the partial directory is
removed (a file of the user's there stays, and so does the directory).

Nothing of a sweep's size is allocated before it is known to fit: the counts (every axis,
the samples, their product) are checked first, then the names (before the sample table is
drawn), then the memory of the results and of the chunks that run at once
(:mod:`workbench.core.memory`; one ``ValueError`` naming ``duration/dt`` or
``tau/control_period`` for the runs, the counting options for the results). A chunk file
holds the sweep's key, its number, its rows (standard JSON; a missing metric is ``null``)
and a SHA-256 of those; a resume reads each one — a regular file of bounded size, never a
FIFO, never through a symlink — and checks all of that and every row (the exact keys, the
indices of the chunk's points, each value's type and range) before any run: anything else
is ``ValueError("out: <file> is not a chunk of this sweep (…)")``. The rows a worker
returns are checked the same way (a worker of another version of the workbench).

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
import re
import stat
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from workbench.core.params import SimulationSettings
from workbench.sim.metrics import METRIC_KEYS

__all__ = ["MAX_POINTS", "Axis", "RandomAxis", "SweepSpec", "parse_axis", "parse_random",
           "parse_seeds", "run_sweep", "sweep", "sweep_points"]

#: Most points in one sweep: a hundred thousand runs is hours even batched; more is a
#: mistake in a grid, not a study.
MAX_POINTS = 1_000_000
#: Most values along one axis (a typo such as 5:20:4000 is caught here).
MAX_AXIS = 100_000
#: Most local workers (``--workers``): each is a thread or a process of its own.
MAX_WORKERS = 1024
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
    from workbench.core.numerals import parse_real
    return parse_real(text, what)


def _split(kind: str, text: str) -> tuple[str, str]:
    name, sep, spec = text.partition("=")
    name = name.strip().replace("-", "_")
    if not sep or not name.isidentifier():
        raise ValueError(f"{kind} must be NAME=… with NAME a parameter (got {text[:80]!r})")
    return name, spec.strip()


def _entries(text: str, what: str) -> list[str]:
    """``text`` split at commas, refused before the split if it holds more than
    :data:`MAX_AXIS` entries (a million entries would be a million strings first)."""
    if text.count(",") >= MAX_AXIS:
        raise ValueError(f"{what}: at most {MAX_AXIS} values (got {text.count(',') + 1})")
    return text.split(",")


def parse_axis(kind: str, text: str) -> Axis:
    """``--grid NAME=start:stop:num`` (``NAME=log:start:stop:num`` for log spacing) or
    ``--values NAME=x,y,…`` as an :class:`Axis` (``ValueError`` on anything else)."""
    from workbench.core.numerals import parse_integer
    name, spec = _split(kind, text)
    what = f"{kind} {name}"
    if kind == "values":
        values = tuple(_number(v, what) for v in _entries(spec, what) if v.strip())
        if not values:
            raise ValueError(f"{what}: no values (expected NAME=x,y,…)")
    else:
        log = spec.startswith("log:")
        parts = spec[4:].split(":", 3) if log else spec.split(":", 3)
        if len(parts) != 3:
            raise ValueError(f"{what}: expected start:stop:num or log:start:stop:num "
                             f"(got {spec[:80]!r})")
        start, stop = _number(parts[0], what), _number(parts[1], what)
        try:
            num = parse_integer(parts[2], f"{what} num")
        except ValueError:
            raise ValueError(f"{what}: num must be an integer in [1, {MAX_AXIS}] "
                             f"(got {parts[2][:80]!r})") from None
        if not 1 <= num <= MAX_AXIS:  # before the grid is built
            raise ValueError(f"{what}: num must be an integer in [1, {MAX_AXIS}] (got {num})")
        if log and not (start > 0 and stop > 0):
            raise ValueError(f"{what}: log spacing needs start > 0 and stop > 0")
        grid = np.geomspace(start, stop, num) if log else np.linspace(start, stop, num)
        values = tuple(float(v) for v in grid)
    if len(values) > MAX_AXIS:
        raise ValueError(f"{what}: at most {MAX_AXIS} values (got {len(values)})")
    return Axis(name, values)  # distinct: checked with the counts (_check_counts)


def parse_random(text: str) -> RandomAxis:
    """``--random NAME=lo:hi`` as a :class:`RandomAxis`."""
    name, spec = _split("random", text)
    parts = spec.split(":", 2)
    what = f"random {name}"
    if len(parts) != 2:
        raise ValueError(f"{what}: expected lo:hi (got {spec[:80]!r})")
    low, high = _number(parts[0], what), _number(parts[1], what)
    if not low < high:
        raise ValueError(f"{what}: lo must be < hi (got {low:g}, {high:g})")
    return RandomAxis(name, low, high)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds a:b`` (a ≤ seed < b) or ``a,b,c`` as road seeds."""
    from workbench.core.numerals import parse_integer
    try:
        if ":" in text:
            parts = text.split(":", 2)
            if len(parts) != 2:
                raise ValueError
            a, b = (parse_integer(v, "seeds") for v in parts)
            if b - a > MAX_AXIS:  # before building it: 1:1000000000 would fill the memory
                raise ValueError(f"seeds: at most {MAX_AXIS} (got {b - a})")
            seeds = tuple(range(a, b))
        else:
            seeds = tuple(parse_integer(v, "seeds") for v in _entries(text, "seeds"))
    except ValueError as exc:
        if str(exc).startswith("seeds:"):
            raise
        raise ValueError(f"seeds must be a:b or a,b,… of integers >= 0 (got {text[:80]!r})"
                         ) from None
    if not seeds:
        raise ValueError(f"seeds must be distinct integers >= 0, at least one (got "
                         f"{text[:80]!r})")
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
        from workbench.core.provenance import version
        files = {}
        for name in self.controllers:
            path = name.rpartition(":")[0] if ".py:" in name else ""
            if path and Path(path).is_file():
                files[name] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        text = json.dumps({"spec": asdict(self), "plug-ins": files, "version": version()},
                          sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def sizes(self) -> dict[str, int]:
        """Dimension names and lengths, in order, without building a coordinate (a count
        is checked before anything of its size is allocated)."""
        sizes = {"controller": len(self.controllers)}
        for axis in self.axes:
            sizes[axis.name] = len(axis.values)
        if self.random:
            sizes["sample"] = self.samples
        if self.seeds:
            sizes["seed"] = len(self.seeds)
        return sizes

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


def sweep_points(spec: SweepSpec, table: dict | None = None):
    """Every point of the sweep in C order of :meth:`SweepSpec.dims`:
    ``(index tuple, controller, {parameter: value}, seed or None)``.

    ``table`` is the spec's :meth:`SweepSpec.sample_table` when the caller has it already
    (it is drawn once per sweep, not once per pass over the points).
    """
    table = spec.sample_table() if table is None else table
    sizes = spec.sizes()
    names = list(sizes)
    for index in itertools.product(*(range(n) for n in sizes.values())):
        yield _point(spec, table, names, index)


def _point(spec: SweepSpec, table: dict, names: list, index: tuple):
    """The point at ``index`` (one entry per dimension of ``names``)."""
    where = dict(zip(names, index, strict=True))
    params = {a.name: a.values[where[a.name]] for a in spec.axes}
    if spec.random:
        params.update({k: float(v[where["sample"]]) for k, v in table.items()})
    seed = spec.seeds[where["seed"]] if spec.seeds else None
    return index, spec.controllers[where["controller"]], params, seed


def _indices_between(spec: SweepSpec, start: int, stop: int) -> list[tuple[int, ...]]:
    """The index tuples of the points ``start <= k < stop`` in C order (as
    :func:`sweep_points` numbers them), without enumerating the points before them."""
    columns = np.unravel_index(np.arange(start, stop), tuple(spec.sizes().values()))
    return list(zip(*(c.tolist() for c in columns), strict=True))


def _points_between(spec: SweepSpec, table: dict, start: int, stop: int) -> list:
    """The points ``start <= k < stop`` of :func:`sweep_points`."""
    names = list(spec.sizes())
    return [_point(spec, table, names, index) for index in _indices_between(spec, start, stop)]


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


def _not_a_parameter(name: str, controller: str, plant) -> ValueError:
    return ValueError(f"{name} is not a parameter of controller {controller!r}, plant "
                      f"{plant.name!r}, the settings or the road")


def _parts(spec: SweepSpec, controller: str, params: dict):
    """(plant, controller, {"plant"|"controller"|"settings"|"road": {name: value}}) of one
    point: every parameter routed to the part that declares it."""
    from workbench.controllers.registry import get_controller
    from workbench.models.registry import get_plant
    from workbench.roads.catalog import default_duration
    plant, law = get_plant(spec.plant), get_controller(controller)
    parts: dict[str, dict] = {"plant": {}, "controller": {}, "settings": {}, "road": {}}
    for name, value in {**spec.fixed, **params}.items():
        where = _route((plant.parameters, law.parameters), name)
        if where is None:
            raise _not_a_parameter(name, controller, plant)
        parts[where][name] = value
    settings = parts["settings"]
    settings.setdefault("duration", default_duration(spec.road))
    settings.setdefault("control_period", settings.get("dt", 1e-4))
    return plant, law, parts


def _build(spec: SweepSpec, controller: str, params: dict, seed, roads: dict | None = None):
    """(loop, road) of one point; ``ValueError`` naming the parameter if it is invalid.

    ``roads`` (speed, seed, duration → road) shares one road among the points that
    drive the same one: an ISO realisation holds up to 160 MB of harmonics.
    """
    from workbench.closed_loop import ClosedLoop
    from workbench.roads.profiles import make_road
    plant, law, parts = _parts(spec, controller, params)
    if seed is not None and spec.road == "bump":
        raise ValueError("seeds apply to iso-* roads only (the bump has no seed)")
    loop = ClosedLoop(plant, law, plant.parameters(**parts["plant"]),
                      law.parameters(**parts["controller"]),
                      SimulationSettings(**parts["settings"]))
    key = (parts["road"].get("speed"), seed, loop.settings.duration)
    road = None if roads is None else roads.get(key)
    if road is None:
        road = make_road(spec.road, key[0], seed, duration=loop.settings.duration)
        if roads is not None:
            roads[key] = road
    return loop, road


#: What a run contributes to the Dataset, in the order of its variables: the metrics, the
#: two constraints, ``diverged`` and ``diverged_at``.
ROW_KEYS = (*METRICS, "tire_load_ok", "suspension_travel_ok", "diverged", "diverged_at")
#: The keys of :data:`ROW_KEYS` that are true or false (boolean variables).
_FLAGS = frozenset(("tire_load_ok", "suspension_travel_ok", "diverged"))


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
    roads: dict = {}
    built = [(index, *_build(spec, controller, params, seed, roads))
             for index, controller, params, seed in points]
    reference = _reference(spec)
    if spec.backend != "c":
        from workbench.sim.simulation import simulate
        return [{"index": list(index), **_row(simulate(loop, road, backend=spec.backend,
                                                        reference=reference))}
                for index, loop, road in built]
    from workbench.codegen.compiler import library_identity
    from workbench.sim.batch import simulate_batch
    groups: dict = {}
    for index, loop, road in built:
        s = loop.settings
        # One batch per compiled library (its structure and dt), horizon, period and road.
        key = (library_identity(loop), s.steps, s.steps_per_control, s.control_period, road)
        groups.setdefault(key, []).append((index, loop))
    rows = {}
    for key, members in groups.items():
        runs = simulate_batch([loop for _, loop in members], key[-1], reference)
        for (index, _), run in zip(members, runs, strict=True):
            rows[tuple(index)] = {"index": list(index), **_row(run)}
    return [rows[tuple(index)] for index, _, _ in built]


# -- validation and the memory estimate ------------------------------------------------------

#: Dimension names the engine gives itself: no axis may take them.
_OWN_DIMENSIONS = ("controller", "sample", "seed")


@dataclass
class _Extent:
    """The largest run of a sweep, over all its points (for the memory estimate), and the
    roads a chunk may hold at once."""

    size: int
    steps: int = 0
    periods: int = 0
    delay: int = 0
    window: int = 0
    bytes_per_step: int = 0
    road_bytes: float = 0.0
    roads: set = field(default_factory=set)

    def add(self, spec: SweepSpec, settings: SimulationSettings, speed, seed) -> None:
        from workbench.core.params import delay_steps
        from workbench.sim.metrics import mtvv_window_samples
        steps = settings.steps
        self.steps = max(self.steps, steps)
        self.periods = max(self.periods, -(-steps // settings.steps_per_control))
        self.delay = max(self.delay, delay_steps(settings))
        self.window = max(self.window, min(mtvv_window_samples(settings.dt), steps))
        if spec.road != "bump":
            self.road_bytes = max(self.road_bytes, _road_bytes(speed, settings.duration))
            if len(self.roads) < self.size:  # a chunk holds at most this many roads
                self.roads.add((speed, seed, settings.duration))


def _road_bytes(speed, duration: float) -> float:
    """Bytes of the ISO road realisation a run of ``duration`` at ``speed`` drives on."""
    from workbench.core.memory import BYTES_PER_HARMONIC
    from workbench.roads.profiles import DEFAULT_ISO_SPEED, IsoRoad, iso_period
    speed = DEFAULT_ISO_SPEED if speed is None else speed
    return BYTES_PER_HARMONIC * (IsoRoad.n_max - IsoRoad.n_min) * speed * iso_period(duration)


def _count_options(spec: SweepSpec) -> str:
    """The options whose product is the point count, as the user gave them."""
    options = [name for name, given in (("controller", len(spec.controllers) > 1),
                                        ("grid/values", bool(spec.axes)),
                                        ("samples", bool(spec.random)),
                                        ("seeds", len(spec.seeds) > 1)) if given]
    return "/".join(options) or "controller"


def _check_counts(spec: SweepSpec) -> int:
    """The point count, checked (each dimension and their product) before anything of
    that size exists; ``ValueError`` naming the option otherwise."""
    if not spec.controllers:
        raise ValueError("controller: give at least one controller (a name or PATH.py:NAME)")
    for axis in spec.axes:
        if not 1 <= len(axis.values) <= MAX_AXIS:
            raise ValueError(f"grid/values {axis.name}: between 1 and {MAX_AXIS} values "
                             f"(got {len(axis.values)})")
        # One check for the command line and the library: the values label the axis.
        if len(set(axis.values)) < len(axis.values):
            raise ValueError(f"grid/values {axis.name}: values must be distinct (they label "
                             "the axis)")
    if len(spec.seeds) > MAX_AXIS:
        raise ValueError(f"seeds: at most {MAX_AXIS} (got {len(spec.seeds)})")
    if spec.seeds and (min(spec.seeds) < 0 or len(set(spec.seeds)) < len(spec.seeds)):
        raise ValueError(f"seeds must be distinct integers >= 0 (got "
                         f"{list(spec.seeds)[:8]}{'…' if len(spec.seeds) > 8 else ''})")
    if spec.random:
        if isinstance(spec.samples, bool) or not isinstance(spec.samples, int) \
                or not 1 <= spec.samples <= MAX_POINTS:
            raise ValueError(f"samples must be an integer in [1, {MAX_POINTS}] with --random "
                             f"(got {spec.samples!r})")
    elif spec.samples:
        raise ValueError("samples: only with --random")
    sizes = spec.sizes()
    count = math.prod(sizes.values())
    if count > MAX_POINTS:
        shown = " × ".join(f"{k} {n}" for k, n in sizes.items())
        raise ValueError(f"{_count_options(spec)}: a sweep of {count} points ({shown}) is "
                         f"more than {MAX_POINTS}: split it")
    return count


def _check_names(spec: SweepSpec) -> None:
    """Every swept or fixed name a parameter of every controller's run, each swept once,
    none of the engine's own dimensions: checked before the sample table is drawn (its
    size grows with the number of ``--random`` names)."""
    from workbench.controllers.registry import get_controller
    from workbench.models.registry import get_plant
    names = [a.name for a in spec.axes] + [r.name for r in spec.random]
    if len(set(names)) < len(names):
        raise ValueError("each parameter may be swept by one axis only")
    both = sorted(set(names) & set(spec.fixed))
    if both:
        raise ValueError(f"{', '.join(both)}: given both as a fixed value and as an axis")
    if len(set(spec.controllers)) < len(spec.controllers):
        raise ValueError("controller: each controller once (the names label a dimension)")
    taken = sorted(set(names) & set(_OWN_DIMENSIONS))
    if taken:
        raise ValueError(f"{taken[0]}: the name of one of the sweep's own dimensions "
                         f"({', '.join(_OWN_DIMENSIONS)}) cannot be an axis")
    plant = get_plant(spec.plant)
    for controller in spec.controllers:
        law = get_controller(controller)
        for name in [*names, *spec.fixed]:
            if _route((plant.parameters, law.parameters), name) is None:
                raise _not_a_parameter(name, controller, plant)


def _driver_bytes(spec: SweepSpec, count: int) -> float:
    """Peak bytes this process needs for a sweep of ``count`` points besides its runs:
    the sample table, the results and the Dataset, the NetCDF payload and the CSV table."""
    from workbench.core.memory import (
        BYTES_PER_SAMPLE_VALUE,
        BYTES_PER_SWEEP_POINT,
        SWEEP_FIXED_BYTES,
    )
    return SWEEP_FIXED_BYTES + count * (BYTES_PER_SWEEP_POINT
                                        + BYTES_PER_SAMPLE_VALUE * len(spec.random))


def _chunk_size(count: int, backend: str = "python") -> int:
    """Points per chunk, from the count and the backend alone (a resumed sweep finds the
    same chunks whatever its number of workers or its cluster): about 64 chunks of at most
    256 points, or with the ``c`` backend about 16 of at most 1024 (its points run as
    lanes of one batch, fast: what a chunk costs around its runs — a task, a partial file,
    its checks — would otherwise be a third of the sweep)."""
    if backend == "c":
        return max(1, min(1024, math.ceil(count / 16)))
    return max(1, min(256, math.ceil(count / 64)))


def _chunk_bytes(spec: SweepSpec, extent: _Extent, size: int) -> tuple[float, str]:
    """Peak bytes of one chunk of ``size`` points whose runs are at most ``extent``, and
    the parameters that size it."""
    from workbench.core.memory import BYTES_PER_DELAY_PERIOD
    roads = len(extent.roads) * extent.road_bytes  # all of the chunk's, built first
    if spec.backend == "c":
        from workbench.sim.batch import batch_bytes
        runs, parameters = batch_bytes(extent.steps, extent.periods, extent.window,
                                       extent.delay, size)
        return runs + roads, parameters
    # One run at a time, each as simulate estimates it, plus its delay line.
    steps_part = extent.bytes_per_step * extent.steps
    delay_part = BYTES_PER_DELAY_PERIOD * extent.delay
    return (steps_part + delay_part + roads,
            "tau/control_period" if delay_part > steps_part else "duration/dt")


def _require_memory(spec: SweepSpec, count: int, extent: _Extent, concurrent: int) -> None:
    """Refuse (``ValueError`` naming the parameters) a sweep whose ``concurrent`` chunks
    at once, with this process's own share, exceed the memory budget."""
    from workbench.core.memory import require_fits
    chunk, parameters = _chunk_bytes(spec, extent, _chunk_size(count, spec.backend))
    at_once = f", {concurrent} chunks at once (--workers)," if concurrent > 1 else ""
    require_fits(_driver_bytes(spec, count) + concurrent * chunk, parameters,
                 f"a sweep of {count} runs of up to {extent.steps} RK4 steps (delays of up "
                 f"to {extent.delay} control periods){at_once}")


def validate(spec: SweepSpec, workers: int | None = None) -> int:
    """Build every point's parameters (and each controller's law once) before any run;
    the first invalid point is one ``ValueError`` naming it. Returns the point count.

    Counts are checked before anything of their size is allocated, and the memory of the
    results and of one chunk at a time is estimated against the budget
    (:mod:`workbench.core.memory`); with ``workers`` (a local cluster of that many), of
    the chunks that run at once, as :func:`run_sweep` checks them.
    """
    count, _, extent = _validate(spec)
    if workers is not None:
        _require_memory(spec, count, extent, _local_workers(workers, count, spec.backend))
    return count


def _local_workers(workers: int | None, count: int, backend: str = "python") -> int:
    """The local cluster's workers: ``workers`` (default: the cores), no more than the
    chunks (a spare one is a process or a thread for nothing)."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or not 1 <= workers <= MAX_WORKERS):
        raise ValueError(f"workers must be an integer in [1, {MAX_WORKERS}] (got {workers!r})")
    return min(workers or os.cpu_count() or 1,
               math.ceil(count / _chunk_size(count, backend)))


def _validate(spec: SweepSpec) -> tuple[int, dict, _Extent]:
    """:func:`validate`'s work: ``(count, sample table, extent of the largest run)``."""
    from workbench.core.memory import require_fits
    from workbench.core.params import Interval
    from workbench.sim.simulation import bytes_per_step
    count = _check_counts(spec)
    _check_names(spec)
    _reference(spec)  # parsed before any run (checked on each grid below)
    require_fits(_driver_bytes(spec, count), _count_options(spec),
                 f"the results of a sweep of {count} runs")
    table = spec.sample_table()
    extent = _Extent(_chunk_size(count, spec.backend))
    firsts = []  # each controller's first point: its law is built, its reference checked
    for point in sweep_points(spec, table):
        index, controller, params, seed = point
        try:
            plant, law, parts = _parts(spec, controller, params)
            if all(i == 0 for i in index[1:]):
                firsts.append(point)
            # The point's parameter dataclasses, validated without building its law.
            plant.parameters(**parts["plant"])
            law.parameters(**parts["controller"])
            settings = SimulationSettings(**parts["settings"])
            if "speed" in parts["road"]:
                Interval(0.01, 1000.0, "m/s").check("speed", parts["road"]["speed"])
            if seed is not None and spec.road == "bump":
                raise ValueError("seeds apply to iso-* roads only (the bump has no seed)")
        except ValueError as exc:
            raise _at_point(exc, controller, params, seed) from None
        extent.add(spec, settings, parts["road"].get("speed"), seed)
    _require_memory(spec, count, extent, 1)  # before a road or a reference is sampled
    for _, controller, params, seed in firsts:
        try:
            loop, _ = _build(spec, controller, params, seed)
            extent.bytes_per_step = max(extent.bytes_per_step, bytes_per_step(loop))
            if spec.reference:  # finite and within bounds on this grid (else ValueError)
                _reference(spec).at_control_instants(loop.settings)
        except ValueError as exc:
            raise _at_point(exc, controller, params, seed) from None
    if spec.backend != "c":  # each run's own estimate needs its loop's rows
        _require_memory(spec, count, extent, 1)
    return count, table, extent


def _at_point(exc: ValueError, controller: str, params: dict, seed) -> ValueError:
    where = ", ".join(f"{k}={v:g}" for k, v in params.items())
    return ValueError(f"sweep point ({controller}{', ' if where else ''}{where}"
                      f"{f', seed={seed}' if seed is not None else ''}): {exc}")


# -- the results -------------------------------------------------------------------------------

class _Results:
    """The Dataset's variables, filled chunk by chunk (points in C order): the only copy
    of the results this process keeps, whatever the number of chunks."""

    def __init__(self, count: int) -> None:
        self.values = {k: np.full(count, np.nan) for k in ROW_KEYS}

    def fill(self, start: int, rows: list[dict]) -> None:
        for k in ROW_KEYS:
            self.values[k][start:start + len(rows)] = [
                math.nan if row[k] is None else row[k] for row in rows]


def _dataset(spec: SweepSpec, results: _Results, command: str, table: dict):
    import xarray as xr

    from workbench.core.provenance import version
    dims = spec.dims()
    shape = tuple(len(v) for v in dims.values())
    variables = {}
    for k in ROW_KEYS:
        data = results.values[k].reshape(shape)
        variables[k] = (list(dims), data.astype(bool) if k in _FLAGS else data)
    coords = {k: v for k, v in dims.items()}
    for name, values in table.items():
        coords[name] = ("sample", values)
    import dask
    import scipy
    attrs = {"plant": spec.plant, "road": spec.road, "backend": spec.backend,
             "fixed_parameters": json.dumps(spec.fixed, sort_keys=True),
             "command": command,
             "versions": json.dumps({"workbench": version(),
                                     "numpy": np.__version__, "xarray": xr.__version__,
                                     "dask": dask.__version__, "scipy": scipy.__version__}),
             "sampler": spec.sampler if spec.random else "", "sample_seed": spec.sample_seed}
    return xr.Dataset(variables, coords=coords, attrs=attrs)


# -- the partial directory ---------------------------------------------------------------------

#: The partial directory's marker: the sweep's key and spec.
MARKER = "sweep.json"
_CHUNK_NAME = re.compile(r"chunk-([0-9]{6})\.json")
#: The temporary files of :func:`workbench.core.output_file.write_file` for the marker and
#: the chunks (left only by a killed process): ours to remove.
_OUR_TEMPORARY = re.compile(r"\.(?:chunk-[0-9]{6}\.json|sweep\.json)\..+\.tmp")
#: Most bytes of a marker read back (another sweep's may be larger than this one's).
_MARKER_BYTES = 16 * 2**20


class _NotOurs(Exception):
    """A file of the partial directory that this sweep did not write (the reason)."""


def _kind(mode: int) -> str:
    for test, kind in ((stat.S_ISREG, "regular file"), (stat.S_ISLNK, "symbolic link"),
                       (stat.S_ISDIR, "directory"),
                       (stat.S_ISFIFO, "FIFO"), (stat.S_ISCHR, "character device"),
                       (stat.S_ISBLK, "block device"), (stat.S_ISSOCK, "socket")):
        if test(mode):
            return kind
    return "special file"


def _read_bounded(path: Path, limit: int) -> bytes:
    """The bytes of ``path`` if it is a regular file (not a symlink) of at most ``limit``
    bytes, read without ever blocking (a FIFO is refused by ``lstat`` and opened, if it
    appears in between, with ``O_NONBLOCK``); :class:`_NotOurs` with the reason otherwise."""
    try:
        info = os.lstat(path)
    except OSError as exc:
        raise _NotOurs(f"cannot read it: {exc.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise _NotOurs(f"a {_kind(info.st_mode)}, not a regular file")
    if info.st_size > limit:
        raise _NotOurs(f"{info.st_size} bytes, more than such a file holds ({limit})")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        raise _NotOurs(f"cannot read it: {exc.strerror}") from None
    try:
        now = os.fstat(fd)
        if not stat.S_ISREG(now.st_mode) or (now.st_dev, now.st_ino) != (info.st_dev,
                                                                          info.st_ino):
            raise _NotOurs("it was replaced while being read")
        data = bytearray()
        while len(data) <= limit:
            block = os.read(fd, min(2**20, limit + 1 - len(data)))
            if not block:
                break
            data += block
    except OSError as exc:
        raise _NotOurs(f"cannot read it: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise _NotOurs(f"more than {limit} bytes, more than such a file holds")
    return bytes(data)


def _constant(name: str) -> float:
    """JSON's extensions: ``Infinity`` (an overflowed metric) only; ``NaN`` is written
    ``null``, and nothing is ``-Infinity``."""
    if name != "Infinity":
        raise ValueError(f"{name} is not a value a sweep writes")
    return math.inf


def _json_document(data: bytes):
    """The JSON of a file we wrote (UTF-8; of the non-standard constants only
    ``Infinity``), or :class:`_NotOurs`."""
    try:
        return json.loads(data.decode("utf-8"), parse_constant=_constant)
    except UnicodeDecodeError:
        raise _NotOurs("not UTF-8 text") from None
    except (ValueError, RecursionError) as exc:
        raise _NotOurs(f"not standard JSON: {str(exc)[:80]}") from None


def _digest(body: dict) -> str:
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _encoded_rows(rows: list[dict]) -> list[dict]:
    """Rows as a chunk file holds them: a missing metric (NaN) is ``null``."""
    return [{k: (list(v) if k == "index" else
                 None if isinstance(v, float) and math.isnan(v) else v)
             for k, v in row.items()} for row in rows]


def _chunk_text(key: str, index: int, rows: list[dict]) -> str:
    """A finished chunk as its file holds it: the sweep's key, the chunk's number, the
    rows and the SHA-256 of those three (a chunk changed since it was written is refused,
    whatever the change)."""
    body = {"sweep": key, "chunk": index, "rows": _encoded_rows(rows)}
    return json.dumps({**body, "sha256": _digest(body)})


def _check_rows(rows, indices: list[tuple[int, ...]]) -> None:
    """``rows`` exactly the rows of the points ``indices``, in order, each holding every
    key of a run with a value of its type (:class:`_NotOurs` with the first fault)."""
    if not isinstance(rows, list) or len(rows) != len(indices):
        raise _NotOurs(f"not a list of {len(indices)} rows")
    expected_keys = {"index", *ROW_KEYS}
    for row, index in zip(rows, indices, strict=True):
        if not isinstance(row, dict) or row.keys() != expected_keys:
            missing = sorted(expected_keys - set(row)) if isinstance(row, dict) else []
            raise _NotOurs("a row without " + ", ".join(missing) if missing
                           else "a row that is not one run's keys")
        got = row["index"]
        if not (isinstance(got, list) and all(type(i) is int for i in got)
                and tuple(got) == index):
            raise _NotOurs(f"a row for {repr(got)[:60]} where point {list(index)} belongs")
        for k in ROW_KEYS:
            value = row[k]
            if k in _FLAGS:
                if type(value) is not bool:
                    raise _NotOurs(f"{k} of point {list(index)} is not true or false")
            elif value is not None and not (type(value) is float and value >= 0 and (
                    k != "diverged_at" or math.isfinite(value))):
                raise _NotOurs(f"{k} of point {list(index)} is not a number >= 0 or null")
        diverged = row["diverged"]
        if diverged != (row["diverged_at"] is not None) or (diverged and (
                any(row[k] is not None for k in METRICS)
                or row["tire_load_ok"] or row["suspension_travel_ok"])):
            raise _NotOurs(f"point {list(index)}'s divergence does not match its metrics")


class _Partial:
    """``OUT.partial/``: the marker :data:`MARKER` and the finished chunks, one file each.

    Everything in it that this sweep reads is checked first (a regular file, read without
    blocking and with a size cap; the exact content a chunk of this sweep has), and it
    removes only what it wrote.
    """

    def __init__(self, path: Path, key: str, count: int, size: int) -> None:
        self.path, self.key, self.count, self.size = path, key, count, size
        self.chunks = math.ceil(count / size)
        #: Chunks whose rows are in the results (read back, or computed and saved).
        self.finished: set[int] = set()
        #: Chunks whose file this sweep may have written (a save begun): removed with it.
        self.claimed: set[int] = set()

    def bounds(self, index: int) -> tuple[int, int]:
        """The flat point numbers ``[start, stop)`` of chunk ``index``."""
        return index * self.size, min(self.count, (index + 1) * self.size)

    def chunk_path(self, index: int) -> Path:
        return self.path / f"chunk-{index:06d}.json"

    def read_chunk(self, spec: SweepSpec, index: int, name: str) -> list[dict]:
        """The rows of the chunk file ``name`` (chunk ``index``), or ``ValueError``."""
        path = self.path / name
        try:
            if index >= self.chunks:
                raise _NotOurs(f"this sweep has chunks 000000 to {self.chunks - 1:06d}")
            start, stop = self.bounds(index)
            limit = 1024 + (stop - start) * (2048 + 24 * len(spec.sizes()))
            document = _json_document(_read_bounded(path, limit))
            if not isinstance(document, dict) or document.keys() != {"sweep", "chunk",
                                                                       "rows", "sha256"}:
                raise _NotOurs("not a chunk document")
            if document["sweep"] != self.key:
                raise _NotOurs("a chunk of another sweep")
            if type(document["chunk"]) is not int or document["chunk"] != index:
                raise _NotOurs(f"it holds chunk {repr(document['chunk'])[:40]}")
            body = {k: document[k] for k in ("sweep", "chunk", "rows")}
            if document["sha256"] != _digest(body):
                raise _NotOurs("its content does not match its checksum: changed since "
                               "it was written")
            _check_rows(document["rows"], _indices_between(spec, start, stop))
        except _NotOurs as exc:
            raise ValueError(f"out: {path} is not a chunk of this sweep ({exc}); remove it "
                             f"to run its points again, or remove {self.path}") from None
        return document["rows"]

    def holds_chunks(self) -> bool:
        """Whether a chunk file of this sweep is in the directory (read back, or saved,
        even if an interrupt came right after its rename)."""
        return any(os.path.lexists(self.chunk_path(i)) for i in self.finished | self.claimed)

    def save(self, index: int, rows: list[dict]) -> None:
        from workbench.core.output_file import write_file
        text = _chunk_text(self.key, index, rows)
        self.claimed.add(index)
        write_file(self.chunk_path(index), lambda handle: handle.write(text), name="out")

    def remove(self) -> None:
        """Remove what this sweep wrote (the chunks, the marker, temporary files of a
        killed run) and the directory if that leaves it empty; with SIGINT and SIGTERM held
        back, so that an interrupt cannot leave a directory without its marker."""
        from workbench.core.interruption import deferred_signals
        with deferred_signals():
            names = [self.chunk_path(i).name for i in sorted(self.finished | self.claimed)]
            try:
                names += [e.name for e in os.scandir(self.path)
                          if _OUR_TEMPORARY.fullmatch(e.name)
                          and e.is_file(follow_symlinks=False)]
            except OSError:
                pass
            for name in [*names, MARKER]:
                try:
                    os.unlink(self.path / name)
                except FileNotFoundError:
                    pass
            try:
                self.path.rmdir()
            except OSError:  # something of the user's is in it: it stays, and so do they
                pass


def _partial_dir(out: Path) -> Path:
    return out.with_name(out.name + ".partial")


def _marker_text(spec: SweepSpec, key: str) -> str:
    return json.dumps({"key": key, "spec": asdict(spec)}, default=str)


def _open_partial(path: Path, spec: SweepSpec, key: str, count: int, resume: bool,
                  results: _Results) -> _Partial:
    """The partial directory: created (a new sweep), or (``resume``) checked whole — the
    marker and every chunk file — with the finished chunks' rows put into ``results``
    before any run."""
    partial = _Partial(path, key, count, _chunk_size(count, spec.backend))
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        info = None
    except OSError as exc:
        raise ValueError(f"out: cannot use {path} ({exc.strerror})") from None
    if info is None:
        if resume:
            raise ValueError(f"out: nothing to resume ({path} does not exist)")
        _create_partial(partial, _marker_text(spec, key))
        return partial

    def foreign(reason: str) -> ValueError:
        return ValueError(f"out: {path} exists and is not a sweep's partial directory "
                          f"({reason}; not ours: move it away)")
    if not stat.S_ISDIR(info.st_mode):
        raise foreign(f"a {_kind(info.st_mode)}")
    ours = _marker_text(spec, key)
    try:
        marker = _json_document(_read_bounded(path / MARKER,
                                              max(_MARKER_BYTES, 2 * len(ours.encode()))))
        if not (isinstance(marker, dict) and isinstance(marker.get("key"), str)):
            raise _NotOurs("not a sweep's marker")
    except _NotOurs as exc:
        raise foreign(f"{MARKER}: {exc}") from None
    if not resume:
        raise ValueError(f"out: {path} holds an unfinished sweep: add --resume to "
                         "finish it (same arguments), or remove that directory")
    if marker["key"] != key:
        raise ValueError(f"out: {path} belongs to a sweep with other arguments: "
                         "resume with the same ones, or remove that directory")
    try:
        with os.scandir(path) as entries:  # streamed: the directory may hold anything
            for entry in entries:
                _read_entry(partial, spec, entry.name, results)
    except OSError as exc:
        raise ValueError(f"out: cannot read {path} ({exc.strerror})") from None
    return partial


def _read_entry(partial: _Partial, spec: SweepSpec, name: str, results: _Results) -> None:
    """A name in the partial directory: a chunk of this sweep (checked, its rows put into
    ``results``), another name (not read, and left where it is), or ``ValueError``."""
    path = partial.path
    if name.startswith("chunk-") and name.endswith(".json"):
        match = _CHUNK_NAME.fullmatch(name)
        if match is None:
            raise ValueError(f"out: {path / name} is not a chunk of this sweep (its name is "
                             f"not chunk-NNNNNN.json); remove it, or remove {path}")
        index = int(match.group(1))
        rows = partial.read_chunk(spec, index, name)
        results.fill(partial.bounds(index)[0], rows)
        partial.finished.add(index)


def _create_partial(partial: _Partial, marker: str) -> None:
    """A new partial directory with its marker, or nothing (an interrupt or a failure
    in between removes it again)."""
    from workbench.core.interruption import deferred_signals
    from workbench.core.output_file import write_file
    created = False
    try:
        with deferred_signals():
            partial.path.mkdir()
            created = True
        write_file(partial.path / MARKER, lambda handle: handle.write(marker), name="out")
    except BaseException as exc:
        if created:
            partial.remove()
        if isinstance(exc, OSError):
            raise ValueError(f"out: cannot create {partial.path} ({exc.strerror})") from None
        raise


def _save_chunk(partial: _Partial | None, index: int, rows: list) -> None:
    if partial is not None:
        partial.save(index, rows)


# -- running -----------------------------------------------------------------------------------

def run_sweep(spec: SweepSpec, out: Path | None = None, *, csv: Path | None = None,
              resume: bool = False, scheduler: str | None = None, workers: int | None = None,
              progress: bool = False, command: str = "", announce=None):
    """Run a sweep and return its ``xarray.Dataset`` (written to ``out`` if given).

    Parameters
    ----------
    spec : SweepSpec
    out : pathlib.Path, optional
        NetCDF file (written whole at the end; finished chunks wait in ``out.partial/``).
    csv : pathlib.Path, optional
        Also the long table (one row per point).
    resume : bool
        Finish a sweep interrupted with the same ``spec`` (its ``out.partial/``): every
        file there is checked before any run.
    scheduler : str, optional
        Address of an existing dask.distributed scheduler (default: a local cluster).
    workers : int, optional
        Local workers (default: the number of cores); the memory budget must hold that
        many chunks at once.
    progress : bool
        A progress bar with ETA on stderr.
    announce : callable, optional
        ``announce(count)`` once every check has passed, before any run (the command
        line reports the sweep there: validating it once, not twice).
    """
    from workbench.core.extras import require
    from workbench.core.interruption import checkpoint
    require("sweep", "a sweep")  # before any work
    started = time.perf_counter()
    out = None if out is None else Path(out)
    csv = None if csv is None else Path(csv)
    _local_workers(workers, 1)  # a bad value before the work
    count, table, extent = _validate(spec)
    partial_path = _check_outputs(out, csv)
    size = _chunk_size(count, spec.backend)
    chunks = math.ceil(count / size)
    workers = _local_workers(workers, count, spec.backend)
    if scheduler is None:  # the local cluster runs this many chunks at once, here
        _require_memory(spec, count, extent, workers)
    key = spec.key()
    results = _Results(count)
    partial = None
    if partial_path is not None:
        partial = _open_partial(partial_path, spec, key, count, resume, results)
        finished = partial.finished
    else:
        finished = set()
    todo = [i for i in range(chunks) if i not in finished]
    if announce is not None:
        announce(count)
    if todo:
        try:
            _compute(spec, table, size, count, todo, finished, results, partial, scheduler,
                     workers, progress)
        except BaseException as exc:
            # A sweep that finished nothing (failed or interrupted) leaves nothing behind;
            # finished chunks stay for --resume.
            if partial is not None and not partial.holds_chunks():
                partial.remove()
            elif partial is not None and isinstance(exc, ValueError):
                raise ValueError(f"{exc} (the finished chunks are kept in {partial.path})"
                                 ) from exc
            raise
    checkpoint()
    dataset = _dataset(spec, results, command, table)
    dataset.attrs["parameters"] = json.dumps(_resolved_parameters(spec, table),
                                             sort_keys=True)
    dataset.attrs["seconds"] = time.perf_counter() - started  # not written: see below
    _write_outputs(dataset, out, csv)
    if partial is not None:  # only once every output is in place: else --resume writes them
        partial.remove()
    return dataset


def _grid_values(name: str, values) -> tuple[float, ...]:
    """The values of one axis of :func:`sweep`'s grid: real numbers, at least one (distinct,
    as for ``--values``: :func:`_check_counts` checks both)."""
    import numbers
    from collections.abc import Iterable
    if isinstance(values, str | bytes) or not isinstance(values, Iterable):
        raise ValueError(f"grid[{name}] must be a sequence of numbers (got {values!r})")
    values = tuple(values)
    if not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values):
        raise ValueError(f"grid[{name}] must be a sequence of numbers (got {values!r})")
    if not values:
        raise ValueError(f"grid[{name}]: at least one value")
    return tuple(float(v) for v in values)  # distinct: checked with the counts


def sweep(controllers, road: str = "bump", *, grid=None, plant: str = "quarter-car",
          backend: str = "c", seeds=(), fixed=None, out: Path | None = None,
          workers: int | None = None, progress: bool = False):
    """A sweep from keywords (the public API's verb): :func:`run_sweep` of the
    :class:`SweepSpec` they describe.

    Parameters
    ----------
    controllers : str, sequence of str, or SweepSpec
        One controller name or several (a dimension ``controller``); or a whole
        :class:`SweepSpec` (random axes, samples, a reference: what the keywords do not
        cover), run as it is — the other keywords describing a sweep must then be left
        at their defaults.
    road : str
        ``"bump"`` or ``"iso-a"`` … ``"iso-h"``.
    grid : mapping of str to sequence of float
        The swept parameters and their values (a dimension each; every combination runs).
    plant, backend : str
    seeds : sequence of int
        Road seeds (a dimension ``seed``, ISO roads).
    fixed : mapping of str to float, optional
        Parameters held at one value other than the default.
    out : path, optional
        NetCDF file written at the end (see :func:`run_sweep`).
    workers : int, optional
    progress : bool

    Returns
    -------
    xarray.Dataset

    Examples
    --------
    >>> from workbench.explore.sweep import sweep
    >>> data = sweep("adaptive", grid={"m_s": [250.0, 450.0]}, backend="python",
    ...              fixed={"duration": 0.05})
    >>> data.sizes["m_s"]
    2
    """
    from collections.abc import Iterable, Mapping
    if isinstance(controllers, SweepSpec):
        given = [k for k, v in (("road", road != "bump"), ("grid", grid is not None),
                                ("plant", plant != "quarter-car"), ("backend", backend != "c"),
                                ("seeds", bool(seeds)), ("fixed", fixed is not None)) if v]
        if given:
            raise ValueError(f"sweep: a SweepSpec holds the sweep; {', '.join(given)} "
                             "must not be given beside it")
        return run_sweep(controllers, out, workers=workers, progress=progress)
    if not isinstance(controllers, str) and not (
            isinstance(controllers, Iterable) and all(isinstance(c, str) for c in controllers)):
        raise ValueError(f"controllers must be a name, a sequence of names or a SweepSpec "
                         f"(got {controllers!r})")
    names = (controllers,) if isinstance(controllers, str) else tuple(controllers)
    if grid is None:
        grid = {}
    if not isinstance(grid, Mapping):
        raise ValueError(f"grid must be a mapping of parameter names to values (got "
                         f"{type(grid).__name__})")
    axes = tuple(Axis(str(name), _grid_values(str(name), values))
                 for name, values in grid.items())
    if isinstance(seeds, str | bytes) or not isinstance(seeds, Iterable) or not all(
            isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ValueError(f"seeds must be a sequence of integers (got {seeds!r})")
    spec = SweepSpec(controllers=names, plant=plant, road=road, backend=backend, axes=axes,
                     seeds=tuple(seeds), fixed=dict(fixed or {}))
    return run_sweep(spec, out, workers=workers, progress=progress)


def _write_outputs(dataset, out: Path | None, csv: Path | None) -> None:
    """The NetCDF file and the CSV table, each written whole (or not at all)."""
    from workbench.core.output_file import write_file
    if out is not None:
        # The file holds no timing: a resumed sweep writes the same file as a whole one.
        written = dataset.copy()
        del written.attrs["seconds"]
        payload = written.to_netcdf(engine="scipy")
        del written
        write_file(out, lambda handle: handle.write(payload), binary=True)
        del payload
    if csv is not None:
        frame = dataset.to_dataframe().reset_index()
        write_file(csv, lambda handle: frame.to_csv(handle, index=False), name="csv")


def _check_outputs(out: Path | None, csv: Path | None) -> Path | None:
    """Both targets writable before any run (a regular file or nothing, in a writable
    directory), neither the other nor inside the partial directory; returns the partial
    directory's path."""
    from workbench.core.output_file import check_writable_target
    if out is not None and csv is not None and out.absolute() == csv.absolute():
        raise ValueError("csv: must not be the --out file")
    partial = _partial_dir(out) if out is not None else None
    if partial is not None and csv is not None:
        target = os.path.abspath(csv)
        if os.path.commonpath([target, os.path.abspath(partial)]) == os.path.abspath(partial):
            raise ValueError(f"csv: must not be {partial} or inside it (the sweep's own "
                             "directory)")
    for path, name in ((out, "out"), (csv, "csv")):
        if path is not None:
            check_writable_target(path, name)
            parent = path.parent
            if not (parent.is_dir() and os.access(parent, os.W_OK | os.X_OK)):
                raise ValueError(f"{name}: cannot write {path} (its directory {parent} does "
                                 "not exist or is not writable)")
    return partial


def _resolved_parameters(spec: SweepSpec, table: dict) -> dict[str, dict]:
    """Per controller, every number of its first point's run that no axis sweeps (the
    plant's, the settings', the controller's, as ``simulate --json`` lists them): what the
    file holds even if a later version changes a default."""
    swept = {a.name for a in spec.axes} | {r.name for r in spec.random}
    per_controller = math.prod(spec.sizes().values()) // len(spec.controllers)
    out = {}
    for c, controller in enumerate(spec.controllers):
        (_, _, params, seed), = _points_between(spec, table, c * per_controller,
                                                c * per_controller + 1)
        loop, road = _build(spec, controller, params, seed)
        values = {**loop.parameters(), "speed": getattr(road, "speed", None)}
        out[controller] = {k: (v.tolist() if hasattr(v, "tolist") else v)
                           for k, v in values.items() if k not in swept}
        if spec.reference:
            out[controller]["reference"] = spec.reference
    return out


def _accept(index: int, rows, start: int, stop: int, spec: SweepSpec) -> None:
    """A worker's rows checked as a chunk file's are: a worker of another version of the
    workbench must not fill the Dataset with something else."""
    try:
        _check_rows(_encoded_rows(rows), _indices_between(spec, start, stop))
    except (_NotOurs, TypeError, KeyError, AttributeError) as exc:
        raise ValueError(f"scheduler: a worker returned chunk {index} in another form "
                         f"({exc}): do the workers run this version of the workbench?"
                         ) from None


def _compute(spec, table, size, count, todo, finished, results, partial, scheduler, workers,
             progress):
    """Run the chunks ``todo`` on dask.distributed; save each as it finishes.

    At most a few chunks per worker are submitted at a time (the next when one finishes),
    so that this process never holds the points of every chunk at once.
    """
    from distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm
    own_cluster = None
    if scheduler is None:
        # Threads for the compiled backends (a run releases the GIL in C; one process
        # keeps one set of compiled forms warm: measured, processes were 2× slower on a
        # 200-run sweep, each paying its own start-up), processes for the python backend
        # (pure Python holds the GIL).
        import logging
        workers = min(workers, len(todo))
        own_cluster = LocalCluster(n_workers=workers if spec.backend == "python" else 1,
                                   threads_per_worker=1 if spec.backend == "python"
                                   else workers, processes=spec.backend == "python",
                                   # The scheduler always serves HTTP (health routes):
                                   # loopback, any free port (8787 may be taken).
                                   dashboard_address="127.0.0.1:0",
                                   silence_logs=logging.CRITICAL,
                                   # Worker processes leave Ctrl-C to this process, which
                                   # closes them (else each prints a traceback).
                                   **({"preload": ["workbench.explore.sweep_worker"]}
                                      if spec.backend == "python" else {}))
        client = Client(own_cluster)
        threads = workers
    else:
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, ValueError, TypeError) as exc:
            raise ValueError(f"scheduler: cannot connect to {scheduler} ({exc})") from None
        try:  # a scheduler without workers would wait forever, silently
            client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
        except TimeoutError:
            client.close()
            raise ValueError(f"scheduler: {scheduler} has no worker (none joined within "
                             f"{WORKER_TIMEOUT:g} s): start one, e.g. `dask worker "
                             f"{scheduler}`") from None
        threads = max(1, sum(client.nthreads().values()))
    done_points = sum(min(count, (i + 1) * size) - i * size for i in finished)
    bar = tqdm(total=count, initial=done_points, unit="run", desc="sweep",
               disable=not progress)
    pending = iter(todo)
    futures: dict = {}
    queue = as_completed()

    def submit_next() -> None:
        index = next(pending, None)
        if index is not None:
            start, stop = index * size, min(count, (index + 1) * size)
            future = client.submit(_run_chunk, spec, _points_between(spec, table, start, stop),
                                   pure=False)
            futures[future] = index
            queue.add(future)
    try:
        for _ in range(2 * threads):
            submit_next()
        for future in queue:
            index = futures.pop(future)
            rows = future.result()
            start, stop = index * size, min(count, (index + 1) * size)
            _accept(index, rows, start, stop, spec)
            _save_chunk(partial, index, rows)
            results.fill(start, rows)
            finished.add(index)
            bar.update(len(rows))
            del future, rows
            submit_next()
    except BaseException:
        # Interrupted (or failed): closing the cluster now may leave distributed a future
        # whose timeout nobody retrieves, which asyncio would log as a traceback after the
        # command's one line (seen under load); and distributed logs each comm the
        # closing cuts ("Batched Comm Closed", with a traceback) once the cluster's close
        # has put its log handlers back (seen in CI). The command has said what happened.
        import logging
        for name in ("asyncio", "distributed"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
        raise
    finally:
        bar.close()
        client.close()
        if own_cluster is not None:
            own_cluster.close()
