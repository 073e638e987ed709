"""What a user waits for: whole commands beside the floor that bounds them (``bench --startup``).

A compiled run takes milliseconds; the command around it pays for the interpreter, its
imports and whatever it derives. Each command here runs as a user runs it — a new
process of the same interpreter (``python -m workbench.launcher …``, the console script's
entry point) — once to warm the caches, then ``repeat`` times, the commands taking turns
so that a noisy machine slows them alike; the median is reported in seconds and as a
multiple of the **floor**, ``python -c "import numpy"`` (nothing numeric can start
faster). Numbers that the command takes are new in every repetition (``--m-s`` drawn
from the vehicle's plausible range), so no result is reused: what is cached is what the
structure yields (derived code, compiled libraries), never a number.

Also timed in process: the exact delay margin of an LQR loop at new plant numbers (loop,
LQR design, linearisation and margin: a design loop pays this per candidate).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time

__all__ = ["COMMANDS", "format_startup", "startup_benchmark"]

#: The commands timed: (name, arguments after ``workbench``; ``{m_s}`` is a new sprung
#: mass each run, the target the issue of this benchmark set as a multiple of the floor).
COMMANDS = (
    ("workbench --version", ["--version"], 1.5),
    ("workbench --help", ["--help"], 1.5),
    ("simulate --controller adaptive --road bump --backend c (new m_s)",
     ["simulate", "--controller", "adaptive", "--road", "bump", "--backend", "c",
      "--m-s", "{m_s}", "--json"], 3.0),
    ("margin --controller lqr (new m_s)",
     ["margin", "--controller", "lqr", "--m-s", "{m_s}", "--json"], 6.0),
)
#: The floor: the interpreter and numpy, nothing else.
FLOOR = [sys.executable, "-c", "import numpy"]


def _environment() -> dict:
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1"}


def _time(argv: list[str]) -> float:
    start = time.perf_counter()
    done = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          env=_environment(), text=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        first = (done.stderr or "").strip().splitlines()
        raise ValueError(f"{' '.join(argv[3:])} failed (exit {done.returncode}): "
                           f"{first[-1] if first else 'no output'}")
    return seconds


def _in_process_margin_ms(count: int = 200) -> float:
    """Median ms of loop + LQR design + linearisation + exact delay margin at new
    numbers."""
    from workbench.closed_loop import ClosedLoop
    from workbench.lti.linear_loop import linearize
    from workbench.lti.margins import delay_margin
    from workbench.models.quarter_car_declaration import QuarterCarParameters
    delay_margin(linearize(ClosedLoop.build("lqr")))  # warm: imports, derived forms
    times = []
    for i in range(count):
        plant_params = QuarterCarParameters(m_s=250.0 + 200.0 * (i + 0.5) / count)
        start = time.perf_counter()
        delay_margin(linearize(ClosedLoop.build("lqr", plant_params=plant_params)))
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def startup_benchmark(repeat: int = 7, progress: bool = False) -> dict:
    """Whole-command wall times (see the module docstring).

    Returns
    -------
    dict
        ``floor_seconds``; ``commands``: per command its ``seconds`` (median), ``ratio``
        to the floor, ``target_ratio``, ``runs``; ``margin_in_process_ms``; ``repeat``,
        ``python``, ``load_average`` (before and after: the noise).
    """
    launcher = [sys.executable, "-m", "workbench.launcher"]
    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    commands = [(name, args, target) for name, args, target in COMMANDS]
    samples = {"floor": []} | {name: [] for name, _, _ in commands}
    for _name, args, _ in commands:  # warm the caches once (not timed)
        _time(launcher + [a.replace("{m_s}", "333.3") for a in args])
    for r in range(repeat):
        m_s = f"{260.0 + 180.0 * (r + 0.5) / repeat:.6g}"
        samples["floor"].append(_time(FLOOR))
        for name, args, _ in commands:
            samples[name].append(_time(launcher + [a.replace("{m_s}", m_s) for a in args]))
        if progress:
            print(f"startup benchmark: {r + 1}/{repeat}", file=sys.stderr)
    floor = statistics.median(samples["floor"])
    rows = {name: {"seconds": statistics.median(samples[name]),
                   "ratio": statistics.median(samples[name]) / floor,
                   "target_ratio": target, "runs": len(samples[name])}
            for name, _, target in commands}
    return {"floor_seconds": floor, "floor": "python -c 'import numpy'", "commands": rows,
            "margin_in_process_ms": _in_process_margin_ms(), "margin_target_ms": 5.0,
            "repeat": repeat, "python": sys.version.split()[0],
            "load_average": [load_before,
                             os.getloadavg()[0] if hasattr(os, "getloadavg") else None]}


def format_startup(doc: dict) -> str:
    """The benchmark as a markdown table."""
    lines = [f"Whole commands, warm caches, median of {doc['repeat']} (floor: "
             f"{doc['floor']} = {doc['floor_seconds']:.3f} s; load average "
             + " → ".join("?" if v is None else f"{v:.2f}" for v in doc["load_average"])
             + "):", "",
             "| command | seconds | × floor | target × floor |", "|---|---:|---:|---:|"]
    for name, row in doc["commands"].items():
        lines.append(f"| {name} | {row['seconds']:.3f} | {row['ratio']:.2f} | "
                     f"≤ {row['target_ratio']:g} |")
    lines.append(f"| exact delay margin of an LQR loop at new numbers, in process | "
                 f"{doc['margin_in_process_ms'] / 1e3:.4f} | — | ≤ "
                 f"{doc['margin_target_ms']:g} ms |")
    return "\n".join(lines) + "\n"
