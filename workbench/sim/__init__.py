"""Simulation of any closed loop under the discrete-time contract: the reference Python
loop and its results (:mod:`~workbench.sim.simulation`), the casadi and compiled C backends
(:mod:`~workbench.sim.backends`), many runs in lanes (:mod:`~workbench.sim.batch`), the delay
line, the metrics and ISO 2631-1 comfort, and the check of a generated package against the
simulation (:mod:`~workbench.sim.package_verification`).
"""
