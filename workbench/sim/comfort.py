"""Ride comfort by ISO 2631-1:1997: the Wk frequency weighting and the comfort bands.

The vertical whole-body weighting ``Wk`` of ISO 2631-1 (Annex A, Table A.2) is the product
of four analog second-order sections (``s`` the Laplace variable, ``ω_i = 2π f_i``):

* band limiting, high-pass  ``H_h = s² / (s² + √2·ω1·s + ω1²)``,           f1 = 0.4 Hz;
* band limiting, low-pass   ``H_l = ω2² / (s² + √2·ω2·s + ω2²)``,          f2 = 100 Hz;
* acceleration–velocity transition
  ``H_t = (1 + s/ω3) / (1 + s/(Q4·ω4) + s²/ω4²)``,        f3 = f4 = 12.5 Hz, Q4 = 0.63;
* upward step
  ``H_s = (s² + s·ω5/Q5 + ω5²) / (s² + s·ω6/Q6 + ω6²)``,
  f5 = 2.37 Hz, Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91 (gain (f5/f6)² ≈ 0.5 at low
  frequency, 1 at high frequency).

:func:`wk_response` evaluates ``Wk(j2πf)`` (it reproduces the standard's tabulated values,
e.g. |Wk| = 0.418 at 0.5 Hz, 1.054 at 6.3 Hz). :func:`wk_sections` discretises each section
for the sample time ``dt`` by the bilinear transform pre-warped at the section's own
frequency (ω1, ω2, ω4 and √(ω5·ω6)), so that each corner is exact; the result is an
``(4, 6)`` array of second-order sections ``[b0, b1, b2, 1, a1, a2]`` in the layout of
``scipy.signal.sosfilt``, and :func:`wk_filter` applies them with exactly the recurrence
of ``sosfilt`` (direct form II transposed per section, zero initial state):

    for each section [b0, b1, b2, 1, a1, a2], its state (w1, w2) = (0, 0), input x_k:
        y_k = b0·x_k + w1
        w1  = b1·x_k − a1·y_k + w2
        w2  = b2·x_k − a2·y_k
    (the output y_k of a section is the input x_k of the next, in the order of the rows).

**Accuracy with dt.** The bilinear map compresses the frequency axis towards Nyquist
``fs/2 = 1/(2·dt)``: pre-warping keeps each corner exact, but the shape between corners
is exact only for ``f ≪ fs/2``. Measured against :func:`wk_response` over 0.1-100 Hz
(``tests/test_comfort.py``): at the workbench's default dt = 1e-4 s (fs = 10 kHz) the
discrete |Wk| is within 0.04 %; at dt = 1e-3 s within 1.4 % up to 80 Hz and 3.3 % at the
100 Hz band edge; at dt = 2e-3 s the band edge is 13 % low, at 4e-3 s 59 % low. For
``dt >= 1/(2·f2) = 5 ms`` the low-pass corner lies at or beyond Nyquist and no such
section exists: :func:`wk_sections` raises ``ValueError`` and the comfort metrics of
such a run are ``None`` (:func:`weighting_available`).

The comfort reactions of ISO 2631-1 Annex C (C.2.3) are overlapping bands of the
weighted RMS; :func:`comfort_labels` gives every band a value falls in.

**When the RMS rates nothing** (ISO 2631-1, 6.3.3). The basic evaluation by the weighted
RMS ``a_w`` "may underestimate the effects of vibration" for occasional shocks and
transients: it is not sufficient when

    MTVV / a_w > 1.5        or        VDV / (a_w · T^¼) > 1.75

(:data:`MTVV_RATIO_LIMIT`, :data:`VDV_RATIO_LIMIT`; ``T`` the measurement duration [s]).
:func:`basic_method_check` computes both ratios. A transient such as the bump exceeds
both, and its ``a_w`` falls with the length of the run (the same event averaged over a
longer ``T``) while VDV and MTVV stay: a comfort band read from that RMS would change with
the chosen duration. :func:`workbench.sim.metrics.comfort` then withholds the band.

Examples
--------
>>> round(float(abs(wk_response(6.3))), 3)
1.054
>>> comfort_labels(0.55)
['a little uncomfortable', 'fairly uncomfortable']
"""

from __future__ import annotations

import ctypes
import math
from functools import lru_cache

import numpy as np

__all__ = ["COMFORT_BANDS", "MTVV_RATIO_LIMIT", "MTVV_WINDOW", "TRANSIENT_LABEL",
           "VDV_RATIO_LIMIT", "WK_FREQUENCIES", "basic_method_check", "comfort_label",
           "comfort_labels", "weighting_available", "weighting_unavailable_reason",
           "wk_filter", "wk_response", "wk_sections"]

#: The Wk parameters of ISO 2631-1 Table A.2: corner frequencies [Hz] and quality factors.
WK_FREQUENCIES = {"f1": 0.4, "f2": 100.0, "f3": 12.5, "f4": 12.5, "q4": 0.63,
                  "f5": 2.37, "q5": 0.91, "f6": 3.35, "q6": 0.91}
#: Integration time of the running RMS of the MTVV (ISO 2631-1, 6.3.1: τ = 1 s) [s].
MTVV_WINDOW = 1.0
#: ISO 2631-1, 6.3.3, Eq. (9): the basic method is not sufficient above MTVV/a_w = 1.5.
MTVV_RATIO_LIMIT = 1.5
#: ISO 2631-1, 6.3.3, Eq. (10): ... nor above VDV/(a_w·T^¼) = 1.75.
VDV_RATIO_LIMIT = 1.75
#: The comfort label of a run the weighted RMS cannot rate (6.3.3).
TRANSIENT_LABEL = "transient: the RMS underestimates; see VDV/MTVV"
#: ISO 2631-1 Annex C.2.3: comfort reactions by weighted RMS [m/s²], ``(low, high,
#: label)``; the bands overlap as the standard prints them (``low`` inclusive, ``high``
#: inclusive except the open ends: "less than 0.315", "greater than 2").
COMFORT_BANDS = ((-math.inf, 0.315, "not uncomfortable"),
                 (0.315, 0.63, "a little uncomfortable"),
                 (0.5, 1.0, "fairly uncomfortable"),
                 (0.8, 1.6, "uncomfortable"),
                 (1.25, 2.5, "very uncomfortable"),
                 (2.0, math.inf, "extremely uncomfortable"))


def _analog_sections() -> list[tuple[list[float], list[float], float]]:
    """``(numerator, denominator, pre-warp ω [rad/s])`` of each analog section (s-domain
    coefficients, highest power first), in the order of the module docstring."""
    p = WK_FREQUENCIES
    w1, w2, w3, w4, w5, w6 = (2 * math.pi * p[k] for k in ("f1", "f2", "f3", "f4", "f5",
                                                           "f6"))
    root2 = math.sqrt(2.0)
    return [([1.0, 0.0, 0.0], [1.0, root2 * w1, w1 * w1], w1),
            ([0.0, 0.0, w2 * w2], [1.0, root2 * w2, w2 * w2], w2),
            ([0.0, w4 * w4 / w3, w4 * w4], [1.0, w4 / p["q4"], w4 * w4], w4),
            ([1.0, w5 / p["q5"], w5 * w5], [1.0, w6 / p["q6"], w6 * w6],
             math.sqrt(w5 * w6))]


def wk_response(f) -> np.ndarray:
    """The analog weighting ``Wk(j·2πf)`` (complex) at the frequencies ``f`` [Hz]."""
    s = 2j * math.pi * np.asarray(f, dtype=float)
    out = np.ones_like(s)
    for num, den, _ in _analog_sections():
        out = out * np.polyval(num, s) / np.polyval(den, s)
    return out


def weighting_available(dt: float) -> bool:
    """Whether :func:`wk_sections` exists for ``dt`` [s]: the 100 Hz band edge below
    Nyquist, ``dt < 1/(2·f2)``."""
    return math.isfinite(dt) and 0 < dt < 1 / (2 * WK_FREQUENCIES["f2"])


def weighting_unavailable_reason(dt: float) -> str | None:
    """Why the comfort metrics of a run with step ``dt`` [s] are ``None``, in one sentence;
    ``None`` if Wk exists for ``dt`` (:func:`weighting_available`)."""
    if weighting_available(dt):
        return None
    edge = WK_FREQUENCIES["f2"]
    return (f"no ISO 2631-1 comfort metrics (wk_rms, vdv, mtvv, crest factor are null): "
            f"dt = {dt:g} s puts Nyquist at {1 / (2 * dt):g} Hz, at or below Wk's "
            f"{edge:g} Hz band edge, so the weighting filter does not exist; use "
            f"dt < {1 / (2 * edge):g} s")


def basic_method_check(wk_rms: float, mtvv: float, vdv: float, duration: float) -> dict:
    """ISO 2631-1, 6.3.3: whether the weighted RMS alone rates the run.

    Parameters
    ----------
    wk_rms : float
        Weighted RMS ``a_w`` [m/s²].
    mtvv : float
        Maximum transient vibration value [m/s²].
    vdv : float
        Vibration dose value [m/s^1.75].
    duration : float
        The measurement duration ``T`` the RMS and the VDV are taken over [s].

    Returns
    -------
    dict
        ``mtvv_ratio`` = MTVV/a_w, ``vdv_ratio`` = VDV/(a_w·T^¼) (``None`` for a_w = 0),
        ``basic_method_sufficient`` (both ratios within :data:`MTVV_RATIO_LIMIT` and
        :data:`VDV_RATIO_LIMIT`; ``True`` without vibration) and ``reason`` (``None`` when
        sufficient, else which ratio exceeds which limit).

    Examples
    --------
    >>> basic_method_check(0.4796, 1.045, 1.47, 5.0)["basic_method_sufficient"]
    False
    """
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite number > 0 s (got {duration!r})")
    if wk_rms <= 0:
        return {"mtvv_ratio": None, "vdv_ratio": None, "basic_method_sufficient": True,
                "reason": None}
    mtvv_ratio = mtvv / wk_rms
    vdv_ratio = vdv / (wk_rms * duration**0.25)
    exceeded = []
    if mtvv_ratio > MTVV_RATIO_LIMIT:
        exceeded.append(f"MTVV/a_w = {mtvv_ratio:.3g} > {MTVV_RATIO_LIMIT:g}")
    if vdv_ratio > VDV_RATIO_LIMIT:
        exceeded.append(f"VDV/(a_w·T^¼) = {vdv_ratio:.3g} > {VDV_RATIO_LIMIT:g}")
    return {"mtvv_ratio": mtvv_ratio, "vdv_ratio": vdv_ratio,
            "basic_method_sufficient": not exceeded,
            "reason": ("; ".join(exceeded) + " (ISO 2631-1, 6.3.3): the weighted RMS "
                       "underestimates this run; rate it by VDV and MTVV") if exceeded
            else None}


@lru_cache(maxsize=16)
def _sections(dt: float) -> np.ndarray:
    rows = []
    for num, den, warp in _analog_sections():
        # Bilinear s = k·(1 − z⁻¹)/(1 + z⁻¹) with k = ω/tan(ω·dt/2): exact at ω.
        k = warp / math.tan(warp * dt / 2)
        (b0, b1, b2), (a0, a1, a2) = num, den
        bz = [b0 * k * k + b1 * k + b2, 2 * (b2 - b0 * k * k), b0 * k * k - b1 * k + b2]
        az = [a0 * k * k + a1 * k + a2, 2 * (a2 - a0 * k * k), a0 * k * k - a1 * k + a2]
        rows.append([bz[0] / az[0], bz[1] / az[0], bz[2] / az[0], 1.0, az[1] / az[0],
                     az[2] / az[0]])
    out = np.array(rows)
    out.flags.writeable = False  # cached: shared
    return out


def wk_sections(dt: float) -> np.ndarray:
    """The discrete Wk for sample time ``dt`` [s]: ``(4, 6)`` second-order sections.

    Rows ``[b0, b1, b2, 1, a1, a2]`` (``scipy.signal.sosfilt``'s layout), each section the
    bilinear transform of its analog section pre-warped at its own frequency (module
    docstring). ``ValueError`` unless ``0 < dt < 5e-3`` s (:func:`weighting_available`).
    """
    if not weighting_available(dt):
        raise ValueError(f"dt must be in (0, {1 / (2 * WK_FREQUENCIES['f2']):g}) s for the "
                         f"ISO 2631-1 Wk weighting: its {WK_FREQUENCIES['f2']:g} Hz band "
                         f"edge must lie below Nyquist (got {dt!r})")
    return _sections(float(dt))


def wk_filter(signal, dt: float) -> np.ndarray:
    """``signal`` (sampled every ``dt`` s, at rest before its first sample) weighted by Wk:
    ``scipy.signal.sosfilt(wk_sections(dt), signal)``, zero initial state.

    The recurrence runs as compiled C (``workbench/codegen/c/sos_filter.c``, the same
    direct form II transposed, built once into the compile cache) when a C compiler is
    there: importing ``scipy.signal`` costs more than a whole compiled run. Without one,
    ``scipy.signal.sosfilt`` itself."""
    sections = np.ascontiguousarray(wk_sections(dt), dtype=float)
    x = np.ascontiguousarray(signal, dtype=float)
    library = _sos_library()
    if library is None:
        from scipy.signal import sosfilt
        return sosfilt(np.array(sections), x)  # sosfilt wants writable coefficients
    y = np.empty_like(x)
    double_p = ctypes.POINTER(ctypes.c_double)
    status = library.wb_sos_filter(x.size, sections.shape[0],
                                   sections.ctypes.data_as(double_p),
                                   x.ctypes.data_as(double_p), y.ctypes.data_as(double_p))
    if status != 0:
        raise ValueError(f"wk_filter: {sections.shape[0]} sections refused by the filter")
    return y


@lru_cache(maxsize=1)
def _sos_library():
    """The compiled filter (``None`` without a usable C compiler: then scipy's)."""
    from workbench.codegen.compiler import CompilerError, load_shared, template
    try:
        library = load_shared(template("sos_filter.c"), "wb_sos_filter")
    except CompilerError:
        return None
    library.wb_sos_filter.restype = ctypes.c_int
    library.wb_sos_filter.argtypes = [ctypes.c_long, ctypes.c_int,
                                      *[ctypes.POINTER(ctypes.c_double)] * 3]
    return library


def comfort_labels(weighted_rms: float) -> list[str]:
    """Every comfort reaction of ISO 2631-1 Annex C.2.3 whose band holds ``weighted_rms``
    [m/s²] (two where the standard's bands overlap, e.g. 0.5-0.63)."""
    v = float(weighted_rms)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"weighted_rms must be a finite number >= 0 m/s² (got {v!r})")
    out = []
    for low, high, label in COMFORT_BANDS:
        if math.isinf(low):
            inside = v < high  # "less than"
        elif math.isinf(high):
            inside = v > low  # "greater than"
        else:
            inside = low <= v <= high
        if inside:
            out.append(label)
    return out


def comfort_label(weighted_rms: float) -> str:
    """:func:`comfort_labels` as one string (``" / "`` between overlapping bands)."""
    return " / ".join(comfort_labels(weighted_rms))
