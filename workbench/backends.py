"""The compiled simulation backends: ``casadi`` (casadi's virtual machine) and ``c``.

Both keep the discrete-time contract of :mod:`workbench.simulation` and make a whole run
**one call**: casadi's Python call layer costs tens of µs per call, which per step would
cost seconds per run.

* ``casadi`` — :func:`workbench.closed_loop.casadi_simulator`: one ``mapaccum`` over the
  control periods, evaluated by casadi's virtual machine. It cannot stop early, so
  divergence is detected afterwards on the samples (the arrays then end where the
  reference backend's would).
* ``c`` — the Functions of :mod:`workbench.closed_loop` generated as C by casadi, with the
  loop of ``workbench/c/simulate.c`` (ring-buffer delay line, early stop on divergence)
  in the same translation unit, compiled once per parameter set
  (:func:`workbench.codegen.build_library`) and called through ctypes.

Importing this module registers both in :data:`workbench.simulation.BACKENDS`.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache

import numpy as np

from workbench import simulation
from workbench.closed_loop import OUTPUT_NAMES, casadi_functions, casadi_simulator
from workbench.controllers import Controller
from workbench.params import ControllerGains, SimulationSettings, Vehicle, delay_steps

__all__ = ["prepare_c", "prepare_casadi"]


def _bad(x: np.ndarray) -> np.ndarray:
    """Columns of a 4 × n state array outside the sane region of the contract."""
    bound = simulation.DIVERGENCE_BOUND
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


def prepare_casadi(controller: Controller, vehicle: Vehicle, gains: ControllerGains,
                   settings: SimulationSettings, e2_theta: str):
    """Backend ``casadi``: the whole horizon as one casadi Function (virtual machine)."""
    periods = -(-settings.steps // settings.steps_per_control)
    simulator = _simulator(controller, vehicle, gains, settings, e2_theta, periods)
    per = settings.steps_per_control
    d = delay_steps(settings)

    def run(road, reference):
        roads = road.matrix  # 6 × N: q, q̇ at the start, midpoint and end of every step
        padded = periods * per
        if padded != settings.steps:  # a last, partial period: pad, then cut
            roads = np.hstack([roads, np.zeros((6, padded - settings.steps))])
        state0 = np.zeros(6 + max(d, 1))
        state0[4] = gains.theta_hat0
        states, full = simulator(state0, reference, roads)
        full, states = np.asarray(full), np.asarray(states)
        # After the last real step: the end of the horizon, or the first padded sample.
        final = states[:4, -1] if padded == settings.steps else full[:4, settings.steps]
        return _result(full[:, :settings.steps], final, settings.steps, settings.dt)
    return run


@lru_cache(maxsize=16)
def _simulator(controller, vehicle, gains, settings, e2_theta, periods):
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


simulation.BACKENDS.setdefault("casadi", prepare_casadi)
simulation.BACKENDS.setdefault("c", prepare_c)
