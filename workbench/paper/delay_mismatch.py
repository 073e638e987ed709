"""What a delayed force cancellation leaves of the body's acceleration, for the paper's
law on the paper's quarter car (Eq. 2b under the delay): the part no definition of ``e2``
can reach, which bounds what the compensation of Eq. 6 can achieve (the Table 2 fit and
notebook 01 split the RMS sprung acceleration with it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["delay_mismatch_acceleration"]


def delay_mismatch_acceleration(result) -> np.ndarray:
    """The part of z̈_s that a delayed force cancellation leaves: ``θ·[f(t) − f(t − τ)]``.

    For the paper's law (Eq. 12 makes ``u = −f + W/θ̂``) on the paper's quarter car the
    plant receives ``u(t − τ)``, so by Eq. 2b
    ``z̈_s = θ·[f(t) − f(t − τ)] + θ·W(t − τ)/θ̂(t − τ)`` (under the hold, ``t − τ`` means
    the start of the control period whose command is arriving): the first term is what no
    definition of ``e2`` can reach, since ``f(t)`` is driven by the road through the
    suspension deflection. Zero before ``t = τ`` (no command has arrived) and for a
    passive law. ``f`` is the quarter car's suspension force (below Eq. 2) with the
    run's vehicle numbers.
    """
    from workbench.paper.published import PAPER_CONTROLLERS
    loop = result.loop
    # θ·[f(t) − f(t − τ)] is what the paper's law leaves on the paper's quarter car: for
    # another law or plant the same arithmetic gives a number that means nothing.
    if loop.plant.name != "quarter-car" or loop.controller.name not in PAPER_CONTROLLERS:
        raise ValueError(f"the delay mismatch is defined for the paper's cases "
                         f"({', '.join(PAPER_CONTROLLERS)}) on the quarter-car plant (got "
                         f"{loop.controller.name!r} on {loop.plant.name!r})")
    if loop.is_passive:
        return np.zeros_like(result.t)
    import sympy as sp

    from workbench.codegen.lowering import exact_values
    from workbench.models.quarter_car import STATES, quarter_car_values, suspension_force_f
    values = exact_values(quarter_car_values(result.plant_params))
    force = sp.lambdify(STATES, suspension_force_f().xreplace(values), modules="numpy")
    f = force(result.z_s, result.zdot_s, result.z_u, result.zdot_u)
    # The force held during sample j was commanded at the start of control period
    # (j // per) − d, from the state sampled there.
    per = result.settings.steps_per_control
    source = (np.arange(f.size) // per - result.loop.delay_steps) * per
    arrived = source >= 0
    out = np.zeros_like(f)
    out[arrived] = result.plant_params.theta * (f[arrived] - f[source[arrived]])
    return out
