"""Road profiles: the bump of Eq. 20 and ISO 8608 random roads.

A road gives the displacement ``q(t)`` [m] and its rate ``q̇(t)`` [m/s] under the wheel;
``q̇`` is the exact derivative of ``q``, not a finite difference.

* :class:`Bump` — Eq. 20: ``q = 0.05·sin(4π(t − 1))`` for ``1 < t < 1.25`` s, else 0.
  ``q̇`` jumps at both ends. :meth:`Road.evaluate` gives either one-sided value
  (``side="right"`` or ``"left"``) so that an RK4 step whose ends sit on the jumps
  integrates a smooth input on its interval and keeps fourth order.
* :class:`IsoRoad` — ISO 8608 class A-H by harmonic superposition: sinusoids at the
  spatial frequencies ``n_k = k/(v·period)`` inside ``[n_min, n_max]`` (the standard's
  0.011-2.83 cycles/m), with amplitudes ``√(2·Gd(n_k)·Δn)`` and independent uniform
  phases drawn from ``seed``. ``Gd(n) = Gd(n0)·(n/n0)^(−w)``, ``n0 = 0.1`` cycles/m,
  ``w = 2``, ``Gd(n0)`` the class's geometric mean (A: 16e-6 m³, ×4 per class; C: 256e-6).
  The realisation is periodic with ``period`` [s] (default 100 s); on a uniform grid whose
  step divides the period it is evaluated exactly by one inverse FFT.

Examples
--------
>>> q, qdot = Bump().evaluate([1.125])
>>> round(float(q[0]), 12)
0.05
>>> make_road("iso-c", speed=19.0, seed=1).gd_n0
0.000256
"""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from workbench.core.memory import budget
from workbench.roads.catalog import (
    BUMP_DURATION,
    DEFAULT_ISO_DURATION,
    DEFAULT_ISO_PERIOD,
    DEFAULT_ISO_SPEED,
    ISO_CLASSES,
    ROAD_NAMES,
    default_duration,
)

__all__ = [
    "BUMP_DURATION",
    "DEFAULT_ISO_DURATION",
    "DEFAULT_ISO_PERIOD",
    "DEFAULT_ISO_SPEED",
    "ISO_CLASSES",
    "MAX_HARMONICS",
    "ROAD_NAMES",
    "Bump",
    "IsoRoad",
    "Road",
    "bump_expressions",
    "default_duration",
    "iso_period",
    "make_road",
]

class Road(ABC):
    """A road profile under the wheel."""

    #: Road name as on the command line.
    name: str
    #: Time [s] from which the road moves (settling times are measured from it).
    onset: float = 0.0
    #: ``True`` for an isolated event (bump), ``False`` for a stationary random road.
    transient: bool = True
    #: ``False`` if ``q̇`` jumps somewhere (then one-sided values matter).
    smooth: bool = True

    @abstractmethod
    def evaluate(self, t, side: str = "right") -> tuple[np.ndarray, np.ndarray]:
        """``(q, q̇)`` at the times ``t`` [s].

        Parameters
        ----------
        t : array_like
            Times [s].
        side : {"right", "left"}
            At a jump of ``q̇``: its limit from the right (value just after) or the left.
        """

    def sample(self, step: float, count: int, side: str = "right",
               ) -> tuple[np.ndarray, np.ndarray]:
        """``(q, q̇)`` at ``t = j·step``, ``j = 0 … count − 1``."""
        return self.evaluate(np.arange(count) * step, side)

    def to_dict(self) -> dict:
        """Description for JSON output."""
        return {"name": self.name}


#: Most harmonics an ISO realisation may hold (memory of its evaluation).
MAX_HARMONICS = 5_000_000


def _real(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite real number (got {value!r})")
    return float(value)


def _check_side(side: str) -> None:
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left' (got {side!r})")


@dataclass(frozen=True)
class Bump(Road):
    """The bump of Eq. 20: a half sine of ``height`` [m] lasting ``length`` [s] from ``start``.

    Defaults are the paper's: 0.05 m, from 1 s to 1.25 s (``sin(4π(t − 1))``).
    """

    height: float = 0.05
    start: float = 1.0
    length: float = 0.25
    name: str = field(default="bump", init=False)
    transient: bool = field(default=True, init=False)
    smooth: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        for attr in ("height", "length", "start"):
            object.__setattr__(self, attr, _real(getattr(self, attr), attr))
        for attr in ("height", "length"):
            if getattr(self, attr) <= 0:
                raise ValueError(f"{attr} must be > 0 (got {getattr(self, attr)!r})")
        if self.start < 0:
            raise ValueError(f"start must be >= 0 (got {self.start!r})")

    @property
    def onset(self) -> float:  # type: ignore[override]
        return self.start

    def symbolic(self):
        """Eq. 20 in sympy: ``(q, q̇ right limit, q̇ left limit)`` as functions of ``t``,
        this bump's numbers as Floats (:func:`bump_expressions`).

        The generated C of the embedded demo comes from it, :meth:`evaluate` from the same
        expressions with the numbers as symbols (generated code, cached). Returns three
        ``sympy.Expr``.
        """
        import sympy as sp  # only when the expressions are asked for
        t = sp.Symbol("t", real=True)
        return bump_expressions(t, *(sp.Float(v, 17) for v in (self.start, self.length,
                                                                 self.height)))

    def evaluate(self, t, side: str = "right") -> tuple[np.ndarray, np.ndarray]:
        _check_side(side)
        t = np.asarray(t, dtype=float)
        values = {"t": t, "start": self.start, "length": self.length, "height": self.height}
        with np.errstate(all="ignore"):  # numpy.select evaluates every branch
            q, rate = _bump_functions()["right" if side == "right" else "left"](values)
        return (np.broadcast_to(q, t.shape).astype(float),
                np.broadcast_to(rate, t.shape).astype(float))

    def to_dict(self) -> dict:
        return {"name": self.name, "height": self.height, "start": self.start,
                "length": self.length}


@dataclass(frozen=True)
class IsoRoad(Road):
    """An ISO 8608 random road of class ``road_class`` driven at ``speed`` [m/s].

    Parameters
    ----------
    road_class : str
        ``"A"`` … ``"H"``.
    speed : float
        Vehicle speed v [m/s], > 0.
    seed : int
        Seed of the phases (numpy ``default_rng``), >= 0.
    period : float
        Period [s] of the realisation (its frequency spacing is ``1/period`` Hz), > 0.
    n_min, n_max : float
        Spatial frequency band [cycles/m], ``0 < n_min < n_max``.
    waviness : float
        Exponent ``w`` of the PSD (2 in ISO 8608).
    """

    road_class: str = "C"
    speed: float = DEFAULT_ISO_SPEED
    seed: int = 1
    period: float = 100.0  # DEFAULT_ISO_PERIOD
    n_min: float = 0.011
    n_max: float = 2.83
    waviness: float = 2.0
    n0: float = field(default=0.1, init=False)
    transient: bool = field(default=False, init=False)
    smooth: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        if self.road_class not in ISO_CLASSES:
            raise ValueError(f"road_class must be one of A-H (got {self.road_class!r})")
        for attr in ("speed", "period", "n_min", "n_max", "waviness"):
            object.__setattr__(self, attr, _real(getattr(self, attr), attr))
        if not 0.01 <= self.speed <= 1000:
            raise ValueError(f"speed must be in [0.01, 1000] m/s (got {self.speed!r})")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) \
                or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0 (got {self.seed!r})")
        if not self.period > 0:
            raise ValueError(f"period must be > 0 s (got {self.period!r})")
        if not (0 < self.n_min < self.n_max):
            raise ValueError(f"n_min and n_max must satisfy 0 < n_min < n_max "
                             f"(got {self.n_min!r}, {self.n_max!r})")
        if not 0 < self.waviness <= 10:
            raise ValueError(f"waviness must be in (0, 10] (got {self.waviness!r})")
        count = self.n_max * self.speed * self.period - self.n_min * self.speed * self.period
        if count > MAX_HARMONICS:
            raise ValueError(f"speed·period·(n_max − n_min) must be <= {MAX_HARMONICS} "
                             f"harmonics (got {count:.3g}): lower speed or period")
        harmonics = np.arange(math.ceil(self.n_min * self.speed * self.period),
                              math.floor(self.n_max * self.speed * self.period) + 1)
        if harmonics.size == 0:
            raise ValueError("period too short: no harmonic falls inside [n_min, n_max]")
        frequencies = harmonics / self.period
        psd = self.temporal_psd(frequencies)
        amplitudes = np.sqrt(2.0 * psd / self.period)  # √(2·G(f)·Δf), one-sided G
        phases = np.random.default_rng(self.seed).uniform(0.0, 2 * math.pi, harmonics.size)
        object.__setattr__(self, "_harmonics", harmonics)
        object.__setattr__(self, "_frequencies", frequencies)
        object.__setattr__(self, "_amplitudes", amplitudes)
        object.__setattr__(self, "_phases", phases)

    @property
    def name(self) -> str:  # type: ignore[override]
        return f"iso-{self.road_class.lower()}"

    @property
    def gd_n0(self) -> float:
        """``Gd(n0)`` [m³] of the class (geometric mean)."""
        return ISO_CLASSES[self.road_class]

    def spatial_psd(self, n) -> np.ndarray:
        """One-sided displacement PSD ``Gd(n)`` [m³] of ISO 8608."""
        n = np.asarray(n, dtype=float)
        return self.gd_n0 * (n / self.n0) ** (-self.waviness)

    def temporal_psd(self, f) -> np.ndarray:
        """One-sided PSD of ``q(t)`` [m²/Hz] at ``f = n·v`` Hz: ``Gd(f/v)/v``, inside the band.

        With ``w = 2`` this is ``Gd(n0)·n0²·v/f²``.
        """
        f = np.asarray(f, dtype=float)
        n = f / self.speed
        inside = (n >= self.n_min) & (n <= self.n_max)
        with np.errstate(divide="ignore"):
            return np.where(inside, self.spatial_psd(np.where(inside, n, 1.0)) / self.speed,
                            0.0)

    def evaluate(self, t, side: str = "right") -> tuple[np.ndarray, np.ndarray]:
        _check_side(side)
        t = np.asarray(t, dtype=float)
        flat = t.ravel()
        q = np.empty_like(flat)
        qdot = np.empty_like(flat)
        omega = 2 * math.pi * self._frequencies
        chunk = max(1, 2_000_000 // self._frequencies.size)
        for start in range(0, flat.size, chunk):
            phase = np.outer(flat[start:start + chunk], omega) + self._phases
            q[start:start + chunk] = np.cos(phase) @ self._amplitudes
            qdot[start:start + chunk] = -np.sin(phase) @ (self._amplitudes * omega)
        return q.reshape(t.shape), qdot.reshape(t.shape)

    def sample(self, step: float, count: int, side: str = "right",
               ) -> tuple[np.ndarray, np.ndarray]:
        _check_side(side)
        ratio = self.period / step
        points = round(ratio) if math.isfinite(ratio) else 0
        nyquist_ok = self._harmonics[-1] < points / 2
        # The FFT evaluates a whole period: when that fits the memory budget (a direct sum
        # costs count × harmonics operations, far more whenever the FFT fits).
        affordable = 0 < points and 64 * points <= budget()
        if not affordable or abs(points * step - self.period) > 1e-9 * self.period \
                or not nyquist_ok:
            return super().sample(step, count, side)
        # Σ A_k cos(2π k j/N + φ_k) on the grid is one inverse real FFT (exact, periodic).
        spectrum = np.zeros(points // 2 + 1, dtype=complex)
        spectrum[self._harmonics] = 0.5 * points * self._amplitudes * np.exp(1j * self._phases)
        q = np.fft.irfft(spectrum, n=points)
        qdot = np.fft.irfft(spectrum * (2j * math.pi * np.arange(spectrum.size) / self.period),
                            n=points)
        reps = -(-count // points)
        if reps > 1:
            q, qdot = np.tile(q, reps), np.tile(qdot, reps)
        return q[:count], qdot[:count]

    def to_dict(self) -> dict:
        return {"name": self.name, "road_class": self.road_class, "speed": self.speed,
                "seed": int(self.seed), "period": self.period, "n_min": self.n_min,
                "n_max": self.n_max, "gd_n0": self.gd_n0}


def iso_period(duration: float | None) -> float:
    """Period [s] of an ISO realisation for a run of ``duration`` s: at least the run, whole
    seconds, :data:`DEFAULT_ISO_PERIOD` at the least."""
    if duration is None or duration <= DEFAULT_ISO_PERIOD:
        return DEFAULT_ISO_PERIOD
    return float(math.ceil(duration))


def bump_expressions(t, start, length, height):
    """Eq. 20 — the one definition of the bump: ``(q, q̇ right limit, q̇ left limit)`` in
    ``t`` for the sympy numbers or symbols ``start``, ``length``, ``height``.

    Times within rounding of an end (a grid ``j·h`` never hits 1.25 exactly) count as the
    end; q is continuous (0 at both ends), q̇ jumps at both."""
    import sympy as sp
    end = start + length
    omega = sp.pi / length
    tol = sp.Float(1e-9, 17) * sp.Max(sp.Integer(1), end)
    at_start, at_end = sp.Abs(t - start) <= tol, sp.Abs(t - end) <= tol
    inside = (t > start) & (t < end)
    q = sp.Piecewise((0, at_start | at_end), (height * sp.sin(omega * (t - start)), inside),
                     (0, True))
    rate = height * omega * sp.cos(omega * (t - start))
    right = sp.Piecewise((rate.subs(t, start), at_start), (0, at_end), (rate, inside),
                         (0, True))
    left = sp.Piecewise((0, at_start), (rate.subs(t, end), at_end), (rate, inside),
                        (0, True))
    return q, right, left


def _bump_source() -> str:
    import sympy as sp

    from workbench.core.numeric_code import Function, python_source
    t, start, length, height = sp.symbols("t start length height", real=True)
    q, right, left = bump_expressions(t, start, length, height)
    return python_source([Function("right", [q, right]), Function("left", [q, left])],
                         modules="numpy")


@lru_cache(maxsize=1)
def _bump_functions() -> dict:
    """The bump as generated numpy code of ``t`` and its numbers (derived from
    :func:`bump_expressions` once, cached on disk: no sympy to evaluate it)."""
    from workbench.core.cache import Store
    from workbench.core.numeric_code import load_functions
    from workbench.core.source_digest import derivation_key
    return load_functions(Store("forms"), f"bump-{derivation_key('bump')}.py", _bump_source)


def make_road(name: str, speed: float | None = None, seed: int | None = None,
              duration: float | None = None) -> Road:
    """The road called ``name`` (``"bump"`` or ``"iso-a"`` … ``"iso-h"``).

    ``speed`` [m/s] and ``seed`` apply to ISO roads only (defaults:
    :data:`DEFAULT_ISO_SPEED`, seed 1); giving them for the bump is an error. ``duration``
    [s] is the length of the run the road is for: an ISO road's period (its frequency
    resolution) is then at least that long, so that the realisation never repeats within
    the run (:data:`DEFAULT_ISO_PERIOD` for runs up to that length, which keeps the
    realisation of every shorter run unchanged).
    """
    if name == "bump":
        if speed is not None or seed is not None:
            raise ValueError("speed and seed apply only to the iso-a … iso-h roads, not bump")
        return Bump()
    if name in ROAD_NAMES:
        return IsoRoad(road_class=name[-1].upper(),
                       speed=DEFAULT_ISO_SPEED if speed is None else speed,
                       seed=1 if seed is None else seed, period=iso_period(duration))
    allowed = ", ".join(ROAD_NAMES)
    raise ValueError(f"road must be one of {allowed} (got {name!r})")
