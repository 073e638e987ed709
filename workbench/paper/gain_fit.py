"""The Table 2 inverse problem: which controller parameters, if any, give Table 3's values.

The paper's Table 2 (k1, k2, r, θ_min, θ_max, θ̂(0)) is missing, so the workbench runs on
stand-ins (:class:`workbench.controllers.adaptive.AdaptiveParameters`). This module asks the inverse
question: over a documented box of physically sensible parameters (:class:`FitBox`) and
both readings of Eq. 6 (``e2_theta``: the estimate θ̂, implementable, or the true θ, the
oracle), which point brings the four *controlled* cells of Table 3 — with and without the
delay compensation, on the bump (Eq. 20) and on the C road, the realisation and the
durations of :func:`workbench.explore.scenarios.scenarios` — closest to the published
ones, and can any point reach them?

:func:`fit_gains` is the recipe; its steps live in modules named for what they hold:

1. the problem (:mod:`workbench.paper.fit_problem`): the objective (:func:`objective`), the
   squared relative gap ``Σ ((x − x_paper)/x_paper)²`` over the four cells (a diverged run:
   no value, the point is out), the box as a map of the unit cube, Table 3's runs;
2. the global stage (:func:`~workbench.paper.fit_search.global_stage`): scrambled Sobol (or
   LHS) points of the box's unit cube, every one run on both roads with both controllers
   through :func:`workbench.explore.sweep.run_sweep` (c backend); the adaptive law with
   compensation once per reading of Eq. 6 (without compensation ``e2`` holds no θ, so the
   reading cannot matter there);
3. the local stage (:func:`~workbench.paper.fit_search.refine_per_reading`): bounded
   Nelder–Mead (:func:`scipy.optimize.minimize`) in the unit cube from the best points of
   each reading; the stand-ins compete too (:func:`~workbench.paper.fit_search.pick_best`),
   so the fit is never worse than them;
4. the **floor** (:func:`~workbench.paper.fit_search.floor_candidates`): the same two stages
   on the bump-with-compensation RMS alone — the lowest value found anywhere in the box (a
   search result: an upper bound on the box's infimum);
5. the best point and the floor point re-simulated (:mod:`workbench.paper.fit_points`): their
   cells, gaps, Eq. 4 constraints and delay margins
   (:func:`workbench.lti.margins.margin_summary`), and the decomposition of z̈_s into the
   residual of the delayed cancellation ``θ[f(t) − f(t − τ)]``
   (:func:`workbench.paper.delay_mismatch.delay_mismatch_acceleration`) and the rest;
6. the sensitivity of the gap to each parameter (:mod:`workbench.paper.fit_sensitivity`:
   first-order indices from the samples, and one at a time through the best point);
7. the checks beside the gap (:mod:`workbench.paper.fit_diagnostics`): whether the paper's
   ordering and its ratios of compensation's gain hold at once anywhere in the samples, and
   the best point re-run at shorter delays (what a different reading of τ would give);
8. the answer and the findings (:mod:`workbench.paper.fit_findings`), assembled with the
   numbers into a :class:`GainFit`.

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
The box's points as parameters: :mod:`workbench.paper.fit_problem`'s example.

>>> objective({"adaptive/bump": 0.0854, "adaptive-nocomp/bump": 0.1688,
...            "adaptive/iso-c": 0.3446, "adaptive-nocomp/iso-c": 2 * 0.512})
1.0
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np

from workbench.core.deprecation import renamed_keyword
from workbench.explore.sweep import MAX_WORKERS as SWEEP_MAX_WORKERS
from workbench.paper.fit_diagnostics import delay_readings, ordering_and_ratios, passive_cells
from workbench.paper.fit_findings import answer, findings, format_number
from workbench.paper.fit_points import (
    BestPoint,
    FloorPoint,
    delay_margins,
    floor_point,
    resimulate_best,
)
from workbench.paper.fit_problem import (
    CELLS,
    NAMES,
    REACH_TOLERANCE,
    FitBox,
    RunSettings,
    objective,
    paper_value,
    relative_gaps,
    reproduces_table3,
    table3_cells,
    table3_runs,
    unit_points,
)
from workbench.paper.fit_search import (
    Evaluator,
    StandIns,
    best_per_reading,
    floor_candidates,
    global_stage,
    pick_best,
    refine_per_reading,
    run_stand_ins,
)
from workbench.paper.fit_sensitivity import first_order_sensitivity, one_at_a_time
from workbench.roads.catalog import BUMP_DURATION

__all__ = ["CACHED_RESULT", "CACHED_SAMPLES", "CALIBRATE_SOURCES", "CELLS", "DEFAULT_BUDGET",
           "MAX_BUDGET", "MAX_WORKERS", "NAMES", "REACH_TOLERANCE", "FitBox", "GainFit",
           "cached_fit", "check_targets", "delay_margins", "fit_gains", "objective",
           "previous_output", "relative_gaps", "source_hash", "source_provenance",
           "table3_cells", "table3_runs", "unit_points", "write_fit"]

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
#: The cached full result shipped with the package (``workbench calibrate --out`` at the
#: default budget; its provenance inside) and its global samples (``--samples-out``).
CACHED_RESULT = "data/gain_fit.json"
CACHED_SAMPLES = "data/gain_fit_samples.npz"


@dataclass
class GainFit:
    """The result of :func:`fit_gains` (:meth:`to_dict` is the ``calibrate --json``)."""

    document: dict
    samples: dict = field(repr=False)
    #: :func:`source_provenance` when the fit started (written into the provenance).
    sources: dict = field(default_factory=dict, repr=False)

    def to_dict(self, samples: bool = False) -> dict:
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
            lines.append(f"| {c} | {paper_value(c):.4f} | {format_number(std)} | "
                         f"{format_number(ours)} | {format_number(best['gaps'][c], '+.1f')} % |")
        p = best["parameters"]
        lines += ["", f"Best point ({best['source']}, objective "
                  f"{format_number(best['objective'], '.4g')}; stand-ins "
                  f"{format_number(d['defaults']['objective'], '.4g')}): k1 = {p['k1']:.5g}, "
                  f"k2 = {p['k2']:.5g}, r = {p['r']:.3g}, θ_min = 1/{1 / p['theta_min']:.1f}, "
                  f"θ_max = 1/{1 / p['theta_max']:.1f}, θ̂(0) = 1/{1 / p['theta_hat0']:.1f}, "
                  f"e2_theta = {p['e2_theta']}."]
        lines += [f"- {f}" for f in d["findings"]]
        lines += ["", f"{d['evaluations']} parameter sets ({d['simulations']} simulations) "
                  f"in {d['seconds']:.0f} s."]
        return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class _Settings:
    """:func:`fit_gains`'s arguments, checked, with their defaults filled in."""

    box: FitBox
    budget: int
    seed: int
    sampler: str
    starts: int
    local_evaluations: int
    oat_points: int
    runs: RunSettings

    @property
    def refinements(self) -> int:
        """Local refinements of the search: ``starts`` of the objective and one of the
        floor per reading of Eq. 6 (none with ``starts`` = 0)."""
        return (self.starts + (self.starts > 0)) * len(self.box.e2_theta)


def _checked_settings(budget, seed, box, sampler, starts, local_evaluations, oat_points,
                      backend, bump_duration, iso_duration, threads) -> _Settings:
    """:func:`fit_gains`'s arguments checked before any run (``ValueError`` naming the
    first bad one) and completed with their defaults."""
    import os

    from workbench.roads.profiles import DEFAULT_ISO_DURATION
    box = box or FitBox()
    iso_duration = DEFAULT_ISO_DURATION if iso_duration is None else iso_duration
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or \
            not 4 <= budget <= MAX_BUDGET:
        raise ValueError(f"budget must be an integer in [4, {MAX_BUDGET}] (got {budget!r})")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"sample_seed must be an integer >= 0 (got {seed!r})")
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
    if threads is not None and (isinstance(threads, bool) or not isinstance(
            threads, (int, np.integer)) or not 1 <= threads <= MAX_WORKERS):
        raise ValueError(f"threads must be an integer in [1, {MAX_WORKERS}] (got "
                         f"{threads!r}): threads beyond the cores gain nothing, and each "
                         "holds its own run's arrays")
    threads = int(threads or min(os.cpu_count() or 1, MAX_WORKERS))
    return _Settings(box=box, budget=int(budget), seed=int(seed), sampler=sampler,
                     starts=starts, local_evaluations=local_evaluations,
                     oat_points=oat_points,
                     runs=RunSettings(backend=backend, bump_duration=bump_duration,
                                      iso_duration=iso_duration, workers=threads))


class _Progress:
    """What a fit tells on stderr when asked: a line per step (``say``) and one bar over
    the local stage's evaluations (``tick``)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self._bar = None

    def say(self, message: str) -> None:
        if self.enabled:
            print(f"calibrate: {message}", file=sys.stderr, flush=True)

    def open_bar(self, total: int) -> None:
        if self.enabled:
            from tqdm import tqdm
            self._bar = tqdm(total=total, desc="calibrate: local stage", unit="eval")

    def tick(self) -> None:
        if self._bar is not None:
            self._bar.update()

    def close_bar(self) -> None:
        if self._bar is not None:
            self._bar.close()


def fit_gains(budget: int = DEFAULT_BUDGET, sample_seed: int | None = None, *,
              box: FitBox | None = None, sampler: str = "sobol", starts: int = 2,
              local_evaluations: int | None = None, oat_points: int = 9, backend: str = "c",
              bump_duration: float = BUMP_DURATION, iso_duration: float | None = None,
              threads: int | None = None, progress: bool = False, seed: int | None = None,
              workers: int | None = None) -> GainFit:
    """Search the box for the parameters that reproduce Table 3's controlled cells.

    Parameters
    ----------
    budget : int
        Points of the global stage (each: 3 runs per road; a power of 2 keeps Sobol
        balanced), 4 to :data:`MAX_BUDGET`.
    sample_seed : int
        Seed of the sampler (scrambling), default 0: the whole fit is deterministic for
        it.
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
    threads : int, optional
        Threads (default: the number of cores), 1 to :data:`MAX_WORKERS`: the runs
        release the GIL, so more threads than cores gain nothing, and each holds its own
        run's arrays.
    progress : bool
        Progress bars on stderr.
    seed, workers
        The former names of ``sample_seed`` and ``threads`` (deprecated until 0.3.0).

    Returns
    -------
    GainFit

    Notes
    -----
    The steps, in order (the module's docstring says what each one serves): the global
    stage; the local refinement per reading of Eq. 6, the stand-ins competing; the floor's
    refinement; the best point and the floor point re-simulated (Eq. 4, delay margins,
    delay mismatch); the sensitivity; the paper's ordering and ratios in the samples; the
    other delays; the answer and findings.
    """
    started = time.perf_counter()
    sample_seed = renamed_keyword("fit_gains", "seed", seed, "sample_seed", sample_seed)
    threads = renamed_keyword("fit_gains", "workers", workers, "threads", threads)
    plan = _checked_settings(budget, 0 if sample_seed is None else sample_seed, box, sampler,
                             starts, local_evaluations, oat_points, backend, bump_duration,
                             iso_duration, threads)
    sources = source_provenance()  # of the code that runs now, not at the end
    report = _Progress(progress)
    box, runs = plan.box, plan.runs

    # The search: the box's points, their refinements (the stand-ins compete), the floor's.
    sampled = global_stage(box, plan.budget, plan.sampler, plan.seed, runs, progress=progress,
                           say=report.say)
    evaluator = Evaluator(box, runs)
    report.open_bar(plan.refinements * plan.local_evaluations)
    candidates = refine_per_reading(sampled, evaluator, plan.starts, plan.local_evaluations,
                                    report.tick)
    stand_ins = run_stand_ins(box, runs)
    candidates += stand_ins.candidates()
    chosen = pick_best(candidates)
    floors = floor_candidates(sampled, evaluator, plan.starts, plan.local_evaluations,
                              report.tick)
    report.close_bar()

    # What is reported: the two points re-simulated, the sensitivity, the checks.
    best = resimulate_best(chosen, box, stand_ins.gains, runs, report.say)
    floor = floor_point(floors, best, box, runs, report.say)
    sensitivity = {"first_order": first_order_sensitivity(sampled),
                   "one_at_a_time": one_at_a_time(best.unit, best.reading, box, evaluator,
                                                  plan.oat_points, report.say)}
    passive = passive_cells(runs, report.say)
    ratios = ordering_and_ratios(sampled, box, passive, best.cells)
    delays = delay_readings(best.gains, stand_ins.gains, runs, report.say)

    evaluations = plan.budget * len(box.e2_theta) + evaluator.evaluations
    simulations = (sampled.simulations + evaluator.simulations + stand_ins.simulations
                   + best.simulations + floor.simulations + len(passive)
                   + len(CELLS) * len(delays))
    per_reading = best_per_reading(candidates)
    document = _document(
        plan, best=best, stand_ins=stand_ins, floor=floor, per_reading=per_reading,
        ratios=ratios, sensitivity=sensitivity, delays=delays,
        answer=answer(best, stand_ins, floor, passive, evaluations),
        findings=findings(best, floor, box, passive, ratios, sensitivity, delays, per_reading,
                          evaluations),
        evaluations=evaluations, simulations=simulations, started=started)
    return GainFit(document, sampled.samples(), sources)


def _document(plan: _Settings, *, best: BestPoint, stand_ins: StandIns, floor: FloorPoint,
              per_reading: dict, ratios: dict, sensitivity: dict, delays: list, answer: str,
              findings: list, evaluations: int, simulations: int, started: float) -> dict:
    """The result (``calibrate --json``) from the steps' outputs, in its documented order.

    Parameters
    ----------
    plan : _Settings
        The fit's settings (``bounds``, ``budget`` … ``backend``).
    best, stand_ins, floor
        The best point, the stand-ins and the floor point.
    per_reading : dict
        The best objective per reading of Eq. 6.
    ratios, sensitivity, delays
        The paper's ordering and ratios, the sensitivity, the other delays.
    answer, findings
        The text.
    evaluations, simulations : int
        Parameter sets and runs of the whole fit.
    started : float
        ``time.perf_counter()`` at the start (``seconds``).

    Returns
    -------
    dict
    """
    paper_floor = paper_value("adaptive/bump")
    return {
        "answer": answer,
        "best": best.to_dict(),
        "defaults": stand_ins.to_dict(),
        "paper": {c: paper_value(c) for c in CELLS},
        "floor": floor.value,
        "floor_point": floor.to_dict(),
        "floor_is": "the lowest value found in the search: an upper bound of the box's "
                    "true floor",
        "paper_below_floor": bool(paper_floor < floor.value),
        "best_per_reading": per_reading,
        "reachable": reproduces_table3(best.cells),
        "reach_tolerance_percent": 100 * REACH_TOLERANCE,
        "ordering_and_ratios": ratios,
        "sensitivity": sensitivity,
        "delay_readings": delays,
        "findings": findings,
        "bounds": plan.box.to_dict(),
        # "seed": the former key of "sample_seed", kept until 0.3.0 (the changelog).
        "budget": plan.budget, "sample_seed": plan.seed, "seed": plan.seed,
        "sampler": plan.sampler,
        "starts": plan.starts, "local_evaluations": plan.local_evaluations,
        "durations": plan.runs.durations, "backend": plan.runs.backend,
        "evaluations": evaluations, "simulations": simulations,
        "seconds": time.perf_counter() - started,
    }


#: The sources whose code decides the fit's numbers (relative to the package ``workbench/``):
#: the fit (this recipe and the modules of its steps), the sweep engine, Table 3's
#: scenarios and values, the parameters, the laws, the models, the loop and its structure,
#: the code generated from the expressions, the simulation (every backend, the sweep's
#: batched lanes) and the C it compiles, the linearisation and the margins with their root
#: finder. What a calibrate run imports beyond these parses, stores or prints
#: (``tests/test_gain_fit.py`` keeps the list whole).
CALIBRATE_SOURCES = ("paper/gain_fit.py", "paper/fit_problem.py", "paper/fit_search.py",
                     "paper/fit_points.py", "paper/fit_sensitivity.py",
                     "paper/fit_diagnostics.py", "paper/fit_findings.py", "explore/sweep.py",
                     "paper/table3.py", "paper/published.py", "paper/delay_mismatch.py",
                     "explore/scenarios.py",
                     "core/params.py", "core/expression.py", "core/numeric_code.py",
                     "core/brent.py", "closed_loop.py", "loop_structure.py",
                     "lti/linear_loop.py", "lti/margins.py",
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
        text = dumps({"provenance": provenance, **fit.to_dict()}, indent=1) + "\n"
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
