"""Software-in-the-loop test vectors as files of a C package: what the controller must
command, step by step, on a recorded run of the double-precision python reference
(:func:`workbench.sim.sil_reference.sil_vectors` computes them).

A supplier reruns them on the target: ``<prefix>_vectors.h`` (the inputs, the expected
commands and their tolerances as C arrays in the package's precision, nothing in double),
``<prefix>_vectors.c`` (:c:func:`wb_vectors_run`: the controller stepped through them,
the number of failed steps) and ``vectors_main.c`` (``make vectors`` on the host, ``make
vectors-qemu`` on a Cortex-M4F under ``qemu-arm``); ``vectors.csv`` holds the same
numbers for any other harness.

The run (:data:`VECTOR_ROAD`, :data:`VECTOR_DURATION`) is the bump of Eq. 20 moved to start
one delay after the beginning (its 5 s with 1 s of rest before the bump would be 50 000
steps, 1.6 MB of flash in float; this is 4 000 steps, the whole bump and its settling:
128 kB in float, 224 kB with the adaptive law's three signals), the loop's own settings
otherwise, reference 0. Each control period k gives the measured state ``x_k``, the
python backend's command ``u_k`` and the law's signals after the step (``theta_hat``,
``e1``, ``e2``: the memory's course shows in them, which the command's tolerance alone
would let pass), each signal with the tolerance of the same rule on its own scale. The
controller runs with its default limits (the actuator rating) when the reference stays
within them — then every step must also report status 0 — and with limits that never
bind otherwise (the reference's actuator is ideal), which the header says.

Tolerance of step k (:func:`tolerance`): ``u_round · (n + k) · (|u_k| + max|u|)``, the
first-order bound of the rounding error of the package's arithmetic in its precision
(``u_round`` = 2⁻²⁴ in float, 2⁻⁵³ in double): ``n``, the number of operations of the law
(casadi's instruction count of the package's function), each rounding once relative to
the scale of the command, and one more rounding per period accumulated through the
law's memory and the window of the delay line (both summed compensated in C, so the
bound is loose there). ``max|u|`` scales the absolute part: near a zero crossing of
``u`` the error is that of the terms that cancel, each of the command's size at most.
No recorded digits: the bound follows from the precision and the law.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.codegen.firmware_source import c_real_literal

__all__ = ["UNIT_ROUNDOFF", "VECTOR_BUMP_START", "VECTOR_DURATION", "VECTOR_ROAD",
           "tolerance", "vector_fields", "vectors_csv", "vectors_data"]

#: Unit roundoff of each precision of a package.
UNIT_ROUNDOFF = {"float": 2.0 ** -24, "double": 2.0 ** -53}

#: Seconds of the vectors' run.
VECTOR_DURATION = 0.4


#: The vectors' road, in words: the bump of Eq. 20 starting at 10 ms (its start, the
#: vectors' :data:`VECTOR_BUMP_START`).
VECTOR_ROAD = "bump (Eq. 20) of 0.05 m, 0.25 s, starting at t = 0.01 s"

#: When the vectors' bump starts [s].
VECTOR_BUMP_START = 0.01


def tolerance(u: np.ndarray, precision: str, operations: int) -> np.ndarray:
    """The tolerance of each expected command ``u`` (see the module docstring).

    Examples
    --------
    >>> tolerance(np.array([0.0, 2.0]), "double", 10) / 2.0 ** -53
    array([20., 44.])
    """
    u = np.asarray(u, dtype=float)
    steps = np.arange(u.size)
    scale = float(np.max(np.abs(u))) if u.size else 0.0
    return UNIT_ROUNDOFF[precision] * (operations + steps) * (np.abs(u) + scale)


def _c_values(values, precision: str) -> str:
    """The numbers of ``values`` as C literals of the package's precision."""
    return ", ".join(c_real_literal(v, "a test vector", precision) for v in np.ravel(values))


def vectors_data(vectors: dict, precision: str) -> str:
    """The vectors as the C arrays of ``wb_vectors.c``, in the package's precision."""
    x, u = vectors["x"], vectors["u"]
    rows = "\n".join(f"  {{{_c_values(row, precision)}}}," for row in x)
    refs = "\n".join(f"  {{{_c_values(row, precision)}}}," for row in vectors["ref"])
    return f"""/* the measured state of each control period (WB_STATE_* order) */
static const wb_ctrl_real wb_vector_x[{len(u)}][WB_NX] = {{
{rows}
}};
/* the reference (x1r, x1r_dot, x1r_ddot) of each period */
static const wb_ctrl_real wb_vector_ref[{len(u)}][3] = {{
{refs}
}};
/* the command the controller must send, and how far it may be from it */
static const wb_ctrl_real wb_vector_u[{len(u)}] = {{
  {_c_values(u, precision)}
}};
static const wb_ctrl_real wb_vector_tolerance[{len(u)}] = {{
  {_c_values(vectors["tolerance"], precision)}
}};
/* the law's signals after the step (c.signals, WB_SIGNAL_* order), and their tolerances */
static const wb_ctrl_real wb_vector_signals[{len(u)}][WB_SIGNALS_SIZE] = {{
{_rows(vectors["signals"], precision)}
}};
static const wb_ctrl_real wb_vector_signal_tolerance[{len(u)}][WB_SIGNALS_SIZE] = {{
{_rows(vectors["signal_tolerance"], precision)}
}};"""


def _rows(values, precision: str) -> str:
    """C rows of a steps × n array (one 0 per row where n is 0: arrays of length 1)."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 1 or values.shape[1] == 0:
        values = np.zeros((values.shape[0], 1))
    return "\n".join(f"  {{{_c_values(row, precision)}}}," for row in values)


def vector_fields(vectors: dict, precision: str) -> dict[str, str]:
    """The ``${…}`` fields of the vectors' templates."""
    return {
        "VECTOR_DATA": vectors_data(vectors, precision),
        "VECTOR_STEPS": str(len(vectors["u"])),
        "VECTOR_RATED": str(int(vectors["rated"])),
        "VECTOR_OPERATIONS": str(vectors["operations"]),
        "VECTOR_RUN": f"{vectors['road']}, {vectors['duration']:g} s, reference 0, every "
                      "state 0 at t = 0.",
        "VECTOR_LIMITS": ("the defaults (the actuator rating: the reference stays within "
                          "it); every status must be 0." if vectors["rated"] else
                          "none that bind (the reference exceeds the actuator rating: its "
                          "actuator is ideal)."),
    }


def vectors_csv(vectors: dict, state_names) -> str:
    """The vectors as CSV: ``k``, the states, the reference, ``u``, ``tolerance``, the
    law's signals and their tolerances (shortest round-trip decimals of the double
    reference)."""
    names = vectors["signal_names"]
    header = ["k", *state_names, "x1r", "x1r_dot", "x1r_ddot", "u", "tolerance", *names,
              *(f"{n}_tolerance" for n in names)]
    lines = [",".join(header)]
    for k in range(len(vectors["u"])):
        values = [*vectors["x"][k], *vectors["ref"][k], vectors["u"][k],
                  vectors["tolerance"][k], *vectors["signals"][k][:len(names)],
                  *vectors["signal_tolerance"][k][:len(names)]]
        lines.append(",".join([str(k), *(repr(float(v)) for v in values)]))
    if any(not math.isfinite(float(v)) for v in vectors["u"]):
        raise ValueError("test vectors must be finite")
    return "\n".join(lines) + "\n"
