"""The Table 2 inverse problem as a problem: what is searched, what is run, what is scored.

The pieces every step of :func:`workbench.paper.gain_fit.fit_gains` shares:

* :data:`CELLS`, the four controlled cells of Table 3, and :func:`paper_value`, the paper's
  value of one;
* :class:`FitBox`, the box of controller parameters (Table 2's k1, k2, r, θ_min, θ_max,
  θ̂(0) and the reading of Eq. 6) as a map of the 6-dimensional unit cube, and
  :func:`unit_points`, the cube's scrambled Sobol or LHS points;
* :func:`table3_runs` and :func:`table3_cells`, the four controlled runs of Table 3 with
  given parameters, and :class:`RunSettings`, how every run of a fit is made (backend,
  durations, threads);
* :func:`relative_gaps` and :func:`objective`, the squared relative gap to Table 3 that the
  search minimises.

Examples
--------
>>> box = FitBox()
>>> gains = box.parameters([0.5, 0.5, 0.5, 0.0, 1.0, 0.5], "estimate")
>>> round(gains.k1, 3), gains.r, round(1 / gains.theta_min), round(1 / gains.theta_max)
(10.0, 1e-06, 600, 200)
>>> relative_gaps({"adaptive/bump": 0.0854, "adaptive-nocomp/bump": 0.1688,
...                "adaptive/iso-c": 0.3446, "adaptive-nocomp/iso-c": None})["adaptive/bump"]
0.0
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np

from workbench.controllers.adaptive import ADAPTIVE_RANGES, AdaptiveParameters
from workbench.explore.scenarios import scenarios
from workbench.paper.published import TABLE3
from workbench.roads.catalog import BUMP_DURATION

__all__ = ["CELLS", "NAMES", "REACH_TOLERANCE", "ROADS", "FitBox", "RunSettings", "gaps_percent",
           "objective", "paper_value", "relative_gaps", "reproduces_table3", "table3_cells",
           "table3_runs", "unit_points"]

#: The four controlled cells of Table 3, ``"controller/road"``.
CELLS = ("adaptive/bump", "adaptive-nocomp/bump", "adaptive/iso-c", "adaptive-nocomp/iso-c")
#: Table 3's roads (its columns): the bump of Eq. 20 and the ISO 8608 C road.
ROADS = ("bump", "iso-c")
#: The unit-cube coordinates, in order (θ̂(0) as a fraction of [θ_min, θ_max]).
NAMES = ("k1", "k2", "r", "theta_min", "theta_max", "theta_hat0")
#: "Reachable" means every controlled cell within this relative gap of the paper's value:
#: 5 %, about the passive C road's own gap (−4.4 %) and its seed-to-seed spread (4.1 %).
REACH_TOLERANCE = 0.05


def paper_value(cell: str) -> float:
    """Table 3's published RMS sprung acceleration [m/s²] of ``cell`` (``"controller/road"``).

    Examples
    --------
    >>> paper_value("adaptive/bump")
    0.0854
    """
    controller, road = cell.split("/")
    return TABLE3[road][controller]


def relative_gaps(cells: dict) -> dict[str, float | None]:
    """``(x − x_paper)/x_paper`` of each controlled cell of Table 3.

    Parameters
    ----------
    cells : dict
        RMS sprung acceleration [m/s²] per cell of :data:`CELLS` (None: the run diverged).

    Returns
    -------
    dict
        The relative gap per cell, a fraction (None where the run diverged).
    """
    return {c: None if cells[c] is None else (cells[c] - paper_value(c)) / paper_value(c)
            for c in CELLS}


def gaps_percent(cells: dict) -> dict[str, float | None]:
    """:func:`relative_gaps` in percent (the result's ``gaps`` and ``gaps_percent``)."""
    return {c: None if g is None else 100.0 * g for c, g in relative_gaps(cells).items()}


def reproduces_table3(cells: dict) -> bool:
    """Whether every controlled cell of Table 3 lies within :data:`REACH_TOLERANCE` of the
    paper's value (the result's ``reachable``)."""
    return all(g is not None and abs(g) <= REACH_TOLERANCE for g in relative_gaps(cells).values())


def objective(cells: dict) -> float:
    """The squared relative gap to Table 3's four controlled cells,
    ``Σ ((x − x_paper)/x_paper)²``; ``inf`` if a run diverged.

    Examples
    --------
    >>> objective({"adaptive/bump": 0.0854, "adaptive-nocomp/bump": 0.1688,
    ...            "adaptive/iso-c": 0.3446, "adaptive-nocomp/iso-c": 2 * 0.512})
    1.0
    """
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

    def to_dict(self) -> dict:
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


@dataclass(frozen=True)
class RunSettings:
    """How every simulation of a fit is made: Table 3's scenarios at given durations.

    Attributes
    ----------
    backend : str
        Simulation backend (``"c"``: compiled).
    bump_duration, iso_duration : float
        Durations [s] of the bump (Eq. 20) and of the C road.
    workers : int
        Threads shared by the four runs of one parameter set.
    """

    backend: str
    bump_duration: float
    iso_duration: float
    workers: int

    @property
    def durations(self) -> dict[str, float]:
        """``{road: duration}`` (the result's ``durations``)."""
        return {"bump": self.bump_duration, "iso-c": self.iso_duration}

    def scenario(self, road: str):
        """``(road object, SimulationSettings)`` of Table 3's ``road`` at these durations."""
        return scenarios(self.iso_duration, self.bump_duration)[road]

    def table3_runs(self, gains: AdaptiveParameters) -> dict:
        """:func:`table3_runs` with these settings."""
        return table3_runs(gains, backend=self.backend, bump_duration=self.bump_duration,
                           iso_duration=self.iso_duration, workers=self.workers)

    def table3_cells(self, gains: AdaptiveParameters) -> dict[str, float | None]:
        """:func:`table3_cells` with these settings."""
        return table3_cells(gains, backend=self.backend, bump_duration=self.bump_duration,
                            iso_duration=self.iso_duration, workers=self.workers)

    def rms(self, controller: str, road: str, gains: AdaptiveParameters | None,
            tau: float | None = None) -> float | None:
        """RMS sprung acceleration [m/s²] of one run (None: diverged), on Table 3's
        ``road``, at the scenario's delay or at ``tau`` [s]."""
        from workbench.core.params import SimulationSettings
        from workbench.sim.simulation import simulate
        road_obj, settings = self.scenario(road)
        if tau is not None:
            settings = SimulationSettings(**{**asdict(settings), "tau": tau})
        return simulate(controller, road_obj, None, gains, settings,
                        backend=self.backend).metrics()["rms_sprung_acc"]
