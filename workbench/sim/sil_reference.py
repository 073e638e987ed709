"""The reference run of a C package's software-in-the-loop test vectors: the python
backend (double precision) on the vectors' road, what the package's controller must
command step by step (:mod:`workbench.codegen.vector_files` writes them into the package;
its docstring says what the run and the tolerances are).

Examples
--------
>>> from workbench.closed_loop import ClosedLoop
>>> v = sil_vectors(ClosedLoop.build("lqr"), "float")
>>> v["x"].shape, v["rated"], bool((v["tolerance"] > 0).all())
((4000, 4), True, True)
"""

from __future__ import annotations

import numpy as np

from workbench.codegen.vector_files import (
    VECTOR_BUMP_START,
    VECTOR_DURATION,
    VECTOR_ROAD,
    tolerance,
)

__all__ = ["sil_vectors"]


def sil_vectors(loop, precision: str) -> dict:
    """The vectors of ``loop``'s package in ``precision`` (see the module docstring).

    Returns
    -------
    dict
        ``x`` (steps × states), ``ref`` (steps × 3), ``u`` and ``tolerance`` (steps),
        ``signals`` and ``signal_tolerance`` (steps × the law's signals, after each step;
        each column's tolerance by the same rule), ``signal_names``,
        ``rated`` (bool: the run stays within the actuator rating, so the controller
        runs with its default limits and every status must be 0), ``operations`` (of
        the law: the tolerance's ``n``), ``duration``, ``road``.

    A loop that diverges within the run gives the vectors up to its divergence (the
    commands on those inputs are still what the package must compute).
    """
    from workbench.closed_loop import ClosedLoop
    from workbench.codegen.package import actuator_limits, package_control_function
    from workbench.roads.profiles import Bump
    from workbench.sim.simulation import simulate
    settings = loop.settings.replace(duration=VECTOR_DURATION)
    operations = package_control_function(loop).n_instructions()
    vectors_loop = ClosedLoop(loop.plant, loop.controller, loop.plant_params,
                              loop.controller_params, settings)
    result = simulate(vectors_loop, Bump(start=VECTOR_BUMP_START), backend="python")
    per = settings.steps_per_control
    at = np.arange(0, result.t.size, per)
    x = np.column_stack([result.series[str(s)][at] for s in loop.plant.states])
    u = np.asarray(result.series["u"][at], dtype=float)
    ref = np.zeros((at.size, 3))
    u_max, u_rate_max = actuator_limits(loop)
    steps = np.abs(np.diff(np.concatenate([[0.0], u])))
    rated = bool(np.max(np.abs(u)) <= u_max
                 and np.max(steps) <= u_rate_max * settings.control_period)
    # The law's logged signals after each step (the paper's theta_hat, e1, e2): the
    # memory's course shows in them, which the command alone hides (an adaptation
    # switched off passes the commands' tolerance).
    signals = np.column_stack([np.asarray(result.series[name][at], dtype=float)
                               for name in loop.law.signals] or [np.zeros(at.size)])
    signal_tolerance = np.column_stack([tolerance(column, precision, operations)
                                        for column in signals.T])
    return {"x": x, "ref": ref, "u": u, "tolerance": tolerance(u, precision, operations),
            "signals": signals[:, :len(loop.law.signals)],
            "signal_tolerance": signal_tolerance[:, :len(loop.law.signals)],
            "signal_names": list(loop.law.signals),
            "rated": rated, "operations": operations,
            "duration": at.size * settings.control_period, "road": VECTOR_ROAD}
