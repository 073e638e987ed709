"""Delay margins of the linearised closed loops, with the delay treated exactly.

The characteristic function of :class:`workbench.frequency.LinearLoop` is

    F(s, τ) = 1 − z·G(s) − k_I·(1 − z)/s,    z = e^{−sτ},

with τ both the actuator delay and the compensation window (the controller knows τ).
On the imaginary axis F is linear in z, so a root s = jω exists for some τ exactly when

    z(ω) = −(1 − k_I/(jω)) / (k_I/(jω) − G(jω))   has |z(ω)| = 1,

and then τ = (−arg z(ω) + 2πm)/ω. The crossing frequencies are the roots of
``|1 − k_I/(jω)| − |k_I/(jω) − G(jω)|`` (a fine logarithmic scan, refined by brentq);
the **delay margin** is the smallest such τ > 0, the loop being stable at τ → 0. No
rational approximation enters; high-order Padé and time simulation cross-check it
(``tests/test_frequency.py``).
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from workbench.frequency import LinearLoop

__all__ = ["DelayMargin", "delay_margin", "rightmost_roots"]


class DelayMargin(dict):
    """``{"delay_margin": s, "crossing_frequency": rad/s, "crossings": [...]}``."""


def _crossing_function(loop: LinearLoop, omega: np.ndarray) -> np.ndarray:
    g = loop.open_loop(1j * omega)
    window_gain = loop.k_i / (1j * omega)
    return np.abs(1 - window_gain) - np.abs(window_gain - g)


def _z(loop: LinearLoop, omega: float) -> complex:
    g = loop.open_loop(1j * omega)[0]
    window_gain = loop.k_i / (1j * omega)
    return complex(-(1 - window_gain) / (window_gain - g))


def delay_margin(loop: LinearLoop, omega_range=(1e-2, 1e5), points: int = 20001,
                 ) -> DelayMargin:
    """The smallest delay at which ``loop`` loses stability (see the module docstring).

    Returns a :class:`DelayMargin`; ``delay_margin`` is ``inf`` when no crossing exists in
    ``omega_range`` and ``None`` when the loop is unstable already at τ → 0.
    """
    if not loop.controller.active:
        return DelayMargin(delay_margin=float("inf"), crossing_frequency=None, crossings=[],
                           stable_without_delay=True)
    undelayed = np.linalg.eigvals(loop.a + np.outer(loop.b, loop.k))
    if np.max(undelayed.real) >= 0:
        return DelayMargin(delay_margin=None, crossing_frequency=None, crossings=[],
                           stable_without_delay=False)
    omega = np.geomspace(*omega_range, points)
    h = _crossing_function(loop, omega)
    crossings = []
    for i in np.flatnonzero(np.sign(h[:-1]) != np.sign(h[1:])):
        w = optimize.brentq(lambda x: _crossing_function(loop, np.array([x]))[0],
                            omega[i], omega[i + 1], xtol=1e-14, rtol=1e-14)
        z = _z(loop, w)
        tau = (-np.angle(z)) % (2 * np.pi) / w
        crossings.append({"omega": float(w), "tau": float(tau), "abs_z": abs(z)})
    if not crossings:
        return DelayMargin(delay_margin=float("inf"), crossing_frequency=None, crossings=[],
                           stable_without_delay=True)
    first = min(crossings, key=lambda c: c["tau"])
    return DelayMargin(delay_margin=first["tau"], crossing_frequency=first["omega"],
                       crossings=crossings, stable_without_delay=True)


def rightmost_roots(loop: LinearLoop, taus, pade_order: int = 12) -> np.ndarray:
    """Largest real part of the closed-loop roots at each τ, by Padé of ``pade_order``.

    For plotting the roots against τ (order 12: phase error far below 1e-6 rad up to the
    crossing frequencies here); the margin itself comes from :func:`delay_margin`.
    """
    from dataclasses import replace
    return np.array([np.max(replace(loop, tau=float(t)).poles(pade_order).real)
                     for t in taus])
