"""Many runs of one structure of loop in one call of the compiled C: a batch of lanes.

A sweep's runs differ in their numbers — the plant's and the controller's parameters, the
delay — but share a structure, a road and a reference. :func:`simulate_batch` runs a list
of such loops through ``wb_simulate_lanes`` of the ``c`` backend's library
(``workbench/codegen/c/simulate_lanes.c``): each lane is one run of the discrete-time
contract, exactly the operations of the single compiled run (``wb_simulate``) in the same
order, evaluated side by side by SIMD instructions, with the GIL released (ctypes). A lane
keeps no samples, only the one-pass :class:`workbench.sim.metrics.Reductions` of its run,
from which :func:`workbench.sim.metrics.metrics_from_reductions` gives the same metrics as
``simulate(...).metrics()`` — a lane's memory does not grow with the duration. What does
is shared by the lanes: the road at the RK4 stage times and the reference at the control
instants; :func:`batch_bytes` estimates a batch's peak (those, and each call's delay and
comfort-window rings, which grow with τ and 1 s/dt) and :func:`simulate_batch` refuses one
that exceeds the memory budget before it allocates anything
(:func:`workbench.core.memory.require_fits`).

Examples
--------
>>> from workbench.closed_loop import ClosedLoop
>>> from workbench.core.params import SimulationSettings
>>> from workbench.models.quarter_car_declaration import QuarterCarParameters
>>> loops = [ClosedLoop.build("adaptive", plant_params=QuarterCarParameters(m_s=m),
...                           settings=SimulationSettings(duration=0.5)) for m in (250, 450)]
>>> [run.diverged for run in simulate_batch(loops, "bump")]  # doctest: +SKIP
[False, False]
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from workbench.core.params import DIVERGENCE_BOUND
from workbench.sim.comfort import weighting_available, wk_sections
from workbench.sim.metrics import (
    METRIC_KEYS,
    SETTLING_FRACTION,
    Reductions,
    constraints_from_reductions,
    metrics_from_reductions,
    mtvv_window_samples,
)

__all__ = ["LANES", "LaneRun", "batch_bytes", "lanes_per_call", "simulate_batch"]

#: Lanes per call of the C loop: the lanes' state and parameters (~0.4 kB each for the
#: paper's loop) stay in the core's L2 cache; longer batches are split into calls of this
#: many (fewer when the comfort window's ring or the delay lines would exceed
#: :data:`RING_BYTES`).
LANES = 128
#: Most bytes of one call's comfort-window ring (``window`` rows of lanes: 10,000 samples
#: of 1 s at dt = 1e-4 s, 80 kB a lane), and of its delay lines (``max d`` rows of lanes);
#: a single lane may need more (then a call has one lane, and :func:`batch_bytes` counts it).
RING_BYTES = 64 * 2**20
#: Second-order sections of the comfort weighting the C loop applies (``WB_SECTIONS``).
SECTIONS = 4


@dataclass(frozen=True)
class LaneRun:
    """One run of a batch: what a sweep keeps of a :class:`SimulationResult`.

    Attributes
    ----------
    loop : ClosedLoop
    road : Road
    reductions : Reductions
    steps : int
        Samples taken (fewer than the settings' steps if the run diverged).
    final_state : numpy.ndarray
    diverged_at : float or None
    """

    loop: object
    road: object
    reductions: Reductions
    steps: int
    final_state: np.ndarray
    diverged_at: float | None

    @property
    def diverged(self) -> bool:
        return self.diverged_at is not None

    def metrics(self) -> dict[str, float | None]:
        """As :meth:`SimulationResult.metrics`."""
        if self.diverged:
            return dict.fromkeys(METRIC_KEYS, None)
        return metrics_from_reductions(self.reductions, self.loop, self.road)

    def constraints(self) -> dict[str, bool]:
        """As :meth:`SimulationResult.constraints`."""
        if self.diverged:
            return {"tire_load": False, "suspension_travel": False}
        return constraints_from_reductions(self.reductions, self.loop)


def _common(loops) -> tuple:
    """What the lanes of one call must share; ``ValueError`` if they do not."""
    from workbench.codegen.compiler import library_identity
    first = loops[0]
    key = library_identity(first)  # the structure and dt: one compiled library
    settings = first.settings
    for loop in loops[1:]:
        s = loop.settings
        if library_identity(loop) != key:
            raise ValueError("simulate_batch: every loop of a batch must have the same "
                             "structure (plant, controller, dt)")
        if (s.steps, s.steps_per_control, s.control_period) != (
                settings.steps, settings.steps_per_control, settings.control_period):
            raise ValueError("simulate_batch: every loop of a batch must have the same "
                             "duration, dt and control period")
    return key, settings


def lanes_per_call(window_rows: int, ring_rows: int) -> int:
    """Lanes of one call of the C loop whose comfort window holds ``window_rows`` samples
    and whose delay lines ``ring_rows`` commands: :data:`LANES`, fewer so that neither
    ring exceeds :data:`RING_BYTES` (at least one)."""
    return max(1, min(LANES, RING_BYTES // (8 * max(1, window_rows)),
                      RING_BYTES // (8 * max(1, ring_rows))))


def batch_bytes(steps: int, periods: int, window_rows: int, delay: int, lanes: int
                ) -> tuple[float, str]:
    """Peak bytes of a batch of ``lanes`` runs of ``steps`` RK4 steps, ``periods`` control
    periods, a comfort window of ``window_rows`` samples and delays of at most ``delay``
    control periods, and the parameters that size it (``"duration/dt"`` or, when the
    delay lines dominate, ``"tau/control_period"``).

    The road and the reference are sampled once for all lanes
    (:data:`~workbench.core.memory.BYTES_PER_BATCH_STEP`,
    :data:`~workbench.core.memory.BYTES_PER_CONTROL_PERIOD`); each call of
    :func:`lanes_per_call` lanes allocates its rings (8 bytes per row and lane); every
    lane keeps :data:`~workbench.core.memory.BYTES_PER_LANE`.
    """
    from workbench.core.memory import (
        BYTES_PER_BATCH_STEP,
        BYTES_PER_CONTROL_PERIOD,
        BYTES_PER_LANE,
    )
    ring_rows = max(1, delay)
    per_call = min(lanes, lanes_per_call(window_rows, ring_rows))
    shared = BYTES_PER_BATCH_STEP * steps + BYTES_PER_CONTROL_PERIOD * periods
    rings = 8.0 * per_call * (max(1, window_rows) + ring_rows)
    delay_lines = 8.0 * per_call * ring_rows
    parameters = "tau/control_period" if delay_lines > shared else "duration/dt"
    return shared + rings + BYTES_PER_LANE * lanes, parameters


def simulate_batch(loops, road, reference=None) -> list[LaneRun]:
    """Run ``loops`` (one structure, duration and control period) on one road.

    Parameters
    ----------
    loops : sequence of ClosedLoop
        They may differ in every number: plant and controller parameters, τ.
    road : str or Road
    reference : Reference or str, optional
        ``x1r(t)`` (default 0), common to the lanes.

    Returns
    -------
    list of LaneRun
        In the order of ``loops``; each equal to ``simulate(loop, road, backend="c")``'s
        metrics and constraints (to rounding: sums are accumulated in time order here,
        pairwise by numpy there).
    """
    from workbench.codegen.compiler import build_library
    from workbench.core.memory import require_fits
    from workbench.roads.profiles import make_road
    from workbench.sim.simulation import Reference, _road_samples

    loops = list(loops)
    if not loops:
        return []
    _, settings = _common(loops)
    road = make_road(road, duration=settings.duration) if isinstance(road, str) else road
    if not isinstance(reference, Reference):
        reference = Reference(0 if reference is None else reference)
    rows = min(mtvv_window_samples(settings.dt), settings.steps)
    ring_rows = max(1, max(loop.delay_steps for loop in loops))
    periods = -(-settings.steps // settings.steps_per_control)
    needed, parameters = batch_bytes(settings.steps, periods, rows, ring_rows, len(loops))
    require_fits(needed, parameters, f"a batch of {len(loops)} runs of {settings.steps} RK4 "
                 f"steps with delays of up to {ring_rows} control periods")
    samples = _road_samples(road, settings)
    refs = reference.at_control_instants(settings)
    library = build_library(loops[0])
    structure = loops[0].structure
    n = structure.sizes
    outputs = structure.outputs
    bounded = np.zeros(n["nx"], dtype=np.intc)
    bounded[list(structure.bounded)] = 1
    tracked = -1 if structure.tracked is None else structure.tracked
    runs: list[LaneRun] = []
    most = lanes_per_call(rows, ring_rows)
    # The calls share the loops evenly (157 loops: 79 + 78, not 128 + 29): a call of few
    # lanes spends more per lane on the loop around them.
    lanes = -(-len(loops) // -(-len(loops) // most))
    for first in range(0, len(loops), lanes):
        part = loops[first:first + lanes]
        runs.extend(_call(library, part, road, reference, samples.matrix, refs, settings, n,
                          outputs, bounded, tracked))
    return runs


def _call(library, loops, road, reference, roads, refs, settings, n, outputs, bounded,
          tracked
          ) -> list[LaneRun]:
    """One call of ``wb_simulate_lanes`` over ``loops``."""
    lanes = len(loops)
    double_p, int_p = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    p = np.ascontiguousarray(np.stack([loop.parameter_vector for loop in loops], axis=1))
    memory = np.zeros((max(n["nm"], 1), lanes))
    for j, loop in enumerate(loops):
        memory[:n["nm"], j] = loop.numbers.initial
    delays = np.array([loop.delay_steps for loop in loops], dtype=np.intc)
    stride = max(1, int(delays.max()))
    ring = np.zeros(stride * lanes)
    work = np.zeros(library.wb_lanes_work_size(lanes))
    reductions = np.zeros((2 * n["ny"] + 6, lanes))
    dt = settings.dt
    weighted = weighting_available(dt)
    sections = np.tile([1.0, 0.0, 0.0, 1.0, 0.0, 0.0], (SECTIONS, 1))  # identity sections
    if weighted:
        sos = wk_sections(dt)
        if len(sos) > SECTIONS:
            raise ValueError(f"simulate_batch: at most {SECTIONS} sections of the comfort "
                             f"weighting (got {len(sos)})")
        sections[:len(sos)] = sos
    window = mtvv_window_samples(dt) if weighted else 1
    # Slot k mod window of sample k: a run shorter than the window needs only its samples.
    window_ring = np.zeros(min(window, settings.steps) * lanes)
    steps = np.zeros(lanes, dtype=np.intc)
    final = np.zeros((n["nx"], lanes))
    status = library.wb_simulate_lanes(
        lanes, settings.steps, settings.steps_per_control, settings.control_period,
        delays.ctypes.data_as(int_p), p.ctypes.data_as(double_p),
        memory.ctypes.data_as(double_p), roads.ctypes.data_as(double_p),
        refs.ctypes.data_as(double_p), ring.ctypes.data_as(double_p), stride,
        bounded.ctypes.data_as(int_p), tracked, outputs.index("sprung_acc"),
        SETTLING_FRACTION, int(weighted), sections.ctypes.data_as(double_p), window,
        window_ring.ctypes.data_as(double_p), work.ctypes.data_as(double_p),
        reductions.ctypes.data_as(double_p), steps.ctypes.data_as(int_p),
        final.ctypes.data_as(double_p))
    if status < 0:
        # Lane -status - 1's law gave a non-finite output (the contract's rule): the single
        # run of that loop is the lane, so it raises the error naming the output and the
        # instant, as every backend does.
        from workbench.sim.simulation import simulate
        failed = loops[-status - 1]
        simulate(failed, road, backend="c", reference=reference)
        raise ValueError(f"controller {failed.controller.name}: its law failed in a batched "
                         "run but not alone (a bug of the batched loop)")
    ny = n["ny"]
    limit = np.where(bounded == 1, DIVERGENCE_BOUND, np.finfo(float).max)
    out = []
    for j, loop in enumerate(loops):
        state = final[:, j].copy()
        count = int(steps[j])
        # As the single run: diverged if it stopped early or its last state is not sane.
        with np.errstate(invalid="ignore"):
            sane = bool(np.all(np.abs(state) <= limit))
        diverged_at = None if count == settings.steps and sane else count * settings.dt
        reduced = Reductions(
            samples=count,
            sum_squares={name: float(reductions[i, j]) for i, name in enumerate(outputs)},
            max_abs={name: float(reductions[ny + i, j]) for i, name in enumerate(outputs)},
            settle_index=int(reductions[2 * ny, j]),
            tracking_sum_squares=None if tracked < 0 else float(reductions[2 * ny + 1, j]),
            **dict(zip(("weighted_sum_squares", "weighted_sum_fourth", "weighted_max_abs",
                        "weighted_window_max"),
                       (float(v) if weighted else None for v in reductions[2 * ny + 2:, j]),
                       strict=True)))
        out.append(LaneRun(loop=loop, road=road, reductions=reduced, steps=count,
                           final_state=state, diverged_at=diverged_at))
    return out
