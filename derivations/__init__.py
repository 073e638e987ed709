"""Symbolic checks of the paper's Section 2 (Eqs. 1-19), one module per group of equations.

Each module imports the symbolic objects of :mod:`workbench.model` — the ones the
simulator runs — and is runnable as ``python -m derivations.<name>``. The groups are being
built (issue: symbolic verification); until then this package holds no checks.
"""
