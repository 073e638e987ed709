"""Symbolic checks of the paper's Section 2 (Eqs. 1-19), one module per group of equations.

Each module imports the symbolic objects of :mod:`workbench.models.quarter_car` — the ones the
simulator runs — and is runnable as ``python -m workbench.derivations.<name>``:

* :mod:`workbench.derivations.model` — Eq. 2 from Newton's law (Eq. 1);
* :mod:`workbench.derivations.error_dynamics` — Eqs. 5-8, the Leibniz rule, the implementable e2;
* :mod:`workbench.derivations.control_adaptation` — Eqs. 9-12, closed loop and adaptive law;
* :mod:`workbench.derivations.lyapunov` — Eqs. 13-19;
* :mod:`workbench.derivations.delay_stability` — the certified delay bounds' verdicts.

:func:`all_checks` runs them all (``workbench derive``).
"""

from __future__ import annotations

import time

__all__ = ["GROUPS", "all_checks", "run"]

#: The groups in the paper's order.
GROUPS = ("model", "error_dynamics", "control_adaptation", "lyapunov")


def all_checks():
    """Every check of every group, in the paper's order (a list of ``Check``)."""
    import importlib
    out = []
    for group in GROUPS:
        out += importlib.import_module(f"{__name__}.{group}").checks()
    return out


def run() -> dict:
    """The JSON document of ``workbench derive --json``: checks and the time taken."""
    start = time.perf_counter()
    checks = all_checks()
    return {"checks": [c.to_dict() for c in checks],
            "seconds": time.perf_counter() - start}
