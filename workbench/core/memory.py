"""Memory budget: big work is estimated before it starts and refused if it cannot fit.

A run that would not fit in memory must fail at once with a clear error naming the
parameters that size it (``duration``/``dt``, ``points``, ``step``), not minutes later in
the allocator or the kernel's OOM killer. The budget is half of the memory available when
the check runs (``MemAvailable`` of ``/proc/meminfo``), or ``$WORKBENCH_MEMORY_BUDGET``
(bytes, with an optional ``K``/``M``/``G`` suffix, powers of 1024) when set.

The per-item costs are measured peaks, rounded up (resident set size of whole commands
under GNU ``time -v``, 5 s and 100 s runs; README, "Memory"):

* a simulation: about 190-240 bytes per RK4 step on every backend (the eleven sample rows,
  the road at the RK4 stage times and their temporaries) — :data:`BYTES_PER_STEP`;
* a frequency response: a few complex 4 × 4 solves per frequency — :data:`BYTES_PER_FREQUENCY`;
* a road profile: the samples and their evaluation — :data:`BYTES_PER_ROAD_SAMPLE`.

Examples
--------
>>> require_fits(1e3, "points", "a frequency response of 10 points")  # fits: no error
>>> parse_size("1.5G") == 1.5 * 2**30
True
"""

from __future__ import annotations

import math
import os

__all__ = ["BUDGET_ENV", "BYTES_PER_FREQUENCY", "BYTES_PER_ROAD_SAMPLE", "BYTES_PER_STEP",
           "available_memory", "budget", "parse_size", "require_fits"]

#: Environment variable overriding the budget.
BUDGET_ENV = "WORKBENCH_MEMORY_BUDGET"
#: Peak bytes per RK4 step of a simulation (measured ≤ 240 on every backend; margin 4/3).
BYTES_PER_STEP = 320
#: Peak bytes per frequency point of ``freq`` (all loops, exact and Padé, with margin).
BYTES_PER_FREQUENCY = 8_192
#: Peak bytes per sample of ``road`` (time, q, q̇ and the evaluation's temporaries).
BYTES_PER_ROAD_SAMPLE = 256

_SUFFIXES = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def parse_size(text: str) -> float:
    """Bytes from ``"2e9"``, ``"512M"``, ``"1.5G"`` (``ValueError`` otherwise)."""
    stripped = text.strip().upper().removesuffix("B")
    suffix = stripped[-1:] if stripped[-1:] in _SUFFIXES else ""
    number = stripped[:-1] if suffix else stripped
    try:
        value = float(number) * _SUFFIXES[suffix]
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{BUDGET_ENV} must be a positive size in bytes such as 4e9 or 4G "
                         f"(got {text!r})")
    return value


def available_memory() -> float:
    """Bytes of memory available now (``MemAvailable``; physical memory if unknown)."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 4.0 * 2**30  # no way to know: assume a small machine


def budget() -> float:
    """Bytes one piece of work may use: ``$WORKBENCH_MEMORY_BUDGET`` or half of
    :func:`available_memory`."""
    text = os.environ.get(BUDGET_ENV)
    if text:
        return parse_size(text)
    return 0.5 * available_memory()


def require_fits(needed: float, parameters: str, what: str) -> None:
    """Raise ``ValueError`` naming ``parameters`` if ``needed`` bytes exceed :func:`budget`.

    Parameters
    ----------
    needed : float
        Estimated peak bytes of the work.
    parameters : str
        The parameters that size the work, as the user gives them (``"duration/dt"``).
    what : str
        The work, for the message (``"a run of 1e+08 RK4 steps"``).
    """
    allowed = budget()
    if needed > allowed:
        raise ValueError(
            f"{parameters}: {what} needs about {needed / 2**30:.3g} GiB, more than the "
            f"memory budget of {allowed / 2**30:.3g} GiB (half the available memory, or "
            f"${BUDGET_ENV}); make it smaller")
