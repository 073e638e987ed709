"""The compiled simulation backends: ``casadi`` (casadi's virtual machine) and ``c``.

Both keep the discrete-time contract of :mod:`workbench.sim.simulation` and make a whole run
**one call**: casadi's Python call layer costs tens of µs per call, which per step would
cost seconds per run.

* ``casadi`` — :func:`workbench.codegen.casadi_loop.casadi_simulator`: ``mapaccum`` over chunks of
  control periods, evaluated by casadi's virtual machine, the delay line kept here between
  chunks. A chunk cannot stop early, so divergence is detected on its samples (the arrays
  then end where the reference backend's would) and the run stops after that chunk. The
  Functions take the parameters at run time too (built once per structure): building the
  constant form for a new parameter set costs ~45 ms (a 5 s run of the paper's loop is
  ~170 ms), its constants save ~5 % of the virtual machine's time, and the results are the
  same (what depends on the parameters alone is computed once per call, as the constant
  form folds it).
* ``c`` — the Functions of :mod:`workbench.codegen.casadi_loop` generated as C by casadi, with the
  loop of ``workbench/codegen/c/simulate.c`` (ring-buffer delay line, early stop on divergence)
  in the same translation unit, compiled once per structure of loop with the parameters
  an argument (:func:`workbench.codegen.compiler.build_library`; the numbers of
  :func:`workbench.codegen.casadi_loop.parameter_vector`) and called through ctypes.

:func:`workbench.sim.simulation.simulate` loads this module when one of them is asked for (it
imports nothing from the simulation module: imports point one way).
"""

from __future__ import annotations

import ctypes
from functools import lru_cache

import numpy as np

from workbench.core.params import DIVERGENCE_BOUND
from workbench.sim.delay_line import DelayLine
from workbench.sim.law_check import law_failure

__all__ = ["prepare_c", "prepare_casadi"]


def _bad(x: np.ndarray, bounded: np.ndarray) -> np.ndarray:
    """Columns of an nx × n state array outside the sane region of the contract."""
    with np.errstate(invalid="ignore"):
        return ~(np.all(np.isfinite(x), axis=0)
                 & np.all(np.abs(x[bounded]) <= DIVERGENCE_BOUND, axis=0))


def _bounded(loop) -> np.ndarray:
    return np.array(loop.structure.bounded, dtype=int)


def _result(loop, samples: np.ndarray, final_state: np.ndarray, steps: int) -> dict:
    """The backend dict of :mod:`workbench.sim.simulation` from rows × N samples."""
    nx, bounded = len(loop.structure.states), _bounded(loop)
    # Sample j holds the state after step j − 1: the first bad one is where the reference
    # loop stops (after step j − 1, keeping samples 0 … j − 1).
    bad = np.flatnonzero(_bad(samples[:nx, 1:], bounded))
    diverged_at = None
    if bad.size:
        steps = int(bad[0]) + 1
        final_state = samples[:nx, steps]
        diverged_at = steps * loop.settings.dt
    elif _bad(final_state[:, None], bounded)[0]:
        diverged_at = steps * loop.settings.dt
    out = {name: np.ascontiguousarray(samples[i, :steps]) for i, name in enumerate(loop.rows)}
    out.update(final_state=np.asarray(final_state, dtype=float), steps=steps,
               diverged_at=diverged_at)
    return out


#: RK4 steps per casadi call (whole control periods). The virtual machine's working memory
#: grows with the horizon of one ``mapaccum`` (~25 kB per step: a 100 s run in one call
#: peaked at ~24 GB), so a run is a sequence of calls of about this many steps, the state
#: carried from one to the next (~50 MB each; smaller chunks cost call overhead).
CASADI_CHUNK_STEPS = 5000


def prepare_casadi(loop):
    """Backend ``casadi``: the horizon in chunks of one casadi Function call each.

    A chunk of at most ``d`` periods receives the commands reaching the plant,
    ``u_{k−d}``, all computed by earlier chunks (:meth:`DelayLine.arrivals`), and pushes
    its own into the line.
    """
    from workbench.codegen.casadi_loop import structure  # casadi: this backend's own
    settings = loop.settings
    per = settings.steps_per_control
    periods = -(-settings.steps // per)
    d = loop.delay_steps
    n = loop.structure.sizes
    chunk = max(1, min(periods, CASADI_CHUNK_STEPS // per, d or periods))
    # Built before the clock starts: the whole chunks and the last one (one per structure).
    key = structure(loop)
    simulators = {count: _simulator(key, count) for count in {chunk, periods % chunk or chunk}}
    parameters = loop.parameter_vector
    bounded = _bounded(loop)

    def run(road, reference):
        padded = periods * per
        roads = road.matrix  # 6 × N: q, q̇ at the start, midpoint and end of every step
        samples = np.empty((n["rows"], padded))
        line = DelayLine(d)
        state = np.zeros(n["nx"] + n["nm"] + 1)
        state[n["nx"]:n["nx"] + n["nm"]] = loop.numbers.initial
        done = 0  # periods simulated
        while done < periods:
            count = min(chunk, periods - done)
            first, last = done * per, (done + count) * per
            block = roads[:, first:min(last, settings.steps)]
            if block.shape[1] < last - first:  # a last, partial period: pad, then cut
                block = np.hstack([block, np.zeros((6, last - first - block.shape[1]))])
            applied = line.arrivals(count) if d else np.zeros(count)
            states, full, u = simulators[count](state, reference[:, done:done + count],
                                                block, applied[None, :], parameters)
            samples[:, first:last] = np.asarray(full)
            failure = _law_failure_in(n, np.asarray(u).ravel(), np.asarray(states),
                                      samples[:, first:last], per)
            if failure is not None:
                period, output, value = failure
                sample = (done + period) * per
                # The law fails at that instant unless the run diverged before it (then the
                # other backends stop first and never evaluate it).
                if not _bad(samples[:n["nx"], first + 1:sample + 1], bounded).any():
                    raise law_failure(loop, output, sample, value)
            if d:
                line.push(np.asarray(u).ravel())
            state = np.asarray(states)[:, -1]
            done += count
            if (_bad(samples[:n["nx"], first:last], bounded).any()
                    or _bad(state[:n["nx"], None], bounded)[0]):
                break  # diverged: the rest would be non-finite work
        filled = min(done * per, settings.steps)
        if filled < settings.steps or padded == settings.steps:
            final = state[:n["nx"]]  # the state after the last simulated step
        else:  # the first padded sample holds the state after the last real step
            final = samples[:n["nx"], settings.steps]
        return _result(loop, samples[:, :filled], final, filled)
    return run


def _law_failure_in(n: dict, commands: np.ndarray, states: np.ndarray, block: np.ndarray,
                    per: int) -> tuple[int, int, float] | None:
    """``(period, output, value)`` of the first control period of a casadi chunk whose law
    outputs (the command, the memory update in the state after the period, the signals at
    the period's first sample) are not all finite, the output's index as in
    :func:`workbench.codegen.lowering.law_output_names`; ``None`` if all are."""
    nx, nm, ns = n["nx"], n["nm"], n["ns"]
    outputs = np.vstack([commands[None, :], states[nx:nx + nm, :],
                         block[nx + 2:nx + 2 + ns, ::per]])
    bad = ~np.isfinite(outputs)
    if not bad.any():
        return None
    period = int(np.argmax(bad.any(axis=0)))
    output = int(np.argmax(bad[:, period]))
    return period, output, float(outputs[output, period])


@lru_cache(maxsize=16)
def _simulator(key, periods):
    from workbench.codegen.casadi_loop import casadi_functions, casadi_simulator
    return casadi_simulator(casadi_functions(key.loop, runtime_parameters=True), periods)


def prepare_c(loop):
    """Backend ``c``: generated C and the contract's loop, compiled, one ctypes call."""
    from workbench.codegen.compiler import build_library

    # One library per structure (not per parameter set, nor duration): the numbers are p.
    library = build_library(loop)
    function = library.wb_simulate
    parameters = loop.parameter_vector
    settings = loop.settings
    d = loop.delay_steps
    per = settings.steps_per_control
    n = loop.structure.sizes
    double_p, int_p = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    bounded = np.zeros(n["nx"], dtype=np.intc)
    bounded[_bounded(loop)] = 1
    memory0 = np.array([*loop.numbers.initial, 0.0])  # never empty: a valid pointer

    def run(road, reference):
        steps = settings.steps
        roads = road.matrix  # 6 × N, contiguous rows: no copy
        refs = np.ascontiguousarray(reference)  # 3 × periods (no copy: already so)
        samples = np.empty((n["rows"], steps))  # a row per signal: views, no copies
        ring = np.zeros(max(d, 1))
        final = np.zeros(n["nx"])
        failure = np.zeros(2)
        done = function(steps, per, d, settings.control_period,
                        parameters.ctypes.data_as(double_p),
                        memory0.ctypes.data_as(double_p), roads.ctypes.data_as(double_p),
                        refs.ctypes.data_as(double_p), ring.ctypes.data_as(double_p),
                        bounded.ctypes.data_as(int_p), samples.ctypes.data_as(double_p),
                        final.ctypes.data_as(double_p), failure.ctypes.data_as(double_p))
        if done < 0:  # the law's output failure[0] was failure[1] at sample -done - 1
            raise law_failure(loop, int(failure[0]), -done - 1, float(failure[1]))
        out = {name: samples[i, :done] for i, name in enumerate(loop.rows)}
        out.update(final_state=final, steps=int(done),
                   diverged_at=None if done == steps and not _bad(final[:, None], _bounded(
                       loop))[0] else done * settings.dt)
        return out
    return run
