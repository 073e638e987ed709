"""Frequency domain of any closed loop: linearised at rest, exact or Padé delays, margins.

* :mod:`workbench.lti.linear_loop` — :func:`~workbench.lti.linear_loop.linearize` a
  :class:`~workbench.closed_loop.ClosedLoop` into a
  :class:`~workbench.lti.linear_loop.LinearLoop` (exact-delay responses, a MIMO FRD, a
  Padé ``StateSpace``, poles);
* :mod:`workbench.lti.margins` — the exact delay margin
  (:func:`~workbench.lti.margins.delay_margin`, :func:`~workbench.lti.margins.margin_summary`).
"""
