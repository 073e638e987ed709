"""The generated C of a loop checked against its sympy expressions (mpmath, 30 digits).

:func:`verify_generated_c` compiles the casadi-generated ``wb_plant``, ``wb_outputs`` and
``wb_control`` of a :class:`~workbench.closed_loop.ClosedLoop` and compares them with the
loop's own expressions at random points around its bump response.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from workbench.codegen.compiler import compile_shared, generate_c
from workbench.core.expression import as_expression

__all__ = ["verify_generated_c"]


def verify_generated_c(loop, points: int = 1000, seed: int = 8) -> dict[str, float]:
    """Largest relative error of the compiled generated C against the loop's sympy form.

    ``wb_plant``, ``wb_outputs`` and ``wb_control`` of the loop
    (:func:`workbench.codegen.casadi_loop.casadi_functions`) are generated, compiled and loaded
    back (``casadi.external``); the reference is the plant's ``rhs`` and ``outputs`` and
    the law's :func:`~workbench.codegen.lowering.law_expressions`, with the numbers of
    ``loop.values``, evaluated by mpmath at 30 digits. Nothing here depends on which plant
    or controller the loop holds.

    The ``points`` random points (seeded by ``seed``) are drawn around the loop's own bump
    response (the python backend over at most 2 s): each state, the command reaching the
    plant and the road normal with the largest magnitude of that signal in the run, the
    window integral ``I`` with ``T_c·max(d, 1)`` times the largest command, the reference
    with (0.01 m, 0.1 m/s, 1 m/s²). The memory is its initial value perturbed by 50 %
    (0.001 where that is 0), or, for a third of the points, the memory update computed at
    an earlier point: a clipped update lands exactly on its bound, so bounds such as the
    projection's are met with equality. The error of a value is
    ``|c − ref| / max(|ref|, 1e-3)``.

    Parameters
    ----------
    points, seed : int
        Number of random points and the seed of their generator.
    loop : ClosedLoop
        The loop whose generated C is checked (for an adaptive law, choose an adaptation
        gain that shows in the memory update).

    Returns
    -------
    dict
        ``{"wb_plant", "wb_outputs", "wb_control": largest relative error}``.
    """
    import casadi as ca
    import mpmath
    import numpy as np
    import sympy as sp

    from workbench.codegen.casadi_loop import casadi_functions, sizes
    from workbench.codegen.lowering import (
        exact_values,
        law_arguments,
        law_expressions,
        plant_arguments,
    )
    from workbench.core.params import SimulationSettings
    from workbench.sim.simulation import simulate

    functions = casadi_functions(loop)
    names = ("wb_plant", "wb_outputs", "wb_control")
    with tempfile.TemporaryDirectory() as tmp:
        source = generate_c([functions[n] for n in names], "wb_check", Path(tmp)).read_text()
    library = str(compile_shared(source, "wb_check", flags=("-O2", "-std=c99", "-fPIC",
                                                            "-shared")))
    compiled = {n: ca.external(n, library) for n in names}
    values = exact_values(loop.values)

    def reference(exprs, args):
        numeric = [as_expression(e, "expression").xreplace(values) for e in exprs]
        return sp.lambdify(args, numeric, modules="mpmath")

    refs = {"wb_plant": reference(loop.plant.rhs, plant_arguments(loop)),
            "wb_outputs": reference(list(loop.plant.outputs.values()), plant_arguments(loop)),
            "wb_control": reference(law_expressions(loop), law_arguments(loop))}

    # Scales of the loop's own response (a short bump run: the bump is over at 1.25 s).
    s = loop.settings
    steps = max(1, min(s.steps, int(2.0 / s.dt)))
    run = simulate(loop.replace(settings=SimulationSettings(
        dt=s.dt, control_period=s.control_period, tau=s.tau, duration=steps * s.dt)), "bump")

    def scale(values, floor):
        finite = np.abs(np.asarray(values, dtype=float))
        finite = finite[np.isfinite(finite)]
        return max(float(finite.max(initial=0.0)), floor)

    n = sizes(loop)
    x_scale = [scale(run.series[name], 1e-6) for name in loop.plant.state_names]
    u_scale = max(scale(run.series["u"], 1.0), scale(run.series["u_applied"], 1.0))
    q_scale, qd_scale = scale(run.q, 1e-3), scale(run.qdot, 1e-3)
    i_scale = s.control_period * max(loop.delay_steps, 1) * u_scale
    m0 = np.array(loop.law.initial, dtype=float)
    m_scale = np.where(m0 != 0, 0.5 * np.abs(m0), 1e-3)
    rng = np.random.default_rng(seed)
    worst = dict.fromkeys(names, 0.0)
    earlier: list[np.ndarray] = []  # memory updates of earlier points

    def flat(out):
        out = out if isinstance(out, tuple | list) else [out]
        return [v for g in out for v in np.asarray(g, dtype=float).ravel()]

    with mpmath.workdps(30):
        for _ in range(points):
            x = rng.normal(0, x_scale)
            u_app, q, qd = rng.normal(0, [u_scale, q_scale, qd_scale])
            integral = rng.normal(0, i_scale)
            ref = rng.normal(0, [0.01, 0.1, 1.0])
            if earlier and rng.random() < 1 / 3:
                m = earlier[rng.integers(len(earlier))]
            else:
                m = m0 + rng.normal(0, m_scale) if n["nm"] else np.zeros(0)
            cases = {"wb_plant": ((x, u_app, q, qd), (*x, u_app, q, qd)),
                     "wb_outputs": ((x, u_app, q, qd), (*x, u_app, q, qd)),
                     "wb_control": ((x, ref, integral, u_app, m),
                                    (*x, *ref, integral, u_app, *m))}
            for name, (c_args, sym_args) in cases.items():
                got = flat(compiled[name](*c_args))
                for g, e in zip(got, refs[name](*sym_args), strict=True):
                    e = float(e)
                    worst[name] = max(worst[name], float(abs(g - e) / max(abs(e), 1e-3)))
                if name == "wb_control" and n["nm"]:
                    earlier.append(np.array(got[1:1 + n["nm"]]))
    return worst
