"""The Table 2 inverse problem: which controller parameters, if any, give Table 3's values.

The paper's Table 2 (k1, k2, r, θ_min, θ_max, θ̂(0)) is missing, so the workbench runs on
stand-ins (:class:`workbench.controllers.adaptive.AdaptiveParameters`). This module asks the inverse
question: over a documented box of physically sensible parameters (:class:`FitBox`) and
both readings of Eq. 6 (``e2_theta``: the estimate θ̂, implementable, or the true θ, the
oracle), which point brings the four *controlled* cells of Table 3 — with and without the
delay compensation, on the bump (Eq. 20) and on the C road, the realisation and the
durations of :func:`workbench.explore.scenarios.scenarios` — closest to the published
ones, and can any point reach them?

* objective (:func:`objective`): the squared relative gap ``Σ ((x − x_paper)/x_paper)²``
  over the four cells (a diverged run: no value, the point is out);
* global stage: scrambled Sobol (or LHS) points of the box's unit cube, every one run on
  both roads with both controllers through :func:`workbench.explore.sweep.run_sweep` (c
  backend); the adaptive law with compensation once per reading of Eq. 6 (without
  compensation ``e2`` holds no θ, so the reading cannot matter there);
* local stage: bounded Nelder–Mead (:func:`scipy.optimize.minimize`) in the unit cube from
  the best points of each reading; the stand-ins compete too, so the fit is never worse
  than them;
* the **floor**: the same two stages on the bump-with-compensation RMS alone — the lowest
  value found anywhere in the box (a search result: an upper bound on the box's infimum);
* the answers (:class:`GainFit`): the best point with its cells, gaps, Eq. 4 constraints and
  delay margins (:func:`workbench.lti.margins.margin_summary`); whether the paper's
  ordering and its ratios of compensation's gain hold at once anywhere in the samples; the
  sensitivity of the gap to each parameter (first-order indices from the samples, and one
  at a time through the best point); the decomposition of z̈_s at the best point into the
  residual of the delayed cancellation ``θ[f(t) − f(t − τ)]``
  (:func:`workbench.sim.metrics.delay_mismatch_acceleration`) and the rest; and the best
  point re-run at shorter delays (what a different reading of τ would give).

The answer and the findings are generated from the numbers and worded as what they are,
search results: "not found in N parameter sets", never "not reachable"; the floor found is
an upper bound of the box's true floor. ``best.gaps`` (the issue's key) and
``best.gaps_percent`` are the same relative gaps in percent. The provenance written with
the result (:func:`write_fit`) names the git commit, a dirty flag and
:func:`source_hash` of :data:`CALIBRATE_SOURCES`, by which a cached result is seen to be
stale.

Deterministic for a seed: the Sobol points are scrambled with it, Nelder–Mead is
deterministic, and each run is.

Examples
--------
>>> box = FitBox()
>>> gains = box.parameters([0.5, 0.5, 0.5, 0.0, 1.0, 0.5], "estimate")
>>> round(gains.k1, 3), gains.r, round(1 / gains.theta_min), round(1 / gains.theta_max)
(10.0, 1e-06, 600, 200)
>>> objective({"adaptive/bump": 0.0854, "adaptive-nocomp/bump": 0.1688,
...            "adaptive/iso-c": 0.3446, "adaptive-nocomp/iso-c": 2 * 0.512})
1.0
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np

from workbench.controllers.adaptive import ADAPTIVE_RANGES, AdaptiveParameters
from workbench.explore.scenarios import scenarios
from workbench.explore.sweep import MAX_WORKERS as SWEEP_MAX_WORKERS
from workbench.explore.sweep import RandomAxis, SweepSpec, run_sweep
from workbench.paper.published import TABLE3
from workbench.roads.catalog import BUMP_DURATION

__all__ = ["CACHED_RESULT", "CACHED_SAMPLES", "CALIBRATE_SOURCES", "CELLS", "DEFAULT_BUDGET",
           "MAX_WORKERS", "REACH_TOLERANCE", "FitBox", "GainFit", "cached_fit",
           "check_targets", "delay_margins", "fit_gains", "objective", "previous_output",
           "relative_gaps", "source_hash", "source_provenance", "table3_cells",
           "table3_runs", "write_fit"]

#: The four controlled cells of Table 3, ``"controller/road"``.
CELLS = ("adaptive/bump", "adaptive-nocomp/bump", "adaptive/iso-c", "adaptive-nocomp/iso-c")
#: Global points of the default budget (6 runs each): the whole fit took 2 min 4 s (2.8 CPU
#: min) on the 2-core machine of the README, lightly loaded, and 21 min in a run while
#: other work kept its load near 7.
DEFAULT_BUDGET = 8192
#: Largest budget (2^17 points, 786 432 runs: hours).
MAX_BUDGET = 131072
#: Most worker threads of a fit: the sweep engine's bound (its global stage is a sweep),
#: which the local stage keeps too. The runs release the GIL, so threads beyond the
#: machine's cores gain nothing, and each one holds its own run's arrays (a C-road run of
#: the local stage: ~64 MB) and its own batch of lanes: a mistyped count must not start a
#: thread pool that exhausts the memory.
MAX_WORKERS = SWEEP_MAX_WORKERS
#: "Reachable" means every controlled cell within this relative gap of the paper's value:
#: 5 %, about the passive C road's own gap (−4.4 %) and its seed-to-seed spread (4.1 %).
REACH_TOLERANCE = 0.05
#: The cached full result shipped with the package (``workbench calibrate --out`` at the
#: default budget; its provenance inside) and its global samples (``--samples-out``).
CACHED_RESULT = "data/gain_fit.json"
CACHED_SAMPLES = "data/gain_fit_samples.npz"
#: The unit-cube coordinates, in order (θ̂(0) as a fraction of [θ_min, θ_max]).
NAMES = ("k1", "k2", "r", "theta_min", "theta_max", "theta_hat0")
#: The objective the optimiser sees for a diverged point (any finite objective is lower:
#: a 10 m/s² cell is a gap of ~1e4).
_DIVERGED = 1e12


def _paper(cell: str) -> float:
    controller, road = cell.split("/")
    return TABLE3[road][controller]


def relative_gaps(cells: dict) -> dict[str, float | None]:
    """``(x − x_paper)/x_paper`` of each controlled cell (None where the run diverged)."""
    return {c: None if cells[c] is None else (cells[c] - _paper(c)) / _paper(c) for c in CELLS}


def objective(cells: dict) -> float:
    """The squared relative gap to Table 3's four controlled cells,
    ``Σ ((x − x_paper)/x_paper)²``; ``inf`` if a run diverged."""
    gaps = relative_gaps(cells)
    if any(g is None or not math.isfinite(g) for g in gaps.values()):
        return math.inf
    return float(sum(g * g for g in gaps.values()))


def _pair(name: str, value) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"box {name} must be a pair (low, high) of numbers (got {value!r})"
                         ) from None
    allowed = ADAPTIVE_RANGES[name]
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ValueError(f"box {name} must be finite numbers with low < high (got {low!r}, "
                         f"{high!r})")
    for v in (low, high):
        allowed.check(f"box {name}", v)
    return low, high


@dataclass(frozen=True)
class FitBox:
    """The box of controller parameters the fit searches (bad values: ``ValueError``).

    Attributes
    ----------
    k1, k2 : (float, float)
        Gains of Eqs. 9 and 12 [1/s], sampled log-uniformly. Default 0.5–200: from far
        below the body mode (≈ 7.5 rad/s) to twice the delay's corner ``1/τ``.
    r : (float, float)
        Adaptation gain of Eq. 11 [1/(kg·J)], log-uniform. Default 1e-10 (θ̂ frozen in
        effect) to 1e-2 (θ̂ hits a bound within a control period on the bump).
    theta_min, theta_max : (float, float)
        Ranges of the bounds of Eq. 3 [1/kg], uniform in θ. Default: the heaviest load the
        controller allows between 330 and 600 kg of sprung mass, the lightest between 200
        and 320 kg, so that Eq. 3's set always holds the true θ = 1/324 (the quarter car
        from nearly empty to overloaded). ``theta_min``'s range must lie below
        ``theta_max``'s.
    e2_theta : tuple of str
        The readings of Eq. 6 searched: ``"estimate"`` (θ̂, implementable) and/or
        ``"true"`` (θ, the oracle).

    θ̂(0) is the sixth coordinate, a fraction of ``[theta_min, theta_max]`` (uniform in θ),
    so that every point satisfies ``θ_min ≤ θ̂(0) ≤ θ_max``.
    """

    k1: tuple[float, float] = (0.5, 200.0)
    k2: tuple[float, float] = (0.5, 200.0)
    r: tuple[float, float] = (1e-10, 1e-2)
    theta_min: tuple[float, float] = (1.0 / 600.0, 1.0 / 330.0)
    theta_max: tuple[float, float] = (1.0 / 320.0, 1.0 / 200.0)
    e2_theta: tuple[str, ...] = ("estimate", "true")

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "r", "theta_min", "theta_max"):
            low, high = _pair(name, getattr(self, name))
            if name in ("k1", "k2", "r") and low <= 0:
                raise ValueError(f"box {name}: log sampling needs low > 0 (got {low!r})")
            object.__setattr__(self, name, (low, high))
        if not self.theta_min[1] < self.theta_max[0]:
            raise ValueError("box theta_min's range must lie below theta_max's (got "
                             f"theta_min up to {self.theta_min[1]!r}, theta_max from "
                             f"{self.theta_max[0]!r})")
        readings = tuple(self.e2_theta) if not isinstance(self.e2_theta, str) else ()
        if not readings or len(set(readings)) < len(readings) or \
                not set(readings) <= {"estimate", "true"}:
            raise ValueError("box e2_theta must be distinct values of 'estimate', 'true', "
                             f"at least one (got {self.e2_theta!r})")
        object.__setattr__(self, "e2_theta", readings)

    def values(self, unit) -> dict[str, np.ndarray]:
        """The parameters at unit-cube points ``unit`` (shape ``(n, 6)`` or ``(6,)``)."""
        u = np.clip(np.asarray(unit, dtype=float), 0.0, 1.0)

        def log(name, x):
            low, high = getattr(self, name)
            return low * (high / low) ** x

        def lin(name, x):
            low, high = getattr(self, name)
            return low + (high - low) * x

        out = {"k1": log("k1", u[..., 0]), "k2": log("k2", u[..., 1]), "r": log("r", u[..., 2]),
               "theta_min": lin("theta_min", u[..., 3]), "theta_max": lin("theta_max", u[..., 4])}
        out["theta_hat0"] = out["theta_min"] + u[..., 5] * (out["theta_max"] - out["theta_min"])
        return out

    def parameters(self, unit, e2_theta: str) -> AdaptiveParameters:
        """The :class:`AdaptiveParameters` at one unit-cube point."""
        if e2_theta not in self.e2_theta:
            raise ValueError(f"e2_theta must be one of the box's {self.e2_theta} "
                             f"(got {e2_theta!r})")
        values = {k: float(v) for k, v in self.values(unit).items()}
        return AdaptiveParameters(**values, e2_theta=e2_theta)

    def unit(self, gains: AdaptiveParameters) -> np.ndarray | None:
        """The unit-cube point of ``gains``, or None if they lie outside the box."""
        x = []
        for name in ("k1", "k2", "r"):
            low, high = getattr(self, name)
            x.append(math.log(getattr(gains, name) / low) / math.log(high / low))
        for name in ("theta_min", "theta_max"):
            low, high = getattr(self, name)
            x.append((getattr(gains, name) - low) / (high - low))
        x.append((gains.theta_hat0 - gains.theta_min) / (gains.theta_max - gains.theta_min))
        x = np.array(x)
        inside = bool(np.all(x >= -1e-12) and np.all(x <= 1 + 1e-12)) and \
            gains.e2_theta in self.e2_theta
        return np.clip(x, 0.0, 1.0) if inside else None

    def as_dict(self) -> dict:
        """The box for the JSON (``scale``: how the unit cube maps to each parameter)."""
        out = {name: {"low": getattr(self, name)[0], "high": getattr(self, name)[1],
                      "scale": "log" if name in ("k1", "k2", "r") else "linear"}
               for name in ("k1", "k2", "r", "theta_min", "theta_max")}
        out["theta_hat0"] = {"low": "theta_min", "high": "theta_max", "scale": "linear"}
        out["e2_theta"] = list(self.e2_theta)
        return out


def unit_points(samples: int, sampler: str = "sobol", seed: int = 0) -> np.ndarray:
    """``samples`` points of the 6-dimensional unit cube (scrambled Sobol or LHS)."""
    import warnings

    from scipy.stats import qmc
    d = len(NAMES)
    engine = (qmc.Sobol(d, scramble=True, seed=seed) if sampler == "sobol"
              else qmc.LatinHypercube(d, seed=seed))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Sobol and n not a power of 2
        return engine.random(samples)


@dataclass(frozen=True)
class _BoxSweep(SweepSpec):
    """A sweep whose samples are the box's points (log axes, θ̂(0) inside [θ_min, θ_max]):
    the engine's own samples are independent and uniform, so this spec supplies the table
    it would have drawn (everything else — validation, chunks, dask — is the engine's)."""

    box: FitBox = field(default_factory=FitBox)

    def sample_table(self) -> dict[str, np.ndarray]:
        return self.box.values(unit_points(self.samples, self.sampler, self.sample_seed))


def _scenario(road: str, bump_duration: float, iso_duration: float):
    return scenarios(iso_duration, bump_duration)[road]


def table3_runs(gains: AdaptiveParameters, *, backend: str = "c",
                bump_duration: float = BUMP_DURATION,
                iso_duration: float | None = None, workers: int | None = None) -> dict:
    """The four controlled runs of Table 3 with ``gains``: ``{cell: SimulationResult}``.

    The roads, the realisation and the durations are those of
    :func:`~workbench.explore.scenarios.scenarios` (C road:
    :data:`workbench.roads.catalog.DEFAULT_ISO_DURATION` unless ``iso_duration``); the runs
    share ``workers`` threads (the compiled backends release the GIL).
    """
    from workbench.roads.profiles import DEFAULT_ISO_DURATION
    from workbench.sim.simulation import simulate
    iso_duration = DEFAULT_ISO_DURATION if iso_duration is None else iso_duration
    cases = scenarios(iso_duration, bump_duration)

    def run(cell):
        controller, road = cell.split("/")
        road_obj, settings = cases[road]
        return simulate(controller, road_obj, None, gains, settings, backend=backend)

    with ThreadPoolExecutor(max_workers=workers or 2) as pool:
        return dict(zip(CELLS, pool.map(run, CELLS), strict=True))


def table3_cells(gains: AdaptiveParameters, **kwargs) -> dict[str, float | None]:
    """RMS sprung acceleration [m/s²] of the four controlled cells with ``gains`` (None for
    a diverged run); keyword arguments as :func:`table3_runs`."""
    return {c: r.metrics()["rms_sprung_acc"] for c, r in table3_runs(gains, **kwargs).items()}


def _first_order_indices(x: np.ndarray, y: np.ndarray, bins: int) -> np.ndarray:
    """First-order sensitivity ``Var(E[y | x_i]) / Var(y)`` of each column of ``x``, from
    given samples: the conditional mean over ``bins`` equal-count bins of ``x_i`` (its
    bias is about bins/n; reported beside n)."""
    out = np.full(x.shape[1], np.nan)
    if y.size < 2 * bins or np.var(y) == 0:
        return out
    for i in range(x.shape[1]):
        order = np.argsort(x[:, i], kind="stable")
        groups = np.array_split(y[order], bins)
        means = np.array([g.mean() for g in groups])
        sizes = np.array([g.size for g in groups])
        out[i] = float(np.sum(sizes * (means - y.mean()) ** 2) / (y.size * np.var(y)))
    return out


def _factor_index(groups: list[np.ndarray]) -> float | None:
    """``Var(E[y | factor])/Var(y)`` for a discrete factor (the reading of Eq. 6)."""
    y = np.concatenate(groups)
    if y.size < 2 or np.var(y) == 0 or len(groups) < 2:
        return None
    return float(sum(g.size * (g.mean() - y.mean()) ** 2 for g in groups if g.size)
                 / (y.size * np.var(y)))


@dataclass
class GainFit:
    """The result of :func:`fit_gains` (:meth:`as_dict` is the ``calibrate --json``)."""

    document: dict
    samples: dict = field(repr=False)
    #: :func:`source_provenance` when the fit started (written into the provenance).
    sources: dict = field(default_factory=dict, repr=False)

    def as_dict(self, samples: bool = False) -> dict:
        """The result; with ``samples`` also every global point (unit coordinates and
        parameters, its cells, objective), for the notebook's cloud."""
        out = dict(self.document)
        if samples:
            out["samples"] = self.samples
        return out

    def to_markdown(self) -> str:
        """A readable summary (the ``calibrate`` text output)."""
        d = self.document
        best = d["best"]
        lines = [d["answer"], "",
                 "| Cell | Paper | Stand-ins | Fit | Gap (fit) |", "|---|---:|---:|---:|---:|"]
        for c in CELLS:
            ours, std = best["table3"][c], d["defaults"]["table3"][c]
            lines.append(f"| {c} | {_paper(c):.4f} | {_num(std)} | {_num(ours)} | "
                         f"{_num(best['gaps'][c], '+.1f')} % |")
        p = best["parameters"]
        lines += ["", f"Best point ({best['source']}, objective {_num(best['objective'], '.4g')}; "
                  f"stand-ins {_num(d['defaults']['objective'], '.4g')}): k1 = {p['k1']:.5g}, "
                  f"k2 = {p['k2']:.5g}, r = {p['r']:.3g}, θ_min = 1/{1 / p['theta_min']:.1f}, "
                  f"θ_max = 1/{1 / p['theta_max']:.1f}, θ̂(0) = 1/{1 / p['theta_hat0']:.1f}, "
                  f"e2_theta = {p['e2_theta']}."]
        lines += [f"- {f}" for f in d["findings"]]
        lines += ["", f"{d['evaluations']} parameter sets ({d['simulations']} simulations) "
                  f"in {d['seconds']:.0f} s."]
        return "\n".join(lines) + "\n"


def _num(value, fmt=".4f") -> str:
    return "diverged" if value is None else format(value, fmt)


def _percent(gap) -> str:
    """A relative gap (a fraction) as ``+35 %``, or "diverged"."""
    return "diverged" if gap is None else f"{100 * gap:+.0f} %"


def fit_gains(budget: int = DEFAULT_BUDGET, seed: int = 0, *, box: FitBox | None = None,
              sampler: str = "sobol", starts: int = 2, local_evaluations: int | None = None,
              oat_points: int = 9, backend: str = "c", bump_duration: float = BUMP_DURATION,
              iso_duration: float | None = None, workers: int | None = None,
              progress: bool = False) -> GainFit:
    """Search the box for the parameters that reproduce Table 3's controlled cells.

    Parameters
    ----------
    budget : int
        Points of the global stage (each: 3 runs per road; a power of 2 keeps Sobol
        balanced), 4 to :data:`MAX_BUDGET`.
    seed : int
        Seed of the sampler (scrambling): the whole fit is deterministic for it.
    box : FitBox, optional
        The parameters searched (default :class:`FitBox`).
    sampler : {"sobol", "lhs"}
    starts : int
        Local refinements of the objective per reading of Eq. 6, from its best global
        points (the floor: one per reading). The best global point of each reading
        competes whatever ``starts`` is: 0 is the global stage alone, not nothing.
    local_evaluations : int, optional
        Objective evaluations per local refinement (default ``min(200, max(20,
        budget // 16))``).
    oat_points : int
        Values per parameter in the one-at-a-time sensitivity through the best point.
    backend : str
        Simulation backend (c: compiled; the search runs ~6·budget simulations).
    bump_duration, iso_duration : float
        Durations [s] (Table 3's unless given: for tests).
    workers : int, optional
        Threads (default: the number of cores), 1 to :data:`MAX_WORKERS`: the runs
        release the GIL, so more threads than cores gain nothing, and each holds its own
        run's arrays.
    progress : bool
        Progress bars on stderr.

    Returns
    -------
    GainFit
    """
    import os

    from scipy import optimize

    from workbench.roads.profiles import DEFAULT_ISO_DURATION
    started = time.perf_counter()
    box = box or FitBox()
    iso_duration = DEFAULT_ISO_DURATION if iso_duration is None else iso_duration
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or \
            not 4 <= budget <= MAX_BUDGET:
        raise ValueError(f"budget must be an integer in [4, {MAX_BUDGET}] (got {budget!r})")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 (got {seed!r})")
    if sampler not in ("sobol", "lhs"):
        raise ValueError(f"sampler must be 'sobol' or 'lhs' (got {sampler!r})")
    if not isinstance(starts, int) or not 0 <= starts <= 64:
        raise ValueError(f"starts must be an integer in [0, 64] (got {starts!r})")
    if local_evaluations is None:
        local_evaluations = min(200, max(20, budget // 16))
    if not isinstance(local_evaluations, int) or not 0 <= local_evaluations <= 100_000:
        raise ValueError("local_evaluations must be an integer in [0, 100000] "
                         f"(got {local_evaluations!r})")
    if not isinstance(oat_points, int) or not 0 <= oat_points <= 101:
        raise ValueError(f"oat_points must be an integer in [0, 101] (got {oat_points!r})")
    if workers is not None and (isinstance(workers, bool) or not isinstance(
            workers, (int, np.integer)) or not 1 <= workers <= MAX_WORKERS):
        raise ValueError(f"workers must be an integer in [1, {MAX_WORKERS}] (got "
                         f"{workers!r}): threads beyond the cores gain nothing, and each "
                         "holds its own run's arrays")
    workers = int(workers or min(os.cpu_count() or 1, MAX_WORKERS))
    budget, seed = int(budget), int(seed)
    sources = source_provenance()  # of the code that runs now, not at the end

    def say(message):
        if progress:
            import sys
            print(f"calibrate: {message}", file=sys.stderr, flush=True)
    durations = {"bump": bump_duration, "iso-c": iso_duration}
    simulations = 0

    # --- global stage: the box's points through the sweep engine ---------------------
    unit = unit_points(budget, sampler, seed)
    params = box.values(unit)
    randoms = tuple(RandomAxis(n, float(params[n].min()), float(params[n].max()))
                    for n in NAMES)
    cells: dict[str, dict[str, np.ndarray]] = {e: {} for e in box.e2_theta}
    for road in ("bump", "iso-c"):
        for i, reading in enumerate(box.e2_theta):
            # Without compensation e2 holds no θ: one reading decides that cell for all.
            controllers = ("adaptive", "adaptive-nocomp") if i == 0 else ("adaptive",)
            spec = _BoxSweep(controllers=controllers, road=road, backend=backend,
                             random=randoms, samples=budget, sampler=sampler,
                             sample_seed=seed, box=box,
                             fixed={"e2_theta": reading, "duration": durations[road]})
            say(f"global stage, {road}, e2_theta={reading}: {budget * len(controllers)} runs")
            ds = run_sweep(spec, workers=workers, progress=progress)
            simulations += budget * len(controllers)
            for c in controllers:
                cells[reading][f"{c}/{road}"] = ds["rms_sprung_acc"].sel(controller=c).values
    nocomp = {c: cells[box.e2_theta[0]][c] for c in CELLS if "nocomp" in c}
    for reading in box.e2_theta:
        cells[reading].update(nocomp)

    def objective_array(table):
        total = np.zeros(budget)
        for c in CELLS:
            total += ((table[c] - _paper(c)) / _paper(c)) ** 2
        return np.where(np.isfinite(total), total, np.inf)

    global_j = {e: objective_array(cells[e]) for e in box.e2_theta}

    # --- local stage ------------------------------------------------------------------
    cache: dict[tuple, dict] = {}
    evaluations = [budget * len(box.e2_theta)]
    kwargs = dict(backend=backend, bump_duration=bump_duration, iso_duration=iso_duration,
                  workers=workers)

    def evaluate(x, reading, only_bump=False):
        nonlocal simulations
        gains = box.parameters(x, reading)
        key = (tuple(np.round(np.clip(x, 0, 1), 15)), reading, only_bump)
        if key not in cache:
            if only_bump:
                from workbench.sim.simulation import simulate
                road, settings = _scenario("bump", bump_duration, iso_duration)
                value = simulate("adaptive", road, None, gains, settings,
                                 backend=backend).metrics()["rms_sprung_acc"]
                cache[key] = {"adaptive/bump": value}
                simulations += 1
            else:
                cache[key] = table3_cells(gains, **kwargs)
                simulations += 4
            evaluations[0] += 1
        return cache[key]

    def simplex(x0):
        # Steps of 0.05 of the unit cube, inward at a bound (Nelder–Mead's default 5 % of
        # each coordinate collapses for coordinates near 0).
        points = [x0]
        for i in range(x0.size):
            x = x0.copy()
            x[i] += 0.05 if x0[i] + 0.05 <= 1 else -0.05
            points.append(x)
        return np.array(points)

    def refine(fun, x0, maxfev):
        if maxfev <= 0:
            return x0
        res = optimize.minimize(fun, x0, method="Nelder-Mead", bounds=[(0, 1)] * len(NAMES),
                                options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-7,
                                         "initial_simplex": simplex(x0)})
        return np.clip(res.x, 0, 1)

    bar = None
    if progress:
        from tqdm import tqdm
        total = (starts + (starts > 0)) * len(box.e2_theta) * local_evaluations
        bar = tqdm(total=total, desc="calibrate: local stage", unit="eval")

    def tick():
        if bar is not None:
            bar.update()

    candidates = []  # (objective, x, reading, source)
    for reading in box.e2_theta:
        order = [i for i in np.argsort(global_j[reading], kind="stable")
                 if math.isfinite(global_j[reading][i])][:max(starts, 1)]
        # The best global point of each reading always competes; only the first
        # ``starts`` are refined (starts = 0: the global stage alone).
        for i in order:
            candidates.append((float(global_j[reading][i]), unit[i], reading, "global"))
        for i in order[:starts]:

            def fun(x, reading=reading):
                tick()
                value = objective(evaluate(x, reading))
                return value if math.isfinite(value) else _DIVERGED
            x = refine(fun, unit[i].copy(), local_evaluations)
            candidates.append((objective(evaluate(x, reading)), x, reading, "local"))
    defaults = AdaptiveParameters()
    default_cells = table3_cells(defaults, **kwargs)
    simulations += 4
    default_j = objective(default_cells)
    default_x = box.unit(defaults)
    if default_x is not None:
        candidates.append((default_j, default_x, defaults.e2_theta, "defaults"))
    finite = [c for c in candidates if math.isfinite(c[0])]
    if not finite:
        raise ValueError("calibrate: every point of the box diverged (no fit): enlarge the "
                         "budget or change the box")
    _, best_x, best_reading, best_source = min(finite, key=lambda c: c[0])

    # --- the floor: the lowest bump-with-compensation RMS in the box -------------------
    floor_candidates = []
    for reading in box.e2_theta:
        values = cells[reading]["adaptive/bump"]
        ok = np.where(np.isfinite(values))[0]
        if ok.size == 0:
            continue
        i = ok[np.argmin(values[ok])]
        floor_candidates.append((float(values[i]), unit[i], reading))

        def bump(x, reading=reading):
            tick()
            value = evaluate(x, reading, only_bump=True)["adaptive/bump"]
            return _DIVERGED if value is None else value
        if starts > 0:
            x = refine(bump, unit[i].copy(), local_evaluations)
            value = evaluate(x, reading, only_bump=True)["adaptive/bump"]
            if value is not None:
                floor_candidates.append((value, x, reading))
    if bar is not None:
        bar.close()

    # --- the best point, re-simulated: every number below is simulate's -----------------
    best_gains = box.parameters(best_x, best_reading) if best_source != "defaults" \
        else defaults
    runs = table3_runs(best_gains, **kwargs)
    simulations += 4
    best_cells = {c: r.metrics()["rms_sprung_acc"] for c, r in runs.items()}
    floor_candidates.append((best_cells["adaptive/bump"], best_x, best_reading))
    floor_value, floor_x, floor_reading = min(
        (c for c in floor_candidates if c[0] is not None), key=lambda c: c[0])
    floor_gains = best_gains if floor_x is best_x else box.parameters(floor_x, floor_reading)

    from workbench.sim.metrics import delay_mismatch_acceleration, rms

    say("the best point: delay-mismatch decomposition, Eq. 4, delay margins")
    mismatch = {}
    for c, result in runs.items():
        if result.diverged:
            mismatch[c] = None
            continue
        acc = result.series["sprung_acc"]
        residual = delay_mismatch_acceleration(result)
        rest = acc - residual
        corr = (float(np.corrcoef(residual, rest)[0, 1])
                if np.std(residual) > 0 and np.std(rest) > 0 else None)
        mismatch[c] = {"rms_sprung_acc": rms(acc), "rms_delay_residual": rms(residual),
                       "rms_rest": rms(rest), "correlation": corr}
    if floor_gains is best_gains:
        floor_runs = runs
    else:
        say("the floor point: its four cells")
        floor_runs = table3_runs(floor_gains, **kwargs)
        simulations += 4
    floor_constraints = floor_runs["adaptive/bump"].constraints()
    floor_cells = {c: r.metrics()["rms_sprung_acc"] for c, r in floor_runs.items()}

    # --- sensitivity -------------------------------------------------------------------
    bins = max(2, min(16, budget // 64))
    sensitivity: dict = {"first_order": {}, "one_at_a_time": {}}
    for label, per_reading in (("objective", {e: global_j[e] for e in box.e2_theta}),
                               ("floor", {e: cells[e]["adaptive/bump"]
                                          for e in box.e2_theta})):
        xs, ys, groups = [], [], []
        for e in box.e2_theta:
            y = np.asarray(per_reading[e], dtype=float)
            ok = np.isfinite(y) & (y > 0)
            xs.append(unit[ok])
            ys.append(np.log10(y[ok]))
            groups.append(np.log10(y[ok]))
        x_all, y_all = np.concatenate(xs), np.concatenate(ys)
        s = _first_order_indices(x_all, y_all, bins)
        entry = {n: (None if not math.isfinite(v) else float(v)) for n, v in zip(NAMES, s,
                                                                               strict=True)}
        entry["e2_theta"] = _factor_index(groups)
        sensitivity["first_order"][label] = {"of": f"log10 {label}", "indices": entry,
                                             "samples": int(y_all.size), "bins": bins}
    if oat_points >= 2:
        say(f"one-at-a-time sensitivity through the best point: {oat_points} values × "
            f"{len(NAMES)} parameters")
        grid = np.linspace(0.0, 1.0, oat_points)
        for i, name in enumerate(NAMES):
            rows = []
            for value in grid:
                x = best_x.copy()
                x[i] = value
                point = evaluate(x, best_reading)
                j = objective(point)
                rows.append({"unit": float(value),
                             "value": float(box.values(x)[name]),
                             "objective": j if math.isfinite(j) else None,
                             "diverged_cells": [c for c in CELLS if point[c] is None]})
            finite_j = [r["objective"] for r in rows if r["objective"] is not None]
            sensitivity["one_at_a_time"][name] = {
                "points": rows,
                "objective_min": min(finite_j) if finite_j else None,
                "objective_max": max(finite_j) if finite_j else None,
                "diverged": sum(r["objective"] is None for r in rows),
                "diverged_cells": sorted({c for r in rows for c in r["diverged_cells"]},
                                         key=CELLS.index)}
        flipped = [e for e in box.e2_theta if e != best_reading]
        for e in flipped:
            j = objective(evaluate(best_x, e))
            sensitivity["one_at_a_time"]["e2_theta"] = {
                "points": [{"value": e, "objective": j if math.isfinite(j) else None}]}

    # --- the paper's ordering and ratios in the samples -----------------------------------
    say("passive runs; the ordering and ratios in the samples")
    passive = {}
    from workbench.sim.simulation import simulate
    for road in ("bump", "iso-c"):
        road_obj, settings = _scenario(road, bump_duration, iso_duration)
        passive[road] = simulate("passive", road_obj, None, None, settings,
                                 backend=backend).metrics()["rms_sprung_acc"]
        simulations += 1
    paper_ratio = {road: TABLE3[road]["adaptive"] / TABLE3[road]["adaptive-nocomp"]
                   for road in ("bump", "iso-c")}
    ordering_count = ratio_count = finite_count = 0
    closest = None
    order_any = np.zeros(budget, dtype=bool)
    finite_any = np.zeros(budget, dtype=bool)
    for e in box.e2_theta:
        t = cells[e]
        ok = np.all([np.isfinite(t[c]) for c in CELLS], axis=0)
        finite_count += int(ok.sum())
        order_ok = ok.copy()
        ratio_gap2 = np.zeros(budget)
        within = ok.copy()
        for road in ("bump", "iso-c"):
            a, n = t[f"adaptive/{road}"], t[f"adaptive-nocomp/{road}"]
            with np.errstate(invalid="ignore", divide="ignore"):
                order_ok &= (a < n) & (n < passive[road])
                rel = (a / n - paper_ratio[road]) / paper_ratio[road]
            ratio_gap2 += np.where(ok, rel ** 2, np.inf)
            within &= np.abs(np.where(ok, rel, np.inf)) <= REACH_TOLERANCE
        ordering_count += int(order_ok.sum())
        ratio_count += int((within & order_ok).sum())
        order_any |= order_ok
        finite_any |= ok
        if np.isfinite(ratio_gap2).any():
            i = int(np.argmin(ratio_gap2))
            if closest is None or ratio_gap2[i] < closest[0]:
                closest = (float(ratio_gap2[i]), i, e)
    ratios: dict = {"paper": paper_ratio, "passive": passive,
                    "counted": "parameter sets: a global point under one reading of Eq. 6 "
                               "(the run without compensation, which holds no θ, is shared "
                               "by the readings)",
                    "parameter_sets": budget * len(box.e2_theta),
                    "points_without_divergence": finite_count,
                    "ordering_holds": ordering_count, "both_ratios_within_tolerance":
                    ratio_count,
                    "global_points": budget,
                    "global_points_without_divergence": int(finite_any.sum()),
                    "global_points_ordering_holds": int(order_any.sum())}
    if closest is not None:
        _, i, e = closest
        t = cells[e]
        ratios["closest_to_paper_ratios"] = {
            "parameters": asdict(box.parameters(unit[i], e)),
            "ratio": {road: float(t[f"adaptive/{road}"][i] / t[f"adaptive-nocomp/{road}"][i])
                      for road in ("bump", "iso-c")},
            "table3": {c: float(t[c][i]) for c in CELLS},
            "gaps_percent": {c: 100 * float((t[c][i] - _paper(c)) / _paper(c)) for c in CELLS}}
    for e in box.e2_theta:
        t = cells[e]
        for road in ("bump", "iso-c"):
            with np.errstate(invalid="ignore", divide="ignore"):
                r = t[f"adaptive/{road}"] / t[f"adaptive-nocomp/{road}"]
            r = r[np.isfinite(r)]
            ratios.setdefault("ratio_range", {}).setdefault(e, {})[road] = (
                [float(r.min()), float(r.max())] if r.size else None)
    ratios["best"] = {road: (None if None in (best_cells[f"adaptive/{road}"],
                                              best_cells[f"adaptive-nocomp/{road}"])
                             else best_cells[f"adaptive/{road}"]
                             / best_cells[f"adaptive-nocomp/{road}"])
                      for road in ("bump", "iso-c")}

    # --- a different reading of τ: the best point and the stand-ins at shorter delays ----
    say("the best point and the stand-ins at shorter delays: 32 runs")
    readings = []
    from workbench.core.params import SimulationSettings
    for tau in (0.01, 0.005, 0.002, 0.001):
        for label, gains in (("best", best_gains), ("defaults", defaults)):
            row = {"tau": tau, "parameters": label, "table3": {}}
            for c in CELLS:
                controller, road = c.split("/")
                road_obj, settings = _scenario(road, bump_duration, iso_duration)
                settings = SimulationSettings(**{**asdict(settings), "tau": tau})
                row["table3"][c] = simulate(controller, road_obj, None, gains, settings,
                                            backend=backend).metrics()["rms_sprung_acc"]
                simulations += 1
            j = objective(row["table3"])
            row["objective"] = j if math.isfinite(j) else None
            readings.append(row)

    # --- the answer -----------------------------------------------------------------------
    # Every sentence is a search result: "not found in N parameter sets", never "not
    # reachable"; the floor found is an upper bound of the box's true floor.
    gaps = relative_gaps(best_cells)
    reachable = all(g is not None and abs(g) <= REACH_TOLERANCE for g in gaps.values())
    paper_floor = TABLE3["bump"]["adaptive"]
    best_j_final = objective(best_cells)
    worst = max(CELLS, key=lambda c: abs(gaps[c]) if gaps[c] is not None else math.inf)
    sets = evaluations[0]
    tol = f"{100 * REACH_TOLERANCE:g} %"
    floor_gaps = relative_gaps(floor_cells)
    floor_mismatch = None
    if not floor_runs["adaptive/bump"].diverged:
        result = floor_runs["adaptive/bump"]
        acc = result.series["sprung_acc"]
        residual = delay_mismatch_acceleration(result)
        rest = acc - residual
        floor_mismatch = {
            "rms_sprung_acc": rms(acc), "rms_delay_residual": rms(residual),
            "rms_rest": rms(rest),
            "correlation": (float(np.corrcoef(residual, rest)[0, 1])
                            if np.std(residual) > 0 and np.std(rest) > 0 else None)}
    road_name = {"bump": "bump", "iso-c": "C road"}
    broken = []  # the roads on which the best point breaks with < without < passive
    for road in ("bump", "iso-c"):
        a, n = best_cells[f"adaptive/{road}"], best_cells[f"adaptive-nocomp/{road}"]
        if a is not None and n is not None and not a < n < passive[road]:
            broken.append(f"on the {road_name[road]} with compensation {a:.3g}, without "
                          f"{n:.3g}, passive {passive[road]:.3g} m/s²")
    if reachable:
        answer = (f"Reachable: a point found in {sets} parameter sets reproduces all four "
                  f"controlled cells of Table 3 within {tol} (largest gap "
                  f"{100 * gaps[worst]:+.1f} % on {worst}).")
    else:
        answer = (f"Not found in {sets} parameter sets: no point within {tol} of all four "
                  f"controlled cells of Table 3 turned up (a search result, not a proof); the "
                  f"best misses by up to {100 * gaps[worst]:+.1f} % ({worst}; squared "
                  f"relative gap {best_j_final:.3g} against {default_j:.3g} at the "
                  f"stand-ins).")
        others = {c: g for c, g in floor_gaps.items() if c != "adaptive/bump"}
        far = max(others, key=lambda c: math.inf if others[c] is None else abs(others[c]))
        far_text = ("diverges" if others[far] is None
                    else f"misses by {100 * others[far]:+.0f} %")
        if floor_value <= paper_floor:
            answer += (f" The four cells trade against each other: the bump with "
                       f"compensation alone is reachable (a point gives {floor_value:.4g} "
                       f"m/s², below the paper's {paper_floor}), but there {far} {far_text}")
        else:
            answer += (f" Even the bump with compensation alone was not brought down to the "
                       f"paper's {paper_floor}: the lowest found is {floor_value:.4g} m/s² "
                       f"(an upper bound of the box's floor; at that point {far} "
                       f"{far_text})")
        answer += ("; the best point gives up the paper's ordering (" + "; ".join(broken)
                   + ")." if broken else ".")
    findings = []
    findings.append(
        f"Floor: the lowest bump-with-compensation RMS found in {sets} parameter sets is "
        f"{floor_value:.4g} m/s² (e2_theta = {floor_reading}; an upper bound of the box's "
        f"true floor); the paper's {paper_floor} is "
        f"{100 * abs(paper_floor - floor_value) / floor_value:.1f} % "
        + ("below it: not found in this search (a larger budget may lower the floor)."
           if paper_floor < floor_value else "above it: that cell alone is reachable.")
        + " At the floor point the four cells are " + ", ".join(
            f"{c} diverged" if floor_cells[c] is None
            else f"{c} {floor_cells[c]:.4g} ({_percent(floor_gaps[c])})" for c in CELLS) + "."
        + (" The floor point violates Eq. 4: " + ", ".join(k for k, v in
           floor_constraints.items() if not v) + "." if not all(floor_constraints.values())
           else ""))
    findings.append(
        f"Ordering (with < without < passive on both roads) holds at {ordering_count} of "
        f"{finite_count} sampled parameter sets without divergence ({budget} global points "
        f"× {len(box.e2_theta)} readings of Eq. 6, the run without compensation shared by "
        f"the readings; {int(order_any.sum())} of {int(finite_any.sum())} global points "
        f"under at least one reading); both of the paper's ratios of compensation's gain "
        f"({paper_ratio['bump']:.3f} bump, {paper_ratio['iso-c']:.3f} C road) within {tol} "
        f"together with the ordering at {ratio_count} parameter set"
        f"{'' if ratio_count == 1 else 's'}.")
    if broken:
        findings.append("The best point breaks the paper's ordering with < without < "
                        "passive: " + "; ".join(broken) + ".")
    pieces = []
    for label, c, m in (("the best point", "adaptive/bump", mismatch["adaptive/bump"]),
                        ("the best point", "adaptive/iso-c", mismatch["adaptive/iso-c"]),
                        ("the floor point", "adaptive/bump", floor_mismatch)):
        if m is None or (label == "the floor point"
                         and asdict(floor_gains) == asdict(best_gains)):
            continue
        offset = ("the rest of z̈_s offsets part of it"
                  if m["rms_sprung_acc"] < m["rms_delay_residual"]
                  else "the rest of z̈_s adds to it")
        pieces.append(f"at {label}, {c}: residual {m['rms_delay_residual']:.3g}, total "
                      f"{m['rms_sprung_acc']:.3g} (paper {_paper(c)}), rest "
                      f"{m['rms_rest']:.3g}, correlation "
                      f"{_num(m['correlation'], '+.2f')}: {offset}")
    if pieces:
        findings.append(
            "Delay mismatch: the plant receives u(t − τ), so the delayed cancellation leaves "
            "θ[f(t) − f(t − τ)] in z̈_s (RMS in m/s²) — " + "; ".join(pieces)
            + ". total² = residual² + rest² + 2ρ·residual·rest: a residual above the paper's "
            "value does not by itself put that value out of reach.")
    bm = delay_margins(best_gains)
    bad = [c for c, m in bm.items() if m["exceeds_tau"] is False]
    if bad:
        findings.append("At the best point the loop linearised at rest has a delay margin "
                        "below τ = 10 ms for " + ", ".join(
                            f"{c} ({bm[c]['delay_margin']:.3g} s)" for c in bad) + ".")
    unknown = [c for c, m in bm.items() if m.get("computed") is False]
    if unknown:
        findings.append("At the best point the delay margin could not be computed for "
                        + "; ".join(f"{c} ({bm[c]['reason']})" for c in unknown) + ".")
    violated = [f"{c}: {k}" for c, r in runs.items() for k, v in r.constraints().items()
                if not v]
    if violated:
        findings.append("At the best point Eq. 4 is violated (" + "; ".join(violated) + ").")
    edge = [n for n, v in zip(NAMES, best_x, strict=True) if min(v, 1 - v) < 1e-3]
    if edge and best_source != "defaults":
        findings.append("The best point lies on the box's bound in " + ", ".join(
            f"{n} = {float(box.values(best_x)[n]):.4g}" for n in edge)
            + ": the box, not the objective, stops it there.")
    per_reading = {}
    for j, _, reading, _ in finite:
        per_reading[reading] = min(j, per_reading.get(reading, math.inf))
    if len(per_reading) > 1:
        findings.append("Best squared relative gap per reading of Eq. 6: " + ", ".join(
            f"e2_theta = {e}: {j:.4g}" for e, j in per_reading.items()) + ".")

    def ratio_text(row):
        t = row["table3"]
        return ", ".join(
            f"{road_name[road]} {_num(t[f'adaptive/{road}'], '.3g')}/"
            f"{_num(t[f'adaptive-nocomp/{road}'], '.3g')}" for road in ("bump", "iso-c"))
    for label, name in (("best", "The best point"), ("defaults", "The stand-ins")):
        rows = [r for r in readings if r["parameters"] == label]
        findings.append(f"{name} at other delays (another reading of τ; not refitted): "
                        "squared relative gap " + ", ".join(
                            f"{_num(r['objective'], '.3g')} at τ = {1000 * r['tau']:g} ms "
                            f"(with/without: {ratio_text(r)})" for r in rows) + ".")
    shorter = [r for r in readings if r["tau"] != 0.01 and r["objective"] is not None]
    if shorter and math.isfinite(best_j_final):
        top = min(shorter, key=lambda r: r["objective"])
        if top["objective"] < best_j_final:
            t = top["table3"]
            who = ("unrefitted stand-ins" if top["parameters"] == "defaults"
                   else "best point, not refitted,")
            gain = {road: (None if None in (t[f"adaptive/{road}"], t[f"adaptive-nocomp/{road}"])
                           else t[f"adaptive/{road}"] / t[f"adaptive-nocomp/{road}"])
                    for road in ("bump", "iso-c")}
            findings.append(
                f"At τ = {1000 * top['tau']:g} ms the {who} score {top['objective']:.3g}, "
                f"{best_j_final / top['objective']:.1f}× better than the fit at τ = 10 ms "
                f"({best_j_final:.3g}); their ratios of compensation's gain are "
                + ", ".join(f"{_num(gain[road], '.2f')} on the {road_name[road]} (paper "
                            f"{paper_ratio[road]:.3f})" for road in ("bump", "iso-c")) + ".")
    first = sensitivity["first_order"]["objective"]["indices"]
    ranked = sorted(((v, k) for k, v in first.items() if v is not None), reverse=True)
    if ranked:
        findings.append("First-order sensitivity of log10(objective) over the box: "
                        + ", ".join(f"{k} {v:.2f}" for v, k in ranked) + ".")
    oat = sensitivity["one_at_a_time"]
    diverging = []
    for name in NAMES:
        groups: dict[tuple, list] = {}  # the cells that diverge → the values where they do
        for r in oat.get(name, {}).get("points", []):
            if r.get("diverged_cells"):
                groups.setdefault(tuple(r["diverged_cells"]), []).append(r["value"])
        for cells_out, values in groups.items():
            which = ("all four cells" if len(cells_out) == len(CELLS)
                     else ", ".join(cells_out) + " (not the other cells)")
            diverging.append(f"{name} = " + ", ".join(f"{v:.3g}" for v in values)
                             + f": {which}")
    if diverging:
        findings.append("One at a time through the best point, runs diverge at "
                        + "; ".join(diverging) + ".")

    def percent(cells_gaps):
        return {c: None if g is None else 100.0 * g for c, g in cells_gaps.items()}
    default_gaps = percent(relative_gaps(default_cells))
    document = {
        "answer": answer,
        "best": {"parameters": asdict(best_gains), "table3": best_cells,
                 # "gaps" (the key) and "gaps_percent": the same, in percent.
                 "gaps": percent(gaps), "gaps_percent": percent(gaps),
                 "objective": best_j_final if math.isfinite(best_j_final) else None,
                 "source": best_source,
                 "constraints": {c: r.constraints() for c, r in runs.items()},
                 "delay_margin": bm, "delay_mismatch": mismatch},
        "defaults": {"parameters": asdict(defaults), "table3": default_cells,
                     "gaps": default_gaps, "gaps_percent": default_gaps,
                     "objective": default_j if math.isfinite(default_j) else None},
        "paper": {c: _paper(c) for c in CELLS},
        "floor": floor_value,
        "floor_point": {"parameters": asdict(floor_gains), "table3": floor_cells,
                        "gaps_percent": percent(floor_gaps),
                        "constraints": floor_constraints,
                        "delay_margin": delay_margins(floor_gains),
                        "delay_mismatch": {"adaptive/bump": floor_mismatch}},
        "floor_is": "the lowest value found in the search: an upper bound of the box's "
                    "true floor",
        "paper_below_floor": bool(paper_floor < floor_value),
        "best_per_reading": per_reading,
        "reachable": reachable,
        "reach_tolerance_percent": 100 * REACH_TOLERANCE,
        "ordering_and_ratios": ratios,
        "sensitivity": sensitivity,
        "delay_readings": readings,
        "findings": findings,
        "bounds": box.as_dict(),
        "budget": budget, "seed": seed, "sampler": sampler, "starts": starts,
        "local_evaluations": local_evaluations,
        "durations": durations, "backend": backend,
        "evaluations": evaluations[0], "simulations": simulations,
        "seconds": time.perf_counter() - started,
    }
    samples = {"unit": unit.tolist(),
               "parameters": {k: v.tolist() for k, v in params.items()},
               "table3": {e: {c: [None if not math.isfinite(v) else float(v) for v in cells[e][c]]
                              for c in CELLS} for e in box.e2_theta},
               "objective": {e: [None if not math.isfinite(v) else float(v)
                                 for v in global_j[e]] for e in box.e2_theta}}
    return GainFit(document, samples, sources)


def delay_margins(gains: AdaptiveParameters) -> dict:
    """The delay margins of both adaptive laws with ``gains``, linearised at rest
    (:func:`workbench.lti.margins.margin_summary`): per controller ``delay_margin`` [s],
    ``reason`` and ``exceeds_tau`` (the margin above τ = 10 ms).

    A margin that cannot be computed — a law the linearisation refuses there (e.g. θ̂(0)
    on a bound of Eq. 3: its projection moves the memory to first order at rest) or a
    numerical failure — is ``None`` with ``computed: false`` and the reason, never an
    error: the fit's result does not depend on it and is kept.
    """
    from workbench.closed_loop import ClosedLoop
    from workbench.lti.margins import margin_summary
    out = {}
    for c in ("adaptive", "adaptive-nocomp"):
        try:
            m = margin_summary(ClosedLoop.build(c, controller_params=gains))
        except (ValueError, ArithmeticError) as exc:
            reason = (str(exc).splitlines() or [type(exc).__name__])[0]
            out[c] = {"delay_margin": None, "reason": f"not computed: {reason}",
                      "exceeds_tau": None, "computed": False}
            continue
        out[c] = {"delay_margin": m["delay_margin"], "reason": m["reason"],
                  "exceeds_tau": None if m["delay_margin"] is None
                  else m["delay_margin"] > 0.01}
    return out


#: The sources whose code decides the fit's numbers (relative to the package ``workbench/``):
#: the fit, the sweep engine, Table 3's scenarios and values, the parameters, the laws, the
#: models, the loop and its structure, the code generated from the expressions, the
#: simulation (every backend, the sweep's batched lanes) and the C it compiles, the
#: linearisation and the margins with their root finder. What a calibrate run imports
#: beyond these parses, stores or prints (``tests/test_gain_fit.py`` keeps the list whole).
CALIBRATE_SOURCES = ("paper/gain_fit.py", "explore/sweep.py", "paper/table3.py",
                     "paper/published.py", "explore/scenarios.py", "core/params.py",
                     "core/expression.py", "core/numeric_code.py", "core/brent.py",
                     "closed_loop.py", "loop_structure.py", "lti/linear_loop.py", "lti/margins.py",
                     "sim/*.py", "roads/*.py", "controllers/*.py", "models/*.py",
                     "codegen/compiler.py", "codegen/lowering.py", "codegen/casadi_loop.py",
                     "codegen/lane_code.py", "codegen/c/simulate.c",
                     "codegen/c/simulate_lanes.c", "codegen/c/wb_delay_line.h")


def _normalised_source(path) -> bytes:
    """A source's code without what cannot change a number: Python as ``ast.unparse`` of
    its tree without docstrings (comments and layout gone too); C as it is."""
    import ast
    text = path.read_bytes()
    if path.suffix != ".py":
        return text
    tree = ast.parse(text)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) and \
                isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value,
                                                                       str):
            node.body = body[1:] or [ast.Pass()]
    return ast.unparse(tree).encode()


def source_hash() -> str:
    """SHA-256 over :data:`CALIBRATE_SOURCES` (each file's path and normalised code, in
    path order): equal hashes, same code for the fit; a cached result whose hash differs
    from the sources' is stale."""
    import hashlib
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    files = sorted({p for pattern in CALIBRATE_SOURCES for p in root.glob(pattern)
                    if p.is_file()})
    digest = hashlib.sha256()
    for path in files:
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(_normalised_source(path) + b"\0")
    return digest.hexdigest()


def _git_state() -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the git work tree this package runs from (``None, None``
    outside one; :func:`workbench.core.provenance.git_state`). Dirty: a tracked or
    untracked change under ``workbench/``."""
    from workbench.core.provenance import git_state
    state = git_state()
    if state is None:
        return None, None
    return state.commit, state.dirty_under("workbench")


def source_provenance() -> dict:
    """Which code a fit ran: the git commit and whether the package's sources differed
    from it, and :func:`source_hash` (the one that decides staleness)."""
    commit, dirty = _git_state()
    return {"git_commit": commit, "git_dirty": dirty, "source_hash": source_hash(),
            "source_hash_of": list(CALIBRATE_SOURCES)}


def _provenance(command: str, fit: GainFit) -> dict:
    import datetime
    import os
    import platform

    from workbench.core.provenance import version
    return {"command": command, "workbench_version": version(),
            **(fit.sources or source_provenance()),
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "seconds": fit.document["seconds"], "cpus": os.cpu_count(),
            "python": platform.python_version()}


def previous_output(path, kind: str) -> bool:
    """Whether ``path`` is a file ``write_fit`` wrote (``kind``: "out", the JSON, or
    "samples", the ``.npz``): it carries a calibrate provenance."""
    import json
    import zipfile
    try:
        if kind == "out":
            with open(path, encoding="utf-8") as handle:
                document = json.load(handle)
            provenance = document.get("provenance") if isinstance(document, dict) else None
        else:
            with zipfile.ZipFile(path) as archive:
                if "provenance.npy" not in archive.namelist():
                    return False
            with np.load(path, allow_pickle=False) as data:
                provenance = json.loads(str(data["provenance"]))
    except (OSError, ValueError, UnicodeDecodeError, zipfile.BadZipFile, KeyError):
        return False
    return isinstance(provenance, dict) and \
        str(provenance.get("command", "")).startswith("workbench calibrate")


def check_targets(out=None, samples=None) -> None:
    """Refuse (``ValueError``) targets that ``write_fit`` must not write: one path for both,
    something not a regular file, or an existing file that is not a previous calibrate
    output of its kind (the command never replaces a file it did not write)."""
    import os
    from pathlib import Path

    from workbench.core.output_file import check_writable_target
    if out is not None and samples is not None:
        a, b = Path(out), Path(samples)
        same = a.resolve() == b.resolve()
        if not same and a.exists() and b.exists():
            same = os.path.samefile(a, b)
        if same:
            raise ValueError(f"out and samples_out name the same file ({out}): choose two "
                             "paths")
    # The messages name the command's options (--out, --samples-out).
    for path, name, option in ((out, "out", "out"), (samples, "samples", "samples_out")):
        if path is None:
            continue
        if check_writable_target(Path(path), option) is not None and \
                not previous_output(path, name):
            raise ValueError(f"{option}: {path} exists and is not a previous calibrate output "
                             "(no calibrate provenance in it); refusing to replace it (move "
                             "it away or choose another path)")
        parent = Path(path).parent
        if not (parent.is_dir() and os.access(parent, os.W_OK | os.X_OK)):
            raise ValueError(f"{option}: cannot write {path} (its directory {parent} does not "
                             "exist or is not writable)")


def write_fit(fit: GainFit, out=None, samples=None, command: str = "") -> dict:
    """Write the result (JSON, with its provenance: command, version, commit, source hash,
    date) to ``out`` and the global samples (NumPy ``.npz``: ``unit``, and per reading of
    Eq. 6 the four cells) to ``samples`` — both or neither: both temporary files are
    written first, then both moved into place in one block that holds SIGINT and SIGTERM
    back (a failure of the second move puts the first back). Targets as
    :func:`check_targets`. Returns the provenance."""
    import os

    from workbench.core.interruption import deferred_signals
    from workbench.core.json_output import dumps
    from workbench.core.output_file import discard, temporary_file
    check_targets(out, samples)
    provenance = _provenance(command, fit)
    writes = []
    if out is not None:
        text = dumps({"provenance": provenance, **fit.as_dict()}, indent=1) + "\n"
        writes.append((out, lambda handle: handle.write(text), False, "out"))
    if samples is not None:
        arrays = {"unit": np.asarray(fit.samples["unit"], dtype=float),
                  "provenance": np.array(dumps(provenance))}
        for reading, table in fit.samples["table3"].items():
            for cell, values in table.items():
                arrays[f"{reading}:{cell}"] = np.array(
                    [np.nan if v is None else v for v in values], dtype=float)
        writes.append((samples, lambda handle: np.savez_compressed(handle, **arrays), True,
                       "samples_out"))  # the option's name, for a failing disk's line
    temporaries: list[str] = []
    backups: dict = {}
    try:
        for path, write, binary, name in writes:
            temporaries.append(temporary_file(path, write, binary=binary, name=name))
        with deferred_signals():
            check_targets(out, samples)  # again: something may have appeared meanwhile
            done = []
            try:
                for (path, _, _, _), tmp in zip(writes, temporaries, strict=True):
                    existed = os.path.lexists(path)
                    if existed:  # the old file, kept until both are in place
                        try:
                            os.link(path, f"{tmp}.previous")
                            backups[path] = f"{tmp}.previous"
                        except OSError:
                            pass  # no hard links here: the old file cannot come back
                    os.replace(tmp, path)
                    done.append((path, existed))
            except OSError as exc:
                for path, existed in done:  # put the first back: both or neither
                    if path in backups:
                        os.replace(backups.pop(path), path)
                    elif not existed:
                        discard(path)
                raise ValueError(f"cannot write {exc.filename or ''} ({exc.strerror or exc})"
                                 ) from None
    finally:
        for tmp in [*temporaries, *backups.values()]:
            discard(tmp)
    return provenance


def cached_fit() -> tuple[dict, dict]:
    """The shipped full result: ``(document with "provenance", samples)``, the samples as
    ``{"unit": (n, 6) array, "table3": {reading: {cell: array}}}`` (NaN: diverged)."""
    import json
    from importlib import resources
    base = resources.files("workbench.paper")
    document = json.loads((base / CACHED_RESULT).read_text(encoding="utf-8"))
    with (base / CACHED_SAMPLES).open("rb") as handle, np.load(handle) as data:
        samples = {"unit": data["unit"], "table3": {},
                   "provenance": json.loads(str(data["provenance"]))}
        for key in data.files:
            if ":" in key:
                reading, cell = key.split(":", 1)
                samples["table3"].setdefault(reading, {})[cell] = data[key]
    return document, samples
