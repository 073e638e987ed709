"""The paper's three cases as controllers: ``passive``, ``adaptive``, ``adaptive-nocomp``.

* ``passive`` — no actuator (u = 0), case (c);
* ``adaptive`` — adaptive backstepping with the delay compensation of Eq. 6, case (a);
* ``adaptive-nocomp`` — the same without the compensation integral in ``e2``, case (b).

Declared here without sympy: the parameters
(:class:`workbench.controllers.adaptive.AdaptiveParameters`)
and the numbers of each law (the gains by their symbols' names, θ̂(0), the warning when
θ = 1/m_s lies outside [θ_min, θ_max]); the expressions (Eqs. 5-12) are those of
:mod:`workbench.controllers.backstepping`, loaded when a law's structure is first needed.

Examples
--------
>>> from workbench.models.registry import get_plant
>>> ADAPTIVE.law_numbers(get_plant("quarter-car")).initial
(0.0025,)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from workbench.controllers.controller import Controller, LawNumbers
from workbench.core.params import Interval, Parameters

__all__ = ["ADAPTIVE", "ADAPTIVE_NOCOMP", "ADAPTIVE_RANGES", "GAIN_NAMES", "PASSIVE",
           "AdaptiveParameters"]

#: Allowed values of the adaptive controller's parameters (θ bounds: the masses of
#: :data:`QUARTER_CAR_RANGES`).
ADAPTIVE_RANGES = {
    "k1": Interval(0.0, 1e6, "1/s", open_low=True), "k2": Interval(0.0, 1e6, "1/s",
                                                                    open_low=True),
    "r": Interval(0.0, 1e3, "1/(kg·J)"),
    "theta_min": Interval(1e-6, 1e3, "1/kg"), "theta_max": Interval(1e-6, 1e3, "1/kg"),
    "theta_hat0": Interval(1e-6, 1e3, "1/kg"),
}

@dataclass(frozen=True)
class AdaptiveParameters(Parameters):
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

    ranges: ClassVar[dict[str, Interval]] = ADAPTIVE_RANGES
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


#: The gains a law reads, by the names of their symbols (the fields of AdaptiveParameters).
GAIN_NAMES = ("k1", "k2", "r", "theta_min", "theta_max")


def _structure(active: bool, compensation: bool):
    def structure(plant, gains: AdaptiveParameters, settings):
        from workbench.controllers.backstepping import law_structure
        return law_structure(plant, active, compensation, gains.e2_theta)
    return structure


def _numbers(active: bool):
    def numbers(plant, vehicle, gains: AdaptiveParameters, settings) -> LawNumbers:
        warnings = ()
        true_theta = plant.numbers(vehicle)["theta"]
        if active and not gains.theta_min <= true_theta <= gains.theta_max:
            warnings = (f"theta = 1/m_s = {true_theta:.6g} 1/kg lies outside [theta_min, "
                        f"theta_max] = [{gains.theta_min:.6g}, {gains.theta_max:.6g}] "
                        "(Eq. 3): the estimate cannot reach it",)
        return LawNumbers(values={name: getattr(gains, name) for name in GAIN_NAMES},
                          initial=(gains.theta_hat0,), warnings=warnings)
    return numbers


def _controller(name: str, label: str, active: bool, compensation: bool, description: str):
    return Controller(name, label, parameters=AdaptiveParameters, description=description,
                      structure=_structure(active, compensation), numbers=_numbers(active),
                      source_key=(name,))


PASSIVE = _controller("passive", "Passive", False, False,
                      "no actuator force (u = 0): the paper's case (c)")
ADAPTIVE = _controller("adaptive", "Adaptive, with delay compensation", True, True,
                       "adaptive backstepping, Eqs. 5-12, with the compensation integral "
                       "in e2 (Eq. 6): the paper's case (a)")
ADAPTIVE_NOCOMP = _controller("adaptive-nocomp", "Adaptive, without delay compensation",
                              True, False, "adaptive backstepping without the compensation "
                              "integral: the paper's case (b)")
