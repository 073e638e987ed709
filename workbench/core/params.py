"""Parameters: the validated, frozen dataclass every plant, controller and run declares its
numbers with, and the settings of a simulation.

* :class:`Parameters` — the base: a range (:class:`Interval`) for each real field, the
  allowed strings for a choice; an invalid value raises ``ValueError`` naming the field and
  the allowed range (bounded, so that no backend meets an overflow before the divergence
  check can see it). The command line's parameter flags are generated from the fields.
* :class:`SimulationSettings` — the discrete-time contract (README, "The discrete-time
  contract"): duration, step, control period, delay.

The parameters of the paper's plant and controller are declared beside them:
:class:`workbench.models.quarter_car_declaration.QuarterCarParameters` (Table 1) and
:class:`workbench.controllers.adaptive.AdaptiveParameters` (the missing Table 2).

Examples
--------
>>> SimulationSettings().duration
5.0
>>> SimulationSettings(dt=-1.0)
Traceback (most recent call last):
...
ValueError: dt must be in [1e-09, 1] s (got -1.0)
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, fields, replace
from functools import lru_cache
from typing import ClassVar

__all__ = ["DIVERGENCE_BOUND", "MAX_DELAY_STEPS", "MAX_STEPS", "SETTINGS_RANGES", "Interval",
           "Parameters", "SimulationSettings", "delay_steps"]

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

    def to_dict(self) -> dict[str, float | str]:
        """The fields as a plain ``dict`` (for JSON)."""
        return asdict(self)

    def as_dict(self) -> dict[str, float | str]:
        """The former name of :meth:`to_dict` (deprecated, removed in 0.3.0)."""
        from workbench.core.deprecation import deprecated_name
        deprecated_name(type(self).__name__, "as_dict()", "to_dict()")
        return self.to_dict()

    def replace(self, **changes):
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    @classmethod
    def unit(cls, name: str) -> str:
        """The unit of a real field ("" for a choice)."""
        return cls.ranges[name].unit if name in cls.ranges else ""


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
