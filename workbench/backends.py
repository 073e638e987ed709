"""The compiled simulation backends: ``casadi`` (casadi's virtual machine) and ``c``.

Both keep the discrete-time contract of :mod:`workbench.simulation` and make a whole run
**one call**: casadi's Python call layer costs tens of µs per call, which per step would
cost seconds per run.

* ``casadi`` — :func:`workbench.closed_loop.casadi_simulator`: ``mapaccum`` over chunks of
  control periods, evaluated by casadi's virtual machine, the delay line kept here between
  chunks. A chunk cannot stop early, so divergence is detected on its samples (the arrays
  then end where the reference backend's would) and the run stops after that chunk.
* ``c`` — the Functions of :mod:`workbench.closed_loop` generated as C by casadi, with the
  loop of ``workbench/c/simulate.c`` (ring-buffer delay line, early stop on divergence)
  in the same translation unit, compiled once per parameter set
  (:func:`workbench.codegen.build_library`) and called through ctypes.

:func:`workbench.simulation.simulate` loads this module when one of them is asked for (it
imports nothing from the simulation module: imports point one way).
"""

from __future__ import annotations

import ctypes
from functools import lru_cache

import numpy as np

from workbench.closed_loop import OUTPUT_NAMES, casadi_functions, casadi_simulator
from workbench.controllers import Controller
from workbench.params import (
    DIVERGENCE_BOUND,
    ControllerGains,
    SimulationSettings,
    Vehicle,
    delay_steps,
)

__all__ = ["prepare_c", "prepare_casadi"]


def _bad(x: np.ndarray) -> np.ndarray:
    """Columns of a 4 × n state array outside the sane region of the contract."""
    bound = DIVERGENCE_BOUND
    return ~((np.abs(x[0]) <= bound) & (np.abs(x[2]) <= bound)
             & np.isfinite(x[1]) & np.isfinite(x[3]))


def _result(samples: np.ndarray, final_state: np.ndarray, steps: int, dt: float) -> dict:
    """The backend dict of :mod:`workbench.simulation` from 11 × N samples."""
    # Sample j holds the state after step j − 1: the first bad one is where the reference
    # loop stops (after step j − 1, keeping samples 0 … j − 1).
    bad = np.flatnonzero(_bad(samples[:4, 1:]))
    diverged_at = None
    if bad.size:
        steps = int(bad[0]) + 1
        final_state = samples[:4, steps]
        diverged_at = steps * dt
    elif _bad(final_state[:, None])[0]:
        diverged_at = steps * dt
    out = {name: np.ascontiguousarray(samples[i, :steps]) for i, name in
           enumerate(OUTPUT_NAMES)}
    out.update(final_state=np.asarray(final_state, dtype=float), steps=steps,
               diverged_at=diverged_at)
    return out


#: RK4 steps per casadi call (whole control periods). The virtual machine's working memory
#: grows with the horizon of one ``mapaccum`` (~25 kB per step: a 100 s run in one call
#: peaked at ~24 GB), so a run is a sequence of calls of about this many steps, the state
#: carried from one to the next (~50 MB each; smaller chunks cost call overhead).
CASADI_CHUNK_STEPS = 5000


def prepare_casadi(controller: Controller, vehicle: Vehicle, gains: ControllerGains,
                   settings: SimulationSettings, e2_theta: str):
    """Backend ``casadi``: the horizon in chunks of one casadi Function call each.

    The delay line is the array of every period's command: a chunk of at most ``d``
    periods receives the commands reaching the plant, ``u_{k−d}``, all computed by earlier
    chunks, and returns its own.
    """
    per = settings.steps_per_control
    periods = -(-settings.steps // per)
    d = delay_steps(settings)
    chunk = max(1, min(periods, CASADI_CHUNK_STEPS // per, d or periods))
    key = (controller, vehicle, gains, settings.replace(duration=settings.dt), e2_theta)
    # Built before the clock starts: the whole chunks and the last one.
    simulators = {count: _simulator(*key, count) for count in {chunk, periods % chunk or chunk}}

    def run(road, reference):
        padded = periods * per
        roads = road.matrix  # 6 × N: q, q̇ at the start, midpoint and end of every step
        samples = np.empty((len(OUTPUT_NAMES), padded))
        commands = np.zeros(periods)
        state = np.zeros(6)
        state[4] = gains.theta_hat0
        done = 0  # periods simulated
        while done < periods:
            count = min(chunk, periods - done)
            first, last = done * per, (done + count) * per
            block = roads[:, first:min(last, settings.steps)]
            if block.shape[1] < last - first:  # a last, partial period: pad, then cut
                block = np.hstack([block, np.zeros((6, last - first - block.shape[1]))])
            source = np.arange(done, done + count) - d  # u_{k−d}; zero before any command
            applied = np.where(source >= 0, commands[np.maximum(source, 0)], 0.0) if d \
                else np.zeros(count)
            states, full, u = simulators[count](state, reference[:, done:done + count],
                                                block, applied[None, :])
            samples[:, first:last] = np.asarray(full)
            commands[done:done + count] = np.asarray(u).ravel()
            state = np.asarray(states)[:, -1]
            done += count
            if _bad(samples[:4, first:last]).any() or _bad(state[:4, None])[0]:
                break  # diverged: the rest would be non-finite work
        filled = min(done * per, settings.steps)
        if filled < settings.steps or padded == settings.steps:
            final = state[:4]  # the state after the last simulated step
        else:  # the first padded sample holds the state after the last real step
            final = samples[:4, settings.steps]
        return _result(samples[:, :filled], final, filled, settings.dt)
    return run


@lru_cache(maxsize=16)
def _simulator(controller, vehicle, gains, settings, e2_theta, periods):
    # ``settings`` with a one-step duration: the Functions depend on dt, the control period
    # and the delay only, so runs of any length share them.
    functions = casadi_functions(controller, vehicle, gains, settings, e2_theta)
    return casadi_simulator(functions, periods)


def prepare_c(controller: Controller, vehicle: Vehicle, gains: ControllerGains,
              settings: SimulationSettings, e2_theta: str):
    """Backend ``c``: generated C and the contract's loop, compiled, one ctypes call."""
    from workbench.codegen import build_library

    library = build_library(controller, vehicle, gains, settings, e2_theta)
    function = library.wb_simulate
    d = delay_steps(settings)
    per = settings.steps_per_control
    double_p = ctypes.POINTER(ctypes.c_double)

    def run(road, reference):
        n = settings.steps
        roads = road.matrix  # 6 × N, contiguous rows: no copy
        refs = np.ascontiguousarray(reference)  # 3 × periods (no copy: already so)
        samples = np.empty((len(OUTPUT_NAMES), n))  # a row per signal: views, no copies
        ring = np.zeros(max(d, 1))
        final = np.zeros(4)
        steps = function(n, per, d, settings.control_period, gains.theta_hat0,
                 roads.ctypes.data_as(double_p), refs.ctypes.data_as(double_p),
                 ring.ctypes.data_as(double_p), samples.ctypes.data_as(double_p),
                 final.ctypes.data_as(double_p))
        out = {name: samples[i, :steps] for i, name in enumerate(OUTPUT_NAMES)}
        out.update(final_state=final, steps=int(steps),
                   diverged_at=None if steps == n and not _bad(final[:, None])[0]
                   else steps * settings.dt)
        return out
    return run

