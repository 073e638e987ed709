"""The delay line of the contract, in Python: commands in flight and their running sum.

The plant receives in control period ``k`` the command of period ``k − d`` (zero before
any command); the window integral of Eq. 6 is ``I_k = T_c·(u_{k−d} + … + u_{k−1})``, the
running sum of the line times the period. The reference backend exchanges one command a
period; the casadi backend, whose Functions take the arriving commands as an input, reads
up to ``d`` arrivals ahead and then pushes the commands its chunk computed. (The C loop and
the embedded controller share ``workbench/codegen/c/wb_delay_line.h``; the casadi Functions
carry the running sum in their state.)

Examples
--------
>>> line = DelayLine(2)
>>> [line.exchange(u) for u in (1.0, 2.0, 3.0)]
[0.0, 0.0, 1.0]
>>> line.in_flight
5.0
"""

from __future__ import annotations

import numpy as np

__all__ = ["DelayLine"]


class DelayLine:
    """A ring of ``d`` commands, ``ring[head]`` the oldest, and their running sum.

    The sum is updated as ``in_flight += u − arriving`` on every exchange (the same order
    of operations as the C ring and the casadi Functions, so the backends agree to the
    last bit where their arithmetic is the same).
    """

    def __init__(self, d: int) -> None:
        if d < 0:
            raise ValueError(f"delay steps must be >= 0 (got {d})")
        self.d = d
        self.ring = [0.0] * d
        self.head = 0
        self.in_flight = 0.0

    def oldest(self) -> float:
        """``u_{k−d}``: the command arriving in this period (0 for ``d = 0``)."""
        return self.ring[self.head] if self.d else 0.0

    def exchange(self, command: float) -> float:
        """Store this period's command and return the one arriving now (``d = 0``: the
        command itself)."""
        if not self.d:
            return command
        arriving = self.ring[self.head]
        self.ring[self.head] = command
        self.head = self.head + 1 if self.head + 1 < self.d else 0
        self.in_flight += command - arriving
        return arriving

    def arrivals(self, count: int) -> np.ndarray:
        """The next ``count`` (≤ d) arriving commands, oldest first, without exchanging."""
        if count > self.d:
            raise ValueError(f"at most d = {self.d} arrivals are known ahead (got {count})")
        index = (self.head + np.arange(count)) % max(self.d, 1)
        return np.asarray(self.ring, dtype=float)[index] if self.d else np.zeros(count)

    def push(self, commands) -> None:
        """Exchange each of ``commands`` in turn (their arrivals were read by
        :meth:`arrivals`)."""
        for command in commands:
            self.exchange(float(command))
