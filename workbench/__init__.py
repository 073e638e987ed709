"""Control-design workbench for an active quarter-car suspension with actuator delay.

Implements and checks Yao et al., "Adaptive control of a nonlinear suspension with
time-delay compensation", J. Vibroengineering 21(3), 2019.
"""

__version__ = "0.1.0"
