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
* a road profile: the samples and their evaluation — :data:`BYTES_PER_ROAD_SAMPLE`;
* a batch of lanes (a sweep's chunk on the ``c`` backend,
  :func:`workbench.sim.batch.batch_bytes`): the road at the RK4 stage times once for all
  lanes (peak 112 bytes per step while it is sampled, 48 kept) —
  :data:`BYTES_PER_BATCH_STEP`; the reference at the control instants (peak 74 bytes per
  period, 24 kept) — :data:`BYTES_PER_CONTROL_PERIOD`; each lane's arrays besides its
  rings — :data:`BYTES_PER_LANE` (its delay and comfort-window rings are counted exactly);
* a sweep's own share (:mod:`workbench.explore.sweep`): per point the results, the Dataset,
  the NetCDF payload and the CSV table — :data:`BYTES_PER_SWEEP_POINT` (and
  :data:`SWEEP_FIXED_BYTES` whatever the count), and each random
  parameter's sample values — :data:`BYTES_PER_SAMPLE_VALUE`; a run's delay line on the
  python and casadi backends — :data:`BYTES_PER_DELAY_PERIOD`; each distinct ISO road of a
  chunk — :data:`BYTES_PER_HARMONIC` per harmonic of its realisation.

Examples
--------
>>> require_fits(1e3, "points", "a frequency response of 10 points")  # fits: no error
>>> parse_size("1.5G") == 1.5 * 2**30
True
"""

from __future__ import annotations

import math
import os

__all__ = ["BUDGET_ENV", "BYTES_PER_BATCH_STEP", "BYTES_PER_CONTROL_PERIOD",
           "BYTES_PER_DELAY_PERIOD", "BYTES_PER_FREQUENCY", "BYTES_PER_HARMONIC",
           "BYTES_PER_LANE",
           "BYTES_PER_ROAD_SAMPLE", "BYTES_PER_SAMPLE_VALUE", "BYTES_PER_STEP",
           "BYTES_PER_SWEEP_POINT", "SWEEP_FIXED_BYTES", "available_memory", "budget",
           "parse_size", "require_fits"]

#: Environment variable overriding the budget.
BUDGET_ENV = "WORKBENCH_MEMORY_BUDGET"
#: Peak bytes per RK4 step of a simulation (measured ≤ 240 on every backend; margin 4/3).
BYTES_PER_STEP = 320
#: Peak bytes per frequency point of ``freq`` (all loops, exact and Padé, with margin).
BYTES_PER_FREQUENCY = 8_192
#: Peak bytes per sample of ``road`` (time, q, q̇ and the evaluation's temporaries).
BYTES_PER_ROAD_SAMPLE = 256
#: Peak bytes per RK4 step of a batch of lanes, for all its lanes together (the road at
#: the stage times: measured 112 with tracemalloc; margin 4/3, rounded up).
BYTES_PER_BATCH_STEP = 160
#: Peak bytes per control period of a batch (the reference and its two derivatives:
#: measured 74; margin 4/3, rounded up).
BYTES_PER_CONTROL_PERIOD = 100
#: Bytes per lane of a batch besides its rings (parameters, memory, work, reductions,
#: final state, the run's record: about 1 kB measured; generous, they are few).
BYTES_PER_LANE = 8_192
#: Bytes per control period of the delay in a single run's delay line (a Python list of
#: floats: 8 for the slot, 24 for the float).
BYTES_PER_DELAY_PERIOD = 32
#: Peak bytes per point of a sweep in its own process (the results, the Dataset and its
#: NetCDF payload, the CSV table and its index): measured 880 with two random parameters,
#: 440 on a five-dimensional grid (``tests/test_sweep_memory.py`` holds it); margin 4/3.
BYTES_PER_SWEEP_POINT = 1_200
#: Peak bytes per point and random parameter of a sweep (its sample, a coordinate and a
#: CSV column: measured 25); margin 4/3.
BYTES_PER_SAMPLE_VALUE = 34
#: Bytes per harmonic of an ISO road realisation (four arrays kept: 32; 49 at the peak of
#: its construction): every distinct road of a sweep's chunk is alive at once.
BYTES_PER_HARMONIC = 64
#: Peak bytes of a sweep's own share whatever its size (pandas' CSV writer formats blocks
#: of rows: 15.5 MB measured at 10,000 and at 100,000 points; the sampler's tables).
SWEEP_FIXED_BYTES = 32 * 2**20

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
