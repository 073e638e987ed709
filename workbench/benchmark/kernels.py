"""Speed benchmarks: ``workbench bench``.

The problem: the 5 s bump run of Table 3 (50,000 RK4 steps of 0.1 ms, the adaptive
controller with compensation every step, τ = 10 ms). Measured, each the median of
``repeat`` runs with start-up (code generation, compilation, lambdify) excluded:

* the three backends of :func:`workbench.sim.simulation.simulate` (``wall_seconds``);
* a hand-written C loop of the same simulation (``workbench/codegen/c/reference_loop.c``): the
  yardstick for the generated code;
* scipy's ``solve_ivp`` (RK45, rtol 1e-8) on the same problem: solve_ivp knows no delay or
  sampled controller, so it integrates one control period at a time with the command held
  (the delay line in Python) — measured on 0.5 s and scaled ×10 (stated in the output);
* jitcdde, if installed (``pip install '.[bench]'``), on the same loop as a delay equation;
* the embedded controller step (``wb_controller_step``) in ns per call, inside a C loop, in
  double and float.
"""

from __future__ import annotations

import ctypes
import os
import statistics
import string
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from workbench.codegen.compiler import compiler_command, load_shared, template
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.expression import as_expression
from workbench.core.params import SimulationSettings, delay_steps
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.paper.published import PROPOSED
from workbench.sim.simulation import RoadSamples, simulate

__all__ = ["format_benchmark", "run_benchmark"]


class _ReferenceParameters(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in (
        "m_s", "m_u", "k_s", "delta_s", "k_u", "c_s", "c_u", "k1", "k2", "r", "theta_min",
        "theta_max", "dt", "control_period")]


def _handwritten(settings: SimulationSettings, repeat: int) -> tuple[float, float]:
    """Median wall time of the hand-written C loop, and its RMS sprung acceleration."""
    from workbench.roads.profiles import Bump
    library = load_shared(template("reference_loop.c"), "wb_reference",
                          flags=("-O3", "-march=native", "-std=c99", "-fPIC", "-shared"))
    function = library.wb_reference_simulate
    function.restype = ctypes.c_int
    v, g = QuarterCarParameters(), AdaptiveParameters()
    p = _ReferenceParameters(*(getattr(v, n) for n in ("m_s", "m_u", "k_s", "delta_s", "k_u",
                                                       "c_s", "c_u")),
                             *(getattr(g, n) for n in ("k1", "k2", "r", "theta_min",
                                                       "theta_max")),
                             settings.dt, settings.control_period)
    roads = RoadSamples.from_road(Bump(), settings).matrix
    n, d = settings.steps, delay_steps(settings)
    double_p = ctypes.POINTER(ctypes.c_double)
    walls, samples = [], None
    for _ in range(repeat):
        # Timed like the c backend's run: output arrays allocated inside.
        start = time.perf_counter()
        ring, samples, final = np.zeros(max(d, 1)), np.empty((11, n)), np.zeros(4)
        function(ctypes.byref(p), n, settings.steps_per_control, d,
                 ctypes.c_double(g.theta_hat0), roads.ctypes.data_as(double_p),
                 ring.ctypes.data_as(double_p), samples.ctypes.data_as(double_p),
                 final.ctypes.data_as(double_p))
        walls.append(time.perf_counter() - start)
    return statistics.median(walls), float(np.sqrt(np.mean(samples[9] ** 2)))


def _solve_ivp(seconds: float = 0.5) -> tuple[float, float]:
    """Wall time of solve_ivp on ``seconds`` of the same closed loop, one call per period."""
    from scipy.integrate import solve_ivp

    from workbench.closed_loop import ClosedLoop
    from workbench.codegen import lowering
    from workbench.roads.profiles import Bump
    from workbench.sim.delay_line import DelayLine
    settings = SimulationSettings(duration=seconds)
    loop = ClosedLoop.build(PROPOSED, settings=settings)
    rhs = lowering.plant_function(loop)
    control = lowering.control_function(loop)  # -> [u, theta_hat_next, signals...]
    bump, period = Bump(), settings.control_period
    line, memory = DelayLine(loop.delay_steps), list(loop.law.initial)
    nm = len(memory)
    x = np.zeros(len(loop.plant.states))
    start = time.perf_counter()
    for k in range(settings.steps):
        out = control(*x, 0.0, 0.0, 0.0, period * line.in_flight, line.oldest(), *memory)
        applied = line.exchange(out[0])

        def f(t, y, applied=applied):
            q, qdot = bump.evaluate(np.array([t]))
            return rhs(*y, applied, q[0], qdot[0])
        x = solve_ivp(f, (k * period, (k + 1) * period), x, method="RK45", rtol=1e-8,
                      atol=1e-12).y[:, -1]
        memory = list(out[1:1 + nm])
    return time.perf_counter() - start, seconds


def _jitcdde(samples_every: int = 10) -> dict | None:
    """jitcdde (if installed) on the same closed loop as a continuous-time delay equation.

    States x, the compensation integral (İ = u(t) − u(t − τ)) and θ̂ (the projection never
    acts on this run: θ̂ stays inside its bounds); the control law and the plant are the
    model's sympy expressions, converted to symengine. The bump is given to jitcdde with
    its ``conditional`` (its smooth switch): the one place a formula is restated here, for
    a foreign tool. Adaptive Bogacki-Shampine, rtol 1e-8, output every
    ``samples_every`` steps of 0.1 ms. Returns None if jitcdde is not installed.
    """
    try:
        import symengine as se
        from jitcdde import jitcdde, t, y
        from jitcxde_common.symbolic import conditional
    except ImportError:
        return None
    import sympy as sp

    from workbench.closed_loop import ClosedLoop
    from workbench.codegen.lowering import exact_values
    from workbench.controllers import backstepping
    from workbench.controllers.controller import I, x1r, x1r_ddot, x1r_dot
    from workbench.models import quarter_car as model
    from workbench.roads.profiles import Bump

    g, settings = AdaptiveParameters(), SimulationSettings()
    tau = settings.tau
    values = exact_values(ClosedLoop.build(PROPOSED, settings=settings).values)
    exprs = backstepping.control_expressions(True, True, "estimate")
    placeholders = [sp.Symbol(f"Y{i}") for i in range(6)]
    signals = {**dict(zip(model.STATES, placeholders[:4], strict=True)),
               I: placeholders[4], backstepping.theta_hat: placeholders[5],
               x1r: 0, x1r_dot: 0, x1r_ddot: 0}

    def lower(expr, delayed=False, extra=None):
        e = as_expression(expr, "expression").xreplace(values).xreplace(signals)
        converted = se.sympify(e)  # a sympy object (as_expression above), not text
        mapping = {se.Symbol(f"Y{i}"): (y(i, t - tau) if delayed else y(i)) for i in range(6)}
        mapping.update(extra or {})
        return converted.subs(mapping)

    bump = Bump()
    omega = np.pi / bump.length

    def inside(value):
        return conditional(t, bump.start, 0, conditional(t, bump.start + bump.length, value, 0))
    q = inside(bump.height * se.sin(omega * (t - bump.start)))
    qdot = inside(bump.height * omega * se.cos(omega * (t - bump.start)))
    arriving = conditional(t, tau, 0, lower(exprs.u, delayed=True))  # nothing before t = τ
    road = {se.Symbol("Q"): q, se.Symbol("QD"): qdot, se.Symbol("UA"): arriving}
    plant = [lower(e.subs({model.q: sp.Symbol("Q"), model.qdot: sp.Symbol("QD"),
                                       model.u_delayed: sp.Symbol("UA")}), extra=road)
             for e in model.plant_rhs()]
    rate = lower(backstepping.adaptive_rate_raw(exprs.e2, exprs.u))
    f = [*plant, lower(exprs.u) - arriving, rate]
    start = time.perf_counter()
    dde = jitcdde(f, max_delay=tau, verbose=False)
    dde.constant_past([0, 0, 0, 0, 0, g.theta_hat0])
    dde.compile_C(simplify=False, do_cse=True, verbose=False)
    compile_seconds = time.perf_counter() - start
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dde.set_integration_parameters(rtol=1e-8, atol=1e-10, max_step=1e-3)
        dde.adjust_diff()
    times = np.arange(1, settings.steps + 1)[samples_every - 1::samples_every] * settings.dt
    start = time.perf_counter()
    z_s = np.array([dde.integrate(time_)[0] for time_ in times])
    seconds = time.perf_counter() - start
    reference = simulate(PROPOSED, "bump", settings=settings)
    ours = np.append(reference.z_s, reference.final_state[0])[samples_every::samples_every]
    return {"seconds": seconds, "compile_seconds": compile_seconds,
            "z_s_gap": float(np.max(np.abs(z_s - ours)) / np.max(np.abs(ours)))}


def _controller_step_ns(loop, calls: int = 10_000_000) -> dict[str, float]:
    """ns per ``wb_controller_step`` call of ``loop``'s package inside a C loop, double
    and float."""
    from workbench.codegen.package import write_package
    out = {}
    compiler = compiler_command()
    with tempfile.TemporaryDirectory() as tmp:
        for real in ("double", "float"):
            # A package has one precision (mixing them is a build error): one per real.
            package = write_package(Path(tmp) / f"pkg-{real}", loop, real, prefix="wb")
            bench = package / "bench.c"
            bench.write_text(string.Template(template("bench_controller.c"))
                             .substitute(CALLS=str(calls)))  # (the package's prefix: wb)
            exe = package / f"bench_{real}"
            subprocess.run([*compiler, "-O3", "-march=native", "-std=c99",
                            "-o", str(exe), str(bench),
                            str(package / "wb_controller.c"),
                            str(package / "wb_control_gen.c"), "-lm"],
                           check=True, capture_output=True)
            text = subprocess.run([str(exe)], check=True, capture_output=True,
                                  text=True).stdout
            out[real] = float(text.split("ns_per_call=")[1].split()[0])
    return out


def run_benchmark(repeat: int = 20, python_repeat: int = 5, solve_ivp_seconds: float = 0.5,
                  progress: bool = False, loop=None) -> dict:
    """Run every benchmark; returns the JSON document of ``workbench bench --json``.

    ``loop`` (default: the paper's proposed controller on its car, 5 s) is the loop the
    three backends and the embedded controller step are timed on. The yardsticks (the
    hand-written C loop, solve_ivp, jitcdde) are always the paper's problem: typed by
    hand, they exist for that loop only, and the ratio c / hand-written is only
    meaningful when ``loop`` is that problem.
    """
    from tqdm import tqdm

    from workbench.closed_loop import ClosedLoop
    settings = SimulationSettings()
    paper = ClosedLoop.build(PROPOSED, settings=settings)
    loop = paper if loop is None else loop.replace(settings=settings)
    stages = tqdm(total=6, desc="bench", disable=not progress, leave=False)
    runs, rms = {}, {}
    for backend, count in (("python", python_repeat), ("casadi", max(3, repeat // 4)),
                           ("c", repeat)):
        stages.set_postfix_str(backend)
        walls = []
        for _ in range(count + 1):  # the first run may include warm-up
            # One result alive at a time: keeping every run's arrays would make each new
            # run write to fresh pages (page faults timed), which is not the cost of a run.
            result = simulate(loop, "bump", backend=backend)
            walls.append(result.wall_seconds)
        runs[backend] = statistics.median(walls[1:])
        rms[backend] = result.metrics()["rms_sprung_acc"]
        stages.update()
    stages.set_postfix_str("hand-written C")
    runs["handwritten_c"], rms["handwritten_c"] = _handwritten(settings, repeat)
    stages.update()
    stages.set_postfix_str("solve_ivp")
    wall, seconds = _solve_ivp(solve_ivp_seconds)
    runs["solve_ivp"] = wall * settings.duration / seconds
    stages.update()
    stages.set_postfix_str("jitcdde")
    jit = _jitcdde()
    if jit is not None:
        runs["jitcdde"] = jit["seconds"]
    stages.update()
    stages.set_postfix_str("controller step")
    step_ns = (_controller_step_ns(loop) if not loop.law.is_passive
               else {"double": None, "float": None})
    stages.update()
    stages.close()
    return {
        "problem": f"{loop.controller.label} on the {loop.plant.label.lower()}, bump "
                   "(Eq. 20), 5 s, dt 1e-4 s, tau 0.01 s: 50,000 RK4 steps",
        "controller": loop.controller.name, "plant": loop.plant.name,
        "yardsticks": f"{paper.controller.label} on the {paper.plant.label.lower()}",
        "seconds_per_run": runs,
        "rms_sprung_acc": rms,
        "speedup_vs_python": {k: runs["python"] / v for k, v in runs.items()},
        "c_over_handwritten": runs["c"] / runs["handwritten_c"],
        "controller_step_ns": step_ns,
        "notes": {
            "solve_ivp": f"RK45 rtol 1e-8, one solve_ivp call per 0.1 ms control period "
                         f"(it knows no delay); measured on {solve_ivp_seconds:g} s, "
                         f"scaled to 5 s",
            "repeat": f"median of {repeat} runs (python {python_repeat}), start-up excluded",
            "jitcdde": ("not installed (pip install '.[bench]')" if jit is None else
                        f"continuous-time delay equation (no zero-order hold), adaptive "
                        f"Bogacki-Shampine rtol 1e-8, one run (compiled in "
                        f"{jit['compile_seconds']:.1f} s, excluded); its z_s differs from "
                        f"the contract's by {100 * jit['z_s_gap']:.1f} % of max |z_s|"),
        },
    }


def format_benchmark(doc: dict) -> str:
    """The benchmark as a Markdown table."""
    runs = doc["seconds_per_run"]
    labels = {"python": "python backend (reference loop)",
              "casadi": "casadi backend (virtual machine, chunked calls)",
              "c": "c backend (generated C, one call)",
              "handwritten_c": "hand-written C loop (yardstick)",
              "solve_ivp": "scipy solve_ivp (see note)",
              "jitcdde": "jitcdde 1.8 (see note)"}
    lines = [f"Problem: {doc['problem']}.", "",
             "| implementation | ms per 5 s run | ns per step | speed-up vs python |",
             "|---|---:|---:|---:|"]
    for key, label in labels.items():
        if key not in runs:
            continue
        lines.append(f"| {label} | {1e3 * runs[key]:.3f} | {1e9 * runs[key] / 50_000:.0f} | "
                     f"{doc['speedup_vs_python'][key]:.1f}× |")
    step = doc["controller_step_ns"]
    stepped = (f"Controller step (wb_controller_step) in a C loop: {step['double']:.1f} ns "
               f"(double), {step['float']:.1f} ns (float)." if step["double"] is not None
               else "No controller step: the law commands no force.")
    lines += ["", f"c backend / hand-written C: {doc['c_over_handwritten']:.2f}× (the "
              f"yardsticks — hand-written C, solve_ivp, jitcdde — solve the paper's problem: "
              f"{doc['yardsticks']}). {stepped}", "",
              f"Notes: solve_ivp: {doc['notes']['solve_ivp']}; jitcdde: "
              f"{doc['notes']['jitcdde']}; {doc['notes']['repeat']}."]
    return "\n".join(lines) + "\n"


def sweep_benchmark(counts=(1_000, 10_000), singles: int = 20, workers: int | None = None,
                    progress: bool = False, cluster: bool = True, command: bool = True
                    ) -> dict:
    """Wall time of sweeps of ``counts`` five-second bump runs of the paper's loop (the c
    backend, batched: :mod:`workbench.sim.batch`; m_s spread over 250–450 kg) against as
    many single compiled runs.

    A single compiled run is one ``simulate(..., backend="c")`` call for a new parameter
    set, timed whole (building the loop, the compiled library from the cache, the run),
    the median of ``singles``; "as many single runs" is that times the count. Per count:

    * ``sweep_seconds`` — :func:`workbench.explore.sweep.run_sweep` in this process
      (validation, the local cluster, the runs, the Dataset), no file written;
    * ``command_seconds`` — the whole ``workbench sweep … --out FILE.nc`` command in a new
      process (start-up and imports included), if ``command``;
    * ``cluster_seconds`` — the same sweep on a separate dask.distributed cluster (a
      scheduler and one worker process with as many threads as cores, on loopback TCP,
      started before the clock), if ``cluster``;
    * ``lane_ns_per_run_step`` — the batched C loop alone (:func:`simulate_batch` of the
      whole count in this thread, CPU time per run-step).
    """
    from workbench.explore.sweep import Axis, SweepSpec, run_sweep
    from workbench.models.quarter_car_declaration import QuarterCarParameters
    rng = np.random.default_rng(0)
    walls = []
    for m_s in rng.uniform(250, 450, singles + 1):
        start = time.perf_counter()
        simulate(PROPOSED, "bump", QuarterCarParameters(m_s=float(m_s)), backend="c")
        walls.append(time.perf_counter() - start)
    single = statistics.median(walls[1:])  # the first may compile
    steps = SimulationSettings().steps
    address, stop = _benchmark_cluster(workers) if cluster else (None, None)
    rows = []
    try:
        for count in counts:
            masses = tuple(float(v) for v in np.linspace(250, 450, count))
            spec = SweepSpec(controllers=(PROPOSED,), road="bump", backend="c",
                             axes=(Axis("m_s", masses),))
            start = time.perf_counter()
            run_sweep(spec, workers=workers, progress=progress)
            wall = time.perf_counter() - start
            row = {"runs": count, "sweep_seconds": wall, "singles_seconds": single * count,
                   "ratio": wall / (single * count),
                   "ns_per_run_step": 1e9 * wall / (count * steps)}
            if command:
                row["command_seconds"] = _command_seconds(count)
            if address is not None:
                start = time.perf_counter()
                run_sweep(spec, scheduler=address)
                row["cluster_seconds"] = time.perf_counter() - start
            row["lane_ns_per_run_step"] = _lane_ns_per_run_step(masses[:min(count, 1000)])
            rows.append(row)
    finally:
        if stop is not None:
            stop()
    return {"single_run_seconds": single, "sweeps": rows,
            "problem": "the paper's loop on the bump, 5 s, m_s over 250-450 kg, c backend"}


def _benchmark_cluster(workers):
    """A separate dask.distributed cluster, as a user starts one by hand: ``dask
    scheduler`` and ``dask worker`` (one worker process, as many threads as cores) on
    loopback TCP. Returns (address, stop)."""
    import socket
    import sys

    from distributed import Client
    dask = str(Path(sys.executable).with_name("dask"))
    with socket.socket() as probe:  # a free port for the scheduler
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    processes = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port",
                                   str(port), "--dashboard-address", "127.0.0.1:0"], **quiet)]

    def stop():
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
    try:
        processes.append(subprocess.Popen(
            [dask, "worker", address, "--host", "127.0.0.1", "--nworkers", "1", "--nthreads",
             str(workers or os.cpu_count() or 1), "--no-dashboard"], **quiet))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(1, timeout=60)
    except BaseException:
        stop()
        raise
    return address, stop


def _command_seconds(count: int) -> float:
    """Wall time of the whole ``workbench sweep`` command for ``count`` runs (new process,
    the NetCDF file written to a temporary directory)."""
    import sys
    with tempfile.TemporaryDirectory() as tmp:
        argv = [sys.executable, "-m", "workbench.launcher", "sweep", "--controller", PROPOSED,
                "--road", "bump", "--backend", "c", "--grid", f"m_s=250:450:{count}",
                "--out", os.path.join(tmp, "sweep.nc")]
        start = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True)
        return time.perf_counter() - start


def _lane_ns_per_run_step(masses) -> float:
    """CPU ns per run-step of the batched C loop for these sprung masses (one thread)."""
    from workbench.closed_loop import ClosedLoop
    from workbench.models.quarter_car_declaration import QuarterCarParameters
    from workbench.sim import batch
    loops = [ClosedLoop.build(PROPOSED, plant_params=QuarterCarParameters(m_s=m)) for m in masses]
    batch.simulate_batch(loops[:2], "bump")  # the library loaded, the road cached
    start = time.thread_time()
    batch.simulate_batch(loops, "bump")
    return 1e9 * (time.thread_time() - start) / (len(loops) * SimulationSettings().steps)


def format_sweep_benchmark(doc: dict) -> str:
    """The sweep benchmark as a Markdown table."""
    lines = [f"Problem: {doc['problem']}; a single compiled run (whole simulate call, new "
             f"parameters) {1e3 * doc['single_run_seconds']:.2f} ms.", "",
             "| runs | sweep [s] | whole command [s] | on a cluster [s] | as many single "
             "runs [s] | ratio | ns per run-step (sweep) | ns per run-step (batched C, "
             "1 thread) |", "|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def cell(row, key, digits=2):
        return f"{row[key]:.{digits}f}" if key in row else "—"
    for row in doc["sweeps"]:
        lines.append(f"| {row['runs']} | {row['sweep_seconds']:.2f} | "
                     f"{cell(row, 'command_seconds')} | {cell(row, 'cluster_seconds')} | "
                     f"{row['singles_seconds']:.2f} | {row['ratio']:.3f} | "
                     f"{row['ns_per_run_step']:.1f} | {cell(row, 'lane_ns_per_run_step', 1)} |")
    return "\n".join(lines) + "\n"
