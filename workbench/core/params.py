"""Parameters of the quarter car, the controller and a simulation.

Three frozen dataclasses, validated when built: an invalid value raises ``ValueError``
naming the field and the allowed range (:data:`VEHICLE_RANGES`, :data:`GAIN_RANGES`,
:data:`SETTINGS_RANGES`: every value of a real vehicle and far beyond, but bounded, so that
no backend meets an overflow before the divergence check can see it).

* :class:`Vehicle` — Table 1 of Yao et al. (2019), with the two damping values the
  transcription damaged decided from the evidence (see the class docstring).
* :class:`ControllerGains` — stand-ins for the paper's missing Table 2. Every default is an
  assumption of this workbench, not a value from the paper.
* :class:`SimulationSettings` — the discrete-time contract (README, "The discrete-time contract").

Examples
--------
>>> Vehicle().m_s
324.0
>>> Vehicle(m_s=-1.0)
Traceback (most recent call last):
...
ValueError: m_s must be in [0.001, 1e+06] kg (got -1.0)
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, fields, replace
from functools import lru_cache
from typing import ClassVar

__all__ = ["DIVERGENCE_BOUND", "GAIN_RANGES", "MAX_DELAY_STEPS", "MAX_STEPS",
           "SETTINGS_RANGES", "VEHICLE_RANGES", "ControllerGains", "Interval", "Parameters",
           "SimulationSettings", "Vehicle", "delay_steps"]

#: Tolerance on ``value/step`` (relative to the count) for "is a whole number of steps".
_INTEGER_TOLERANCE = 1e-9
#: Largest number of RK4 steps in one run, and of control periods in the delay line: a
#: larger run would not fit the memory of the sample arrays (a few GB).
MAX_STEPS = 100_000_000
MAX_DELAY_STEPS = 10_000_000
#: |z_s| or |z_u| beyond this [m] (or a non-finite state) ends a run as diverged: part of
#: the discrete-time contract every backend keeps.
DIVERGENCE_BOUND = 1.0


@dataclass(frozen=True)
class Interval:
    """Allowed values of one field: ``[low, high]``, or ``(low, high]`` if ``open_low``.

    >>> Interval(0.0, 10.0, "N·s/m").check("c_sky", 11.0)
    Traceback (most recent call last):
    ...
    ValueError: c_sky must be in [0, 10] N·s/m (got 11.0)
    """

    low: float
    high: float
    unit: str
    open_low: bool = False

    def check(self, name: str, value: float) -> None:
        inside = math.isfinite(value) and value <= self.high and (
            value > self.low if self.open_low else value >= self.low)
        if not inside:
            interval = f"{'(' if self.open_low else '['}{self.low:g}, {self.high:g}]"
            unit = f" {self.unit}" if self.unit else ""
            raise ValueError(f"{name} must be in {interval}{unit} (got {value!r})")


#: Allowed values of the vehicle's fields. Wide enough for any road vehicle (and far
#: beyond), narrow enough that products of parameters and states stay finite in double
#: precision on every backend: a value outside is an input error, not a simulation.
VEHICLE_RANGES = {
    "m_s": Interval(1e-3, 1e6, "kg"), "m_u": Interval(1e-3, 1e6, "kg"),
    "k_s": Interval(0.0, 1e9, "N/m", open_low=True), "delta_s": Interval(0.0, 1e12, "N/m³"),
    "k_u": Interval(0.0, 1e10, "N/m", open_low=True),
    "c_s": Interval(0.0, 1e7, "N·s/m"), "c_u": Interval(0.0, 1e7, "N·s/m"),
    "g": Interval(0.0, 100.0, "m/s²", open_low=True),
    "z_max": Interval(0.0, 10.0, "m", open_low=True),
}
#: Allowed values of the controller gains (θ bounds: the masses of :data:`VEHICLE_RANGES`).
GAIN_RANGES = {
    "k1": Interval(0.0, 1e6, "1/s", open_low=True), "k2": Interval(0.0, 1e6, "1/s",
                                                                    open_low=True),
    "r": Interval(0.0, 1e3, "1/(kg·J)"),
    "theta_min": Interval(1e-6, 1e3, "1/kg"), "theta_max": Interval(1e-6, 1e3, "1/kg"),
    "theta_hat0": Interval(1e-6, 1e3, "1/kg"),
}
#: Allowed values of the simulation settings (the step counts are capped separately).
SETTINGS_RANGES = {
    "dt": Interval(1e-9, 1.0, "s"), "control_period": Interval(1e-9, 10.0, "s"),
    "tau": Interval(0.0, 1e3, "s"), "duration": Interval(0.0, 1e6, "s", open_low=True),
}


@lru_cache(maxsize=128)
def _field_names(cls) -> tuple[str, ...]:
    """The dataclass fields of ``cls``, once per class."""
    return tuple(f.name for f in fields(cls))


class Parameters:
    """Base of a validated, frozen parameter dataclass (of a plant, a controller, a run).

    A subclass is a ``@dataclass(frozen=True)`` with a default for every field and
    declares, for each field, either an :class:`Interval` in ``ranges`` (a real number,
    stored as ``float``) or the allowed strings in ``choices``. Building one validates
    every field: ``ValueError`` naming the field and its allowed values. A field with
    neither is a programming error of the subclass (``TypeError``), so that no parameter
    reaches a backend unchecked.

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Gain(Parameters):
    ...     ranges = {"k": Interval(0.0, 1e3, "1/s")}
    ...     k: float = 1.0
    >>> Gain(k=2).k
    2.0
    >>> Gain(k=-1)
    Traceback (most recent call last):
    ...
    ValueError: k must be in [0, 1000] 1/s (got -1.0)
    """

    ranges: ClassVar[dict[str, Interval]] = {}
    choices: ClassVar[dict[str, tuple[str, ...]]] = {}

    def __post_init__(self) -> None:
        for name in _field_names(type(self)):
            value = getattr(self, name)
            if name in self.choices:
                if value not in self.choices[name]:
                    allowed = ", ".join(repr(c) for c in self.choices[name])
                    raise ValueError(f"{name} must be one of {allowed} (got {value!r})")
                continue
            if name not in self.ranges:
                raise TypeError(f"{type(self).__name__}.{name} declares no range")
            # float first: the abstract numbers.Real check is slow, and a sweep builds
            # parameter sets by the thousand.
            if type(value) is not float and (isinstance(value, bool)
                                             or not isinstance(value, numbers.Real)):
                raise ValueError(f"{name} must be a real number (got {value!r})")
            # Every field a plain float (numpy numbers and ints included), so that JSON,
            # hashing and the generated code see one type.
            object.__setattr__(self, name, float(value))
            self.ranges[name].check(name, float(value))

    def as_dict(self) -> dict[str, float | str]:
        """The fields as a plain ``dict`` (for JSON)."""
        return asdict(self)

    def replace(self, **changes):
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    @classmethod
    def unit(cls, name: str) -> str:
        """The unit of a real field ("" for a choice)."""
        return cls.ranges[name].unit if name in cls.ranges else ""


@dataclass(frozen=True)
class Vehicle(Parameters):
    """The nonlinear quarter car of Eq. 1 (Table 1 of the paper).

    The states are measured from the static equilibrium, as in the paper: gravity does
    not appear in Eqs. 1-2 and the cubic term acts on the deviation of the suspension
    deflection from its static value.

    Damping values. Table 1 of the transcription prints the two dampings as "?,000" and
    "500" N·s/m with the first digit and the order lost. Tyre damping is far below
    suspension damping in every quarter-car data set, so "?,000" is ``c_s`` and 500 is
    ``c_u``. The first digit is the one whose passive bump response reproduces Table 3's
    passive RMS sprung acceleration, 0.7868 m/s² over the 5 s bump run: among
    ``c_s = 1000, 2000, …, 9000`` N·s/m only 1000 comes within 1 % (see
    :func:`workbench.paper.omitted_values.damping_digit_study`, which recomputes this, and
    ``tests/test_omitted_values.py``).

    Attributes
    ----------
    m_s : float
        Sprung mass [kg] (nominal; the controller only knows ``θ = 1/m_s`` lies in
        ``[theta_min, theta_max]``, Eq. 3).
    m_u : float
        Unsprung mass [kg].
    k_s : float
        Linear suspension stiffness [N/m].
    delta_s : float
        Cubic suspension stiffness [N/m³] (Table 1 prints N/m; the cubic term needs N/m³).
    k_u : float
        Tyre stiffness [N/m].
    c_s : float
        Suspension damping [N·s/m] (decided, see above).
    c_u : float
        Tyre damping [N·s/m].
    g : float
        Gravitational acceleration [m/s²], for the static tyre load of Eq. 4a.
    z_max : float
        Suspension working space [m] of Eq. 4b. Not given in the paper; 0.08 m is the
        rattle space of the quarter-car benchmarks this controller family is tested on
        (an assumption).
    """

    m_s: float = 324.0
    m_u: float = 45.0
    k_s: float = 20_000.0
    delta_s: float = 2_000.0
    k_u: float = 180_000.0
    c_s: float = 1_000.0
    c_u: float = 500.0
    g: float = 9.81
    z_max: float = 0.08

    ranges: ClassVar[dict[str, Interval]] = VEHICLE_RANGES

    @property
    def theta(self) -> float:
        """True ``θ = 1/m_s`` [1/kg] (Eq. 2)."""
        return 1.0 / self.m_s

    @property
    def static_tire_load(self) -> float:
        """Static tyre load ``(m_s + m_u)·g`` [N]."""
        return (self.m_s + self.m_u) * self.g


@dataclass(frozen=True)
class ControllerGains(Parameters):
    """Gains of the adaptive backstepping controller (Eqs. 9, 11, 12).

    Table 2 of the paper, which held these values, is missing from every available copy.
    Each default below is an assumption of this workbench, with its reason.

    Attributes
    ----------
    k1 : float
        Gain of the virtual control ``x2d = ẋ1r − k1·e1`` (Eq. 9) [1/s]. Default 10: the
        error dynamics with ``θ̂ = θ`` are ``ė1 = −k1 e1 + e2``, ``ė2 = −e1 − k2 e2``
        (Eqs. 7-12), whose poles with ``k1 = k2 = k`` are ``−k ± j``; ``k = 10`` puts them
        near 1.6 Hz, above the body mode (≈1.2 Hz) so the body is held, and a decade below
        the delay's corner ``1/τ = 100 rad/s`` so the 10 ms delay is a small phase lag.
    k2 : float
        Gain of the control law on ``e2`` (Eq. 12) [1/s]. Default 10 (as ``k1``).
    r : float
        Adaptation gain of Eq. 11 [1/(kg·J)]: ``θ̂̇ = r·e2·(f + u)``. Default 1e-5. With
        ``ė2 ∋ −θ̃·(f + u)`` (Eqs. 8-12) the pair (e2, θ̃) oscillates at
        ``ω_a ≈ √r·|f + u|``; ``|f + u|`` is a few hundred N RMS on the bump and the C road,
        so ``ω_a ≈ 1-3 rad/s``: adaptation slower than the error dynamics (k ≈ 10 rad/s),
        the time-scale separation such designs assume.
    theta_min, theta_max : float
        Bounds of θ = 1/m_s (Eq. 3) [1/kg]. Default: sprung mass between 250 kg and
        450 kg (the nominal 324 kg quarter car from empty to fully loaded, an assumption).
    theta_hat0 : float
        Initial estimate θ̂(0) [1/kg]. Default ``1/400`` (a loaded car): deliberately not
        the true θ, so that the estimate has something to learn.
    e2_theta : {"estimate", "true"}
        θ multiplying the compensation integral in ``e2`` (Eq. 6): the estimate θ̂
        (implementable, default) or the true θ (an oracle, for study).
    """

    k1: float = 10.0
    k2: float = 10.0
    r: float = 1e-5
    theta_min: float = 1.0 / 450.0
    theta_max: float = 1.0 / 250.0
    theta_hat0: float = 1.0 / 400.0
    e2_theta: str = "estimate"

    ranges: ClassVar[dict[str, Interval]] = GAIN_RANGES
    choices: ClassVar[dict[str, tuple[str, ...]]] = {"e2_theta": ("estimate", "true")}

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.theta_min < self.theta_max:
            raise ValueError(
                f"theta_min must be < theta_max (got theta_min={self.theta_min!r}, "
                f"theta_max={self.theta_max!r})"
            )
        if not self.theta_min <= self.theta_hat0 <= self.theta_max:
            raise ValueError(
                f"theta_hat0 must lie in [theta_min, theta_max] = "
                f"[{self.theta_min!r}, {self.theta_max!r}] (got {self.theta_hat0!r})"
            )


def _whole_multiple(value: float, step: float) -> int | None:
    ratio = value / step
    if not math.isfinite(ratio) or ratio > 1e15:  # beyond exact integers in a double
        return None
    n = round(ratio)
    if abs(ratio - n) <= _INTEGER_TOLERANCE * max(1, n):
        return n
    return None


@dataclass(frozen=True)
class SimulationSettings(Parameters):
    """The discrete-time contract of a simulation (README, "The discrete-time contract").

    Attributes
    ----------
    dt : float
        RK4 step [s], > 0.
    control_period : float or None
        Controller sample period [s]; a whole multiple of ``dt``. ``None`` means ``dt``.
    tau : float
        Actuator delay τ [s] (paper: 0.01 s); ``>= 0`` and a whole multiple of the control
        period.
    duration : float
        Simulated horizon T [s]; a whole multiple of ``dt``, at most :data:`MAX_STEPS`
        steps (the delay at most :data:`MAX_DELAY_STEPS` control periods).
    """

    dt: float = 1e-4
    control_period: float | None = None
    tau: float = 0.01
    duration: float = 5.0

    ranges: ClassVar[dict[str, Interval]] = SETTINGS_RANGES

    def __post_init__(self) -> None:
        if self.control_period is None:
            object.__setattr__(self, "control_period", self.dt)
        super().__post_init__()
        if _whole_multiple(self.control_period, self.dt) in (None, 0):
            raise ValueError(
                f"control_period must be a whole multiple (>= 1) of dt={self.dt!r} "
                f"(got {self.control_period!r})"
            )
        if _whole_multiple(self.tau, self.control_period) is None:
            raise ValueError(
                f"tau must be >= 0 and a whole multiple of control_period="
                f"{self.control_period!r} (got {self.tau!r})"
            )
        if _whole_multiple(self.duration, self.dt) in (None, 0):
            raise ValueError(
                f"duration must be a whole multiple (>= 1) of dt={self.dt!r} "
                f"(got {self.duration!r})"
            )
        if self.steps > MAX_STEPS:
            raise ValueError(f"duration/dt must be <= {MAX_STEPS} steps "
                             f"(got {self.steps})")
        if delay_steps(self) > MAX_DELAY_STEPS:
            raise ValueError(f"tau/control_period must be <= {MAX_DELAY_STEPS} periods "
                             f"(got {delay_steps(self)})")

    @property
    def steps(self) -> int:
        """Number of RK4 steps, ``duration/dt``."""
        return _whole_multiple(self.duration, self.dt)

    @property
    def steps_per_control(self) -> int:
        """RK4 steps per control period."""
        return _whole_multiple(self.control_period, self.dt)


def delay_steps(settings: SimulationSettings) -> int:
    """The delay as a whole number ``d = τ / control_period`` of control periods.

    >>> delay_steps(SimulationSettings())
    100
    """
    return _whole_multiple(settings.tau, settings.control_period)
