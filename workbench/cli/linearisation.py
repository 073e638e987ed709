"""How the commands that analyse a loop linearised at rest (``freq``, ``roots``) describe
it in their JSON: every number of the loop, the delay and the point of the linearisation."""

from __future__ import annotations

__all__ = ["LINEARISATION", "linear_parameters"]

#: The operating point of :func:`workbench.lti.linear_loop.linearize`, in words.
LINEARISATION = ("at rest: x = 0, road = 0, x1r = 0, the law's memory frozen at its initial "
                 "value (the paper's laws: theta_hat frozen at theta_hat0, adaptation off)")


def linear_parameters(loop, tau: float) -> dict:
    """The ``parameters`` of the JSON: the plant's and controller's numbers, what the law
    reports, ``tau``, the plant's name and :data:`LINEARISATION`."""
    return {**loop.plant_params.to_dict(), **loop.controller_params.to_dict(),
            **loop.law.reported, "tau": tau, "plant": loop.plant.name,
            "linearisation": LINEARISATION}
