"""The analysis of a closed loop at rest, as three verbs of the public API: its delay
margin, its characteristic roots and a certified delay bound — each a typed result.

Each verb takes a :class:`~workbench.closed_loop.ClosedLoop` (or a controller name, built
with the defaults, as :func:`~workbench.sim.simulation.simulate` takes one), linearises it
at rest once (:func:`~workbench.lti.linear_loop.linearize`, derived once per structure)
and hands the linear loop to the engine that does the work:

* :func:`margins` — the exact delay margin by the crossing method
  (:func:`~workbench.lti.margins.delay_margin`: the smallest τ with a root on the imaginary
  axis), optionally the classical margins of the loop broken at the actuator;
* :func:`roots` — the rightmost roots of the characteristic quasi-polynomial at one delay
  (:func:`~workbench.lti.spectral_roots.characteristic_roots`: spectral collocation,
  counted by the argument principle);
* :func:`certify` — the Bessel-Legendre Lyapunov-Krasovskii bound, every certificate
  verified after solving (:func:`~workbench.lti.delay_certificate.certify_loop`).

The results are frozen dataclasses: the numbers a reader asks for as typed fields, and
``to_dict()`` for the complete JSON-ready record the engine produced (what ``--json`` of
the matching command prints for a loop).

Examples
--------
>>> from workbench.lti.loop_analysis import margins
>>> m = margins("lqr")
>>> m.stable_without_delay and 0.0 < m.delay_margin < 1.0
True
>>> sorted(m.to_dict())[:2]
['crossing_frequency', 'crossings']
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

__all__ = ["Certificate", "Margins", "Roots", "certify", "margins", "roots"]


def _loop(loop):
    """A ClosedLoop from a loop or a controller name (the defaults for the rest)."""
    from workbench.closed_loop import ClosedLoop
    if isinstance(loop, ClosedLoop):
        return loop
    if isinstance(loop, str):
        return ClosedLoop.build(loop)
    raise ValueError(f"loop: a ClosedLoop or a controller name (got {type(loop).__name__})")


def _plain(record) -> dict:
    """A JSON-ready copy of an engine's record (numpy to Python numbers and lists, keys to
    strings, non-finite numbers to None): what ``--json`` prints."""
    import json

    from workbench.core.json_output import dumps
    return json.loads(dumps(dict(record)))


def _freeze(value):
    if isinstance(value, dict):
        return MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    return value


def _frozen(mapping) -> Mapping | None:
    """A read-only copy, all the way down (the results are frozen: a caller cannot change
    one in place)."""
    return None if mapping is None else _freeze(_plain(mapping))


def _number(value, name: str) -> float:
    """``value`` as a float if it is a real number (not a string, not a bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number (got {value!r})")
    return float(value)


def _tau(loop, tau) -> float:
    """The delay of the analysis: ``tau`` if given, else the loop's (its control period
    when the loop has none: the linearisation needs τ > 0)."""
    if tau is not None:
        return _number(tau, "tau")
    from workbench.lti.margins import rest_delay
    return rest_delay(loop)


@dataclass(frozen=True)
class Margins:
    """The delay margin of a loop linearised at rest (:func:`margins`).

    Attributes
    ----------
    delay_margin : float or None
        Smallest delay [s] with a closed-loop root on the imaginary axis; None when there
        is none (``reason`` says why).
    crossing_frequency : float or None
        Frequency [rad/s] of that root (0.0 for a real root through s = 0).
    stable_without_delay : bool
        Whether the loop at τ → 0 has every root in Re s < 0.
    reason : str or None
        None when a finite margin exists; ``"passive"``, ``"unstable without delay"``,
        ``"no crossing"`` (stable for every delay) or ``"marginally stable …"``.
    loop_margins : Mapping or None
        The classical margins of the loop broken at the actuator at the loop's τ (gain,
        phase, the delay and disk margins), when asked for (read-only).
    record : Mapping
        The engine's complete record, read-only (:meth:`to_dict` gives a copy).
    """

    delay_margin: float | None
    crossing_frequency: float | None
    stable_without_delay: bool
    reason: str | None
    loop_margins: Mapping | None = field(default=None, compare=False, hash=False)
    record: Mapping = field(default_factory=dict, repr=False, compare=False, hash=False)

    def to_dict(self) -> dict:
        """The complete JSON-ready record (a copy): every crossing (``omega``, ``tau``,
        ``direction``, ``abs_z``) besides the fields."""
        return _plain(self.record)


@dataclass(frozen=True)
class Roots:
    """The rightmost characteristic roots of a loop linearised at rest (:func:`roots`).

    Attributes
    ----------
    tau : float
        The delay [s].
    roots : tuple of complex
        By decreasing real part (complex pairs both), the spurious ones excluded.
    spectral_abscissa : float or None
        The largest real part among them; None when no root was found (``reason`` says
        why).
    stable : bool or None
        ``spectral_abscissa < 0`` when ``verified``; None otherwise (no verdict).
    verified : bool
        Whether the argument principle counted as many roots right of the reported ones'
        half plane as were found (none is missing).
    reason : str or None
        Why the result is not verified.
    record : Mapping
        The engine's complete record, read-only (:meth:`to_dict` gives a copy).
    """

    tau: float
    roots: tuple[complex, ...]
    spectral_abscissa: float | None
    stable: bool | None
    verified: bool
    reason: str | None
    record: Mapping = field(default_factory=dict, repr=False, compare=False, hash=False)

    def to_dict(self) -> dict:
        """The complete JSON-ready record, a copy (roots as ``[Re, Im]``, the degree, the
        residuals, the argument principle's count, the spurious roots)."""
        return _plain(self.record)


@dataclass(frozen=True)
class Certificate:
    """A certified delay bound of a loop linearised at rest (:func:`certify`).

    Attributes
    ----------
    bound : float or None
        The largest delay [s] whose certificate was verified: exponentially stable for
        every constant delay in (0, bound]. None when none verified (``reason``).
    order : int or None
        The Bessel-Legendre order that gave it.
    verified : bool
    reason : str or None
    exact_margin : float or None
        The exact delay margin (crossing method), for comparison.
    ratio : float or None
        ``bound / exact_margin`` (≤ 1 for a valid bound).
    record : Mapping
        The engine's complete record, read-only (:meth:`to_dict` gives a copy).
    """

    bound: float | None
    order: int | None
    verified: bool
    reason: str | None
    exact_margin: float | None
    ratio: float | None
    record: Mapping = field(default_factory=dict, repr=False, compare=False, hash=False)

    def to_dict(self) -> dict:
        """The complete JSON-ready record, a copy: every order's bound, solver, status
        and time (orders as string keys), the form of the equation certified, and the
        verified certificate's matrices (as lists)."""
        return _plain(self.record)


def margins(loop, *, all_margins: bool = False, band: tuple[float, float] | None = None
            ) -> Margins:
    """The exact delay margin of ``loop`` linearised at rest.

    Parameters
    ----------
    loop : ClosedLoop or str
        A loop, or a controller name (the default plant and numbers).
    all_margins : bool
        Also the classical margins of the loop broken at the actuator at the loop's τ (a
        frequency scan, ~0.1 s).
    band : (float, float), optional
        The band [rad/s] that scan searches for crossings (default
        :data:`~workbench.lti.margins.DEFAULT_BAND`).

    Returns
    -------
    Margins

    Raises
    ------
    ValueError
        For a law the linearisation does not support (one line naming why).
    """
    from workbench.lti.margins import DEFAULT_BAND, margin_record
    if band is None:
        band = DEFAULT_BAND
    elif isinstance(band, str | bytes) or not isinstance(band, Iterable):
        raise ValueError(f"band must be two frequencies [rad/s], low < high (got {band!r})")
    else:
        given = tuple(band)
        if len(given) != 2:
            raise ValueError(f"band must be two frequencies [rad/s] (got {len(given)})")
        low, high = (_number(v, "band") for v in given)
        if not (0 < low < high and math.isfinite(high)):
            raise ValueError(f"band must be two frequencies [rad/s] with 0 < low < high "
                             f"(got {given!r})")
        band = (low, high)
    record = margin_record(_loop(loop), all_margins, band)
    return Margins(record["delay_margin"], record["crossing_frequency"],
                   bool(record["stable_without_delay"]), record["reason"],
                   _frozen(record.get("loop_margins")), MappingProxyType(record))


def roots(loop, tau: float | None = None, count: int = 8) -> Roots:
    """The ``count`` rightmost characteristic roots of ``loop`` at delay ``tau``.

    Parameters
    ----------
    loop : ClosedLoop or str
    tau : float, optional
        Delay [s] (default the loop's own, its control period if it has none).
    count : int
        How many roots (a complex pair is not split).

    Returns
    -------
    Roots
    """
    from workbench.lti.linear_loop import linearize
    from workbench.lti.spectral_roots import characteristic_roots
    loop = _loop(loop)
    tau = _tau(loop, tau)
    if isinstance(count, bool):  # an int to Python, not a count
        raise ValueError(f"count must be an integer in [1, 200] (got {count!r})")
    found = characteristic_roots(linearize(loop, tau), tau, count=count)
    abscissa = found.spectral_abscissa  # None when Newton converged from no eigenvalue
    return Roots(float(found.tau), tuple(complex(re, im) for re, im in found.roots),
                 None if abscissa is None else float(abscissa), found.stable,
                 bool(found.verified), found.reason, MappingProxyType(found.to_dict()))


def certify(loop, orders: Iterable[int] = range(0, 3), rtol: float = 1e-4) -> Certificate:
    """A delay bound of ``loop`` linearised at rest, certified by verified LMIs.

    Parameters
    ----------
    loop : ClosedLoop or str
    orders : iterable of int
        The Bessel-Legendre orders to try (higher: less conservative, slower).
    rtol : float
        Relative tolerance of the bisection on the bound.

    Returns
    -------
    Certificate
    """
    from workbench.lti.delay_certificate import MAX_ORDER, certify_loop
    from workbench.lti.linear_loop import linearize
    if isinstance(orders, str | bytes) or not isinstance(orders, Iterable):
        raise ValueError(f"orders must be integers in [0, {MAX_ORDER}] (got {orders!r})")
    orders = tuple(orders)
    if not orders or not all(isinstance(k, int) and not isinstance(k, bool)
                             and 0 <= k <= MAX_ORDER for k in orders):
        raise ValueError(f"orders must be at least one integer in [0, {MAX_ORDER}] "
                         f"(got {orders!r})")
    loop = _loop(loop)
    found = certify_loop(linearize(loop, _tau(loop, None)), orders, _number(rtol, "rtol"))
    record = {**found, "orders": {n: b.to_dict() for n, b in found["orders"].items()}}
    return Certificate(record["bound"], record["order"], bool(record["verified"]),
                       record["reason"], record["exact_margin"], record["ratio"],
                       MappingProxyType(record))
