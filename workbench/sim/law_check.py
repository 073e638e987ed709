"""The contract's rule for a law's outputs: finite real numbers, or one error naming them.

At every control instant the command, the memory updates and the logged signals of a law
must be finite real numbers (:mod:`workbench.sim.simulation`, the discrete-time
contract); :func:`law_failure` is the one error every backend raises when one is not, so
that they agree on it word for word. Plain Python: the names come from the loop's
:class:`~workbench.loop_structure.LoopStructure`.

Examples
--------
>>> from workbench.closed_loop import ClosedLoop
>>> str(law_failure(ClosedLoop.build("adaptive"), 1, 50, float("inf")))
'controller adaptive: its update of theta_hat is not a finite real number at t = 0.005 s (got inf)'
"""

from __future__ import annotations

__all__ = ["law_failure"]


def law_failure(loop, output: int, sample: int, value) -> ValueError:
    """The error of a law whose output number ``output`` (of ``[u, m_next…, signals…]``,
    :attr:`~workbench.loop_structure.LoopStructure.output_names`) is ``value``, not a
    finite real number, at the control instant of sample ``sample``:
    ``controller NAME: its command is not a finite real number at t = 0.5 s (got inf)``."""
    t = sample * loop.settings.dt
    got = (f"the complex number {complex(value)!r}" if isinstance(value, complex)
           else repr(float(value)))
    return ValueError(f"controller {loop.controller.name}: "
                      f"{loop.structure.output_names[output]} is not a finite real number "
                      f"at t = {t:.12g} s (got {got})")
