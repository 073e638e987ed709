"""Delay margins of the linearised closed loops, with the delay treated exactly.

The characteristic function of :class:`workbench.lti.linear_loop.LinearLoop` is

    F(s, τ) = 1 − z·G(s) − k_I·(1 − z)/s,    z = e^{−sτ},   G = K (sI − A)⁻¹ b = N/D,

with τ both the actuator delay and the compensation window (the controller knows τ),
n the number of plant states (4 for the paper's car, Eq. 2; 5 behind an actuator lag; any
n here), ``D = det(sI − A)`` (monic, degree n) and ``N = K adj(sI − A) b`` (degree ≤ n − 1).
Multiplied by ``s·D`` it is the quasi-polynomial ``P₀(s) + Q₀(s)·e^{−sτ}``,
``P₀ = (s − k_I)·D``, ``Q₀ = k_I·D − s·N``, with τ-independent coefficients (the
multiplication adds the spurious root s = 0). ``deg P₀ = n + 1 > deg Q₀``: the equation is
*retarded*, so for every τ > 0 only finitely many roots lie in any right half plane, they
move continuously with τ, and none comes from infinity into Re s ≥ 0. As τ → 0⁺ the
window integral vanishes and the finite roots tend to the eigenvalues of ``A + bK`` (the
others go to Re s → −∞). So if ``A + bK`` is Hurwitz the loop stays stable until a root
reaches the imaginary axis, and the **delay margin** is the smallest τ > 0 with a root
there. A passive law (K = 0, k_I = 0: F ≡ 1) has no margin (reason ``"passive"``).

**Roots s = jω, ω > 0.** On the axis F is linear in z: a root exists for some τ exactly
where ``|z| = 1`` for ``z(ω) = −(1 − k_I/(jω))/(k_I/(jω) − G(jω))``, i.e. where

    h(ω) = |1 − k_I/(jω)|² − |k_I/(jω) − G(jω)|² = 1 − |G|² − 2·k_I·Im G(jω)/ω

vanishes (``h = (|.| − |.|)·(|.| + |.|)``: the sign and the roots of the ``|.| − |.|`` form,
with the ``k_I²/ω²`` terms cancelled analytically instead of numerically at small ω). Then
``τ = ((−arg z) mod 2π + 2πm)/ω``; the smallest positive branch (m = 0) is reported, the
others are larger by multiples of ``2π/ω``. Multiplied by ``|D(jω)|² > 0``, h is the real
polynomial in ``x = ω²`` (:func:`crossing_polynomial`)

    Q(x) = |D|² − |N|² + 2·k_I·Im(D·N̄)/ω
         = E_D² + x·O_D² − E_N² − x·O_N² + 2·k_I·(O_D·E_N − E_D·O_N),

``p(jω) = E_p(x) + jω·O_p(x)``: ``(|P₀|² − |Q₀|²)/ω²``, the Cooke–van den Driessche
polynomial of the quasi-polynomial with its factor x (the spurious root) removed, degree n,
leading coefficient 1 (``|D(jω)|² = ω^{2n} + …`` and ``deg N < n``). Its positive roots are
*all* the crossing frequencies (squared), and the sign of ``dQ/dx`` there is the direction
of the crossing (> 0: the roots move into the right half plane as τ grows; a root of even
multiplicity is a tangency).

**Why no crossing is missed.** A scan of h on a grid misses two roots inside one cell and
every tangency; ``numpy.roots`` (companion eigenvalues, absolute error ≈ ε × the largest
root) loses the small roots when they span many decades; and Q's coefficients computed in
floating point can be wrong even in sign: the Markov sums ``Σ d_j K A^{i−j} b`` cancel
catastrophically when A's eigenvalues span decades (a test loop with crossings at 1e-4 and
1e7 rad/s gets Q(0) ≈ −3.8e17 instead of +3.6e7, and its low crossing is lost). Here
instead (a few tens of ms per loop):

1. Q is built in **exact rational arithmetic** (:class:`fractions.Fraction`) from the binary
   floats of A, b, K, k_I (Faddeev–LeVerrier, n steps: ``D`` and ``adj(sI − A) b``, exact):
   it is the polynomial of the given loop, however the gains or the frequencies are
   scaled, for any number of states.
2. Its square-free part ``Q/gcd(Q, Q′)`` (exact) has the same distinct roots, all simple, and
   its **Sturm sequence** counts them exactly in any interval. Cauchy's bounds
   ``|q₀|/(|q₀| + max|q_i|) < x < 1 + max|q_i/q_n|`` contain every non-zero root; geometric
   bisection with exact Sturm counts isolates each positive root in its own interval, and
   bisection on the exact sign narrows it to one floating-point step. Nothing depends on a
   grid density or on the conditioning of the coefficients.
3. Each root is **polished on h** (brentq, state-space G, inside its isolating interval); its
   multiplicity parity (the sign of Q either side) gives the direction or ``"tangent"``. A
   tangency counts as a crossing: at that τ roots sit on the axis (asymptotic stability is
   lost there even if they do not cross).

**Real roots through s = 0.** ``F(0, τ) = 1 − G(0) − k_I·τ``: with ``k_I ≠ 0`` a real root
crosses the origin at ``τ₀ = (1 − G(0))/k_I`` when ``τ₀ > 0`` (exact, from D(0) and N(0));
it is included as a crossing at ω = 0. (A real root reaches the imaginary axis only there.)

No rational approximation of the delay enters; high-order Padé, time simulation and the
argument principle cross-check the margins (``tests/test_frequency.py``,
``tests/test_margins.py``, ``tests/test_lti_plugins.py``). The result, a frozen
:class:`DelayMargin`, holds only finite floats or ``None``: its ``to_dict()`` is standard JSON
(``json.dumps(..., allow_nan=False)``). :func:`margin_summary` answers for a
:class:`~workbench.closed_loop.ClosedLoop` directly, as a plain dict.

**Classical margins at the actuator** (:func:`loop_margins`, MATLAB's ``allmargin``): the
loop broken at the actuator input is ``L(s) = −e^{−sτ}G(s)/(1 − k_I(1 − e^{−sτ})/s)``
(:func:`loop_at_actuator`; ``1 + L = F/(1 − k_I G_I)``), and its gain, phase and delay
margins are those of a fixed loop: the delay margin there, ``PM/ω_gc``, is an *extra*
delay the controller does not know (its window stays τ). Without a window (k_I = 0) the
two notions meet: ``τ + PM_i/ω_i`` is exactly the crossing delay of :func:`delay_margin`
at the same ω_i (a test holds them to 1e-9); with the paper's compensation they differ
(the exact margin moves the window with the delay).

Examples
--------
>>> summary = margin_summary(ClosedLoop.build("adaptive"))
>>> round(summary["delay_margin"], 4), round(summary["crossing_frequency"], 2)
(0.1345, 14.82)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from functools import lru_cache
from itertools import pairwise

import numpy as np

from workbench.closed_loop import ClosedLoop
from workbench.core import brent
from workbench.lti.linear_loop import LinearLoop, linearize

__all__ = [
    "DEFAULT_BAND",
    "DelayMargin",
    "abscissa_over_delays",
    "crossing_polynomial",
    "delay_margin",
    "loop_at_actuator",
    "loop_margins",
    "margin_record",
    "margin_summary",
    "rest_delay",
]

_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class DelayMargin:
    """The result of :func:`delay_margin`: a frozen record, JSON-ready by :meth:`to_dict`.

    Attributes
    ----------
    delay_margin : float or None
        Smallest delay [s] with a closed-loop root on the imaginary axis; ``None`` when there
        is none (see ``reason``).
    crossing_frequency : float or None
        Frequency [rad/s] of that root (0.0 for a real root through s = 0).
    crossings : list of dict
        Every crossing frequency, ascending: ``omega`` [rad/s]; ``tau`` [s], the smallest
        positive delay with a root at ``jω`` (the others are ``tau + 2πm/omega``);
        ``direction``, ``"destabilising"``, ``"stabilising"`` or ``"tangent"`` (how the
        roots cross as τ grows); ``abs_z``, |z| there (1 to rounding). Plain JSON data, to
        be read, not changed (left out of the hash).
    stable_without_delay : bool
        Whether ``A + bK`` (the loop at τ → 0) has all eigenvalues in Re < 0.
    reason : str or None
        ``None`` when a finite margin exists; otherwise ``"passive"`` (no feedback),
        ``"unstable without delay"``, ``"marginally stable …"`` or ``"no crossing"``
        (stable for every delay).
    """

    delay_margin: float | None
    crossing_frequency: float | None
    crossings: list[dict] = field(hash=False)
    stable_without_delay: bool
    reason: str | None

    def to_dict(self) -> dict:
        """The record as a plain dict, a deep copy: the keys are the attributes, in their
        order (standard JSON: only finite floats, ``None``, bools and strings)."""
        return asdict(self)


# --- exact polynomials (lists of Fractions, lowest power first, no trailing zeros) ----------

def _trim(p):
    p = list(p)
    while p and p[-1] == 0:
        p.pop()
    return p


def _add(p, q):
    n = max(len(p), len(q))
    return _trim((p[i] if i < len(p) else 0) + (q[i] if i < len(q) else 0) for i in range(n))


def _scale(p, c):
    return _trim(c * v for v in p)


def _mul(p, q):
    if not p or not q:
        return []
    out = [0 * p[0]] * (len(p) + len(q) - 1)
    for i, u in enumerate(p):
        for j, v in enumerate(q):
            out[i + j] += u * v
    return _trim(out)


def _derivative(p):
    return _trim(i * p[i] for i in range(1, len(p)))


def _even_odd(p):
    """``p(jω) = E(x) + jω·O(x)``, x = ω²."""
    even, odd = [0] * (len(p) // 2 + 1), [0] * (len(p) // 2 + 1)
    for power, value in enumerate(p):
        (odd if power % 2 else even)[power // 2] += (-1) ** (power // 2) * value
    return _trim(even), _trim(odd)


def _dyadic(values) -> tuple[list[int], int]:
    """Integers ``m_i`` and one ``E >= 0`` with ``values_i = m_i / 2**E`` exactly (every
    float is a dyadic rational)."""
    ratios = [float(v).as_integer_ratio() for v in values]
    exponent = max((den.bit_length() - 1 for _, den in ratios), default=0)
    return [num << (exponent - den.bit_length() + 1) for num, den in ratios], exponent


@lru_cache(maxsize=8)  # a LinearLoop is frozen and hashed by identity
def _integer_plant(loop: LinearLoop):
    """``(D̂, N̂, S)``: integer polynomials (lowest power first) with ``D̂ = S·det(sI − A)``
    and ``N̂ = S·K adj(sI − A) b`` for one power of two ``S`` (Faddeev–LeVerrier in
    integers: with ``A = Ã/2^E``, Ã integer, it divides exactly — its ``c_i`` are the
    integer coefficients of ``det(tI − Ã)`` — and ``D``'s coefficient of ``s^{n−i}`` is
    ``c_i/2^{iE}``, ``N``'s of ``s^{n−1−i}`` is ``K M_i b/2^{iE}``)."""
    n = loop.n
    flat, e = _dyadic(np.asarray(loop.a, dtype=float).ravel())
    a = [flat[i * n:(i + 1) * n] for i in range(n)]
    b, e_b = _dyadic(np.asarray(loop.b, dtype=float))
    k, e_k = _dyadic(np.asarray(loop.k, dtype=float))
    m = [[int(i == j) for j in range(n)] for i in range(n)]  # M_0 = I
    c, kmb = [1], []
    for step in range(1, n + 1):
        mb = [sum(m[i][j] * b[j] for j in range(n)) for i in range(n)]
        kmb.append(sum(k[i] * mb[i] for i in range(n)))
        am = [[sum(a[i][r] * m[r][j] for r in range(n)) for j in range(n)] for i in range(n)]
        coefficient, remainder = divmod(-sum(am[i][i] for i in range(n)), step)
        if remainder:  # impossible for an integer matrix: a bug, not an input
            raise ArithmeticError("Faddeev-LeVerrier division is not exact")
        c.append(coefficient)
        m = [[am[i][j] + (coefficient if i == j else 0) for j in range(n)]
             for i in range(n)]
    # S = 2^{nE + e_b + e_k}: D̂'s coefficient of s^{n−i} is c_i·2^{(n−i)E + e_b + e_k},
    # N̂'s of s^{n−1−i} is K̃ M_i b̃·2^{(n−i)E}.
    d = [c[i] << ((n - i) * e + e_b + e_k) for i in range(n + 1)][::-1]
    num = [kmb[i] << ((n - i) * e) for i in range(n)][::-1]
    return _trim(d), _trim(num), n * e + e_b + e_k


def _plant_polynomials(loop: LinearLoop):
    """Exact ``D = det(sI − A)`` and ``N = K adj(sI − A) b`` (lists of Fractions, lowest
    power first), from :func:`_integer_plant`."""
    d, num, scale = _integer_plant(loop)
    return [Fraction(v, 1 << scale) for v in d], [Fraction(v, 1 << scale) for v in num]


def _integer_crossing_polynomial(loop: LinearLoop) -> list[int]:
    """A positive multiple of ``Q(x)`` with integer coefficients (lowest power first): the
    crossing polynomial of the module docstring from :func:`_integer_plant`, with
    ``k_I = m/2^{e_I}`` multiplied through by ``2^{e_I}``."""
    d, num, _ = _integer_plant(loop)
    ed, od = _even_odd(d)
    en, on = _even_odd(num)
    x = [0, 1]
    q = _add(_mul(ed, ed), _mul(x, _mul(od, od)))
    q = _add(q, _scale(_add(_mul(en, en), _mul(x, _mul(on, on))), -1))
    cross = _add(_mul(od, en), _scale(_mul(ed, on), -1))
    (m_i,), e_i = _dyadic([loop.k_i])
    return _add(_scale(q, 1 << e_i), _scale(cross, 2 * m_i))


def _exact_crossing_polynomial(loop: LinearLoop):
    """``Q(x)`` exactly (Fractions, lowest power first; the module docstring)."""
    d, n = _plant_polynomials(loop)
    ed, od = _even_odd(d)
    en, on = _even_odd(n)
    x = [Fraction(0), Fraction(1)]
    q = _add(_mul(ed, ed), _mul(x, _mul(od, od)))
    q = _add(q, _scale(_add(_mul(en, en), _mul(x, _mul(on, on))), -1))
    cross = _add(_mul(od, en), _scale(_mul(ed, on), -1))
    return _add(q, _scale(cross, 2 * Fraction(float(loop.k_i))))


def crossing_polynomial(loop: LinearLoop) -> np.ndarray:
    """Coefficients (lowest power first, each correctly rounded) of ``Q(x) = |D(jω)|²·h(ω)``.

    x = ω²; computed exactly (see the module docstring); its positive roots are the crossing
    frequencies squared.
    """
    return np.array([float(c) for c in _exact_crossing_polynomial(loop)])


# --- exact signs at floating-point points -------------------------------------------------

class _Exact:
    """A polynomial with rational coefficients, kept as integers over one positive
    denominator, whose sign is evaluated exactly at any float by integer Horner (a float
    is ``m/2^k``: ``2^{k·deg}·p(m/2^k)`` is an integer of the same sign)."""

    __slots__ = ("coefficients", "degree")

    def __init__(self, p) -> None:
        denominator = 1
        for c in p:
            denominator = denominator * c.denominator // math.gcd(denominator, c.denominator)
        self.coefficients = [int(c * denominator) for c in p]  # lowest power first
        # (integers: denominator 1, the coefficients themselves)
        self.degree = len(p) - 1

    def sign(self, x: float) -> int:
        if not self.coefficients:
            return 0
        m, den = x.as_integer_ratio()
        k = den.bit_length() - 1
        value = self.coefficients[-1]
        for i in range(self.degree - 1, -1, -1):
            value = value * m + (self.coefficients[i] << (k * (self.degree - i)))
        return (value > 0) - (value < 0)


# --- exact isolation of the positive roots ------------------------------------------------

def _content(p) -> int:
    """The gcd of the integer coefficients of ``p`` (positive; 1 for the zero polynomial)."""
    g = 0
    for c in p:
        g = math.gcd(g, c)
    return g or 1


def _pseudo_remainder(a: list[int], b: list[int]) -> tuple[list[int], int]:
    """``(r, sign)``: ``|lc(b)|^k·rem(a, b) = sign·r`` for some k ≥ 0, r integer and
    primitive (``rem`` the remainder over the rationals): the sign of the true remainder
    is kept, the integers stay small."""
    r, lead, flips = list(a), b[-1], 1
    while len(r) >= len(b) and r:
        factor, shift = r[-1], len(r) - len(b)
        r = [lead * v for v in r]  # lc(b)·r: multiplies the remainder by lc(b)
        if lead < 0:
            flips = -flips
        for i, v in enumerate(b):
            r[shift + i] -= factor * v
        r = _trim(r)
    content = _content(r)
    return [v // content for v in r], flips


def _exact_quotient(a: list[int], b: list[int]) -> list[int]:
    """``a / b`` for integer polynomials where b divides a and is primitive (Gauss's lemma:
    the quotient is then an integer polynomial, and every division below is exact)."""
    r, quotient = list(a), [0] * (len(a) - len(b) + 1)
    while r and len(r) >= len(b):
        shift = len(r) - len(b)
        factor, remainder = divmod(r[-1], b[-1])
        if remainder:
            raise ArithmeticError("inexact polynomial division")
        quotient[shift] = factor
        for i, v in enumerate(b):
            r[shift + i] -= factor * v
        r = _trim(r)
    if r:
        raise ArithmeticError("inexact polynomial division")
    return _trim(quotient)


def _square_free(q: list[int]) -> list[int]:
    """``q / gcd(q, q′)``: the same distinct roots, each simple (integers, primitive)."""
    a, b = q, _derivative(q)
    while b:
        a, b = b, _pseudo_remainder(a, b)[0]
    g = [v // _content(a) for v in a]
    return _exact_quotient([v // _content(q) for v in q], g)


def _sturm_chain(p: list[int]):
    """The Sturm sequence of ``p``: p, p′, then −rem of the two before, each scaled by a
    positive number (signs kept), as :class:`_Exact` polynomials."""
    chain = [p, _derivative(p)]
    while chain[-1]:
        remainder, sign = _pseudo_remainder(chain[-2], chain[-1])
        if not remainder:
            break
        chain.append([-sign * v for v in remainder])
    return [_Exact(c) for c in chain if c]


def _variations(chain, x: float) -> int:
    signs = [s for s in (c.sign(x) for c in chain) if s]
    return sum(1 for u, v in pairwise(signs) if u != v)


def _geometric_mid(lo: float, hi: float) -> float | None:
    """A float between lo and hi, half-way in log (None when none is left strictly inside)."""
    for mid in (math.sqrt(lo) * math.sqrt(hi), lo / 2 + hi / 2):
        if lo < mid < hi:
            return mid
    return None


def _outward(bound: Fraction, up: bool) -> float:
    """``bound`` as a float rounded away from the roots it bounds (down for a lower bound,
    up for an upper one)."""
    value = float(bound)
    if up and Fraction(value) < bound:
        value = math.nextafter(value, math.inf)
    if not up and Fraction(value) > bound:
        value = math.nextafter(value, 0.0)
    return value


def _isolate(q):
    """``(intervals, square-free part)``: disjoint float ``(lo, hi)``, each holding exactly
    one distinct positive root of ``q`` (bounds clipped to the float range: x = ω² beyond
    1e±300 is no frequency)."""
    q = q[next(i for i, c in enumerate(q) if c):]  # roots at x = 0 are not crossings
    if len(q) <= 1:
        return [], _Exact(q)
    square_free = _square_free(q)
    chain = _sturm_chain(square_free)
    exact = chain[0]
    coeffs = [abs(c) for c in square_free]
    if len(coeffs) <= 1:  # q a power of x times a constant: no positive root
        return [], exact
    lo = _outward(Fraction(coeffs[0], coeffs[0] + max(coeffs[1:])) / 2, up=False)
    hi = _outward((1 + max(Fraction(c, coeffs[-1]) for c in coeffs[:-1])) * 2, up=True)
    lo, hi = max(lo, 1e-300), min(hi, 1e300)
    stack, found = [(lo, hi, _variations(chain, lo), _variations(chain, hi))], []
    while stack:
        a, b, va, vb = stack.pop()
        if va - vb == 1:
            found.append((a, b))
        elif va - vb > 1:
            m = _geometric_mid(a, b)
            while m is not None and exact.sign(m) == 0:  # keep ends off the roots
                m = _geometric_mid(m, b)
            if m is None:  # roots closer than the float spacing: one crossing
                found.append((a, b))
                continue
            vm = _variations(chain, m)
            stack += [(a, m, va, vm), (m, b, vm, vb)]
    return sorted(found), exact


def _narrow(square_free: _Exact, lo: float, hi: float, until=None
            ) -> tuple[float, float, float | None]:
    """Bisect on the exact sign of the square-free part, down to one float step or until
    ``until(lo, hi)`` is true.

    Returns ``(lo, hi, root)``: a bracket still holding only this root, and the root when
    a bisection point hits it exactly (else ``None``).
    """
    sign_lo = square_free.sign(lo)
    while (until is None or not until(lo, hi)) and (m := _geometric_mid(lo, hi)) is not None:
        value = square_free.sign(m)
        if value == 0:
            return lo, hi, m
        if value == sign_lo:
            lo = m
        else:
            hi = m
    return lo, hi, None


# --- the crossing function on the state space ----------------------------------------------

def _h(omega: float, loop: LinearLoop) -> float:
    """``h(ω) = 1 − |G|² − 2 k_I Im G/ω`` from the state space."""
    g = complex(loop.open_loop(1j * omega)[0])
    return 1 - abs(g) ** 2 - 2 * loop.k_i * g.imag / omega


def _polish(loop: LinearLoop, omega: float, lo: float, hi: float) -> float:
    """The root of h nearest ``omega`` in (lo, hi), by Brent's method once h changes sign."""
    for delta in (1e-14, 1e-12, 1e-10, 1e-8, 1e-6):
        a, b = max(omega * (1 - delta), lo), min(omega * (1 + delta), hi)
        if a < b and _h(a, loop) * _h(b, loop) < 0:
            return brent.root(lambda w: _h(w, loop), a, b, xtol=1e-300, rtol=4 * _EPS)
    return omega


def _root_of_h(loop: LinearLoop, square_free: _Exact, lo: float, hi: float,
               below: int, above: int) -> float:
    """The crossing frequency whose x = ω² lies alone in ``(lo, hi)``, where the exact
    crossing polynomial has the signs ``below`` and ``above``.

    A root where Q changes sign: the exact bisection narrows the bracket to a relative
    width of 1e-6, until h, in floating point, changes sign across it as Q does; Brent's
    method on h then finds the root to rounding. A root of even multiplicity (no sign
    change), or one whose floating-point signs keep disagreeing with the exact ones, is
    bisected exactly down to one float step, then polished on h."""
    def agrees(a: float, b: float) -> bool:
        if b - a > 1e-6 * b:
            return False
        ha, hb = _h(math.sqrt(a), loop), _h(math.sqrt(b), loop)
        return (ha > 0) == (below > 0) and (hb > 0) == (above > 0) and ha * hb < 0

    if below * above < 0:
        a, b, root = _narrow(square_free, lo, hi, until=agrees)
        if root is None and agrees(a, b):
            return brent.root(lambda w: _h(w, loop), math.sqrt(a), math.sqrt(b),
                              xtol=1e-300, rtol=4 * _EPS)
    else:
        a, b, root = lo, hi, None
    if root is None:
        a, b, root = _narrow(square_free, a, b)
        root = root if root is not None else a / 2 + b / 2
    return _polish(loop, math.sqrt(root), math.sqrt(lo), math.sqrt(hi))


def _crossing(loop: LinearLoop, omega: float, direction: str) -> dict:
    g = loop.open_loop(1j * omega)[0]
    window_gain = loop.k_i / (1j * omega)
    z = complex(-(1 - window_gain) / (window_gain - g))
    tau = float((-np.angle(z)) % (2 * np.pi) / omega)
    return {"omega": float(omega), "tau": tau, "direction": direction, "abs_z": abs(z)}


def _axis_crossings(loop: LinearLoop) -> list[dict]:
    """Every crossing s = jω, ω > 0 (module docstring, points 1-3)."""
    q = _integer_crossing_polynomial(loop)
    intervals, square_free = _isolate(q)
    exact_q = _Exact(q)
    crossings = []
    for lo, hi in intervals:
        below, above = exact_q.sign(lo), exact_q.sign(hi)
        direction = ("destabilising" if below < 0 < above else
                     "stabilising" if below > 0 > above else "tangent")
        omega = _root_of_h(loop, square_free, lo, hi, below, above)
        crossings.append(_crossing(loop, omega, direction))
    return crossings


def _origin_crossing(loop: LinearLoop) -> list[dict]:
    """The real root through s = 0 at ``τ₀ = (1 − G(0))/k_I``, if ``k_I ≠ 0`` and τ₀ > 0."""
    k_i = Fraction(float(loop.k_i))
    d, n = _plant_polynomials(loop)
    d0, d1 = [*d, 0, 0][:2]
    n0, n1 = [*n, 0, 0][:2]
    if k_i == 0 or d0 == 0:  # no window, or a plant pole at s = 0 (F infinite there)
        return []
    tau0 = (d0 - n0) / (k_i * d0)
    if tau0 <= 0:
        return []
    # ds/dτ = −F_τ/F_s = k_I/F_s at s = 0, with F_s = τ G(0) − G′(0) + k_I τ²/2.
    g0, g1 = n0 / d0, (n1 * d0 - n0 * d1) / d0 ** 2
    slope = tau0 * g0 - g1 + k_i * tau0 ** 2 / 2
    direction = ("tangent" if slope == 0 else
                 "destabilising" if k_i / slope > 0 else "stabilising")
    return [{"omega": 0.0, "tau": float(tau0), "direction": direction, "abs_z": 1.0}]


def delay_margin(loop: LinearLoop) -> DelayMargin:
    """The smallest delay at which ``loop`` loses stability (see the module docstring).

    Every crossing is found, at any frequency and whatever the gains or the number of
    plant states.

    Returns
    -------
    DelayMargin
        ``delay_margin``, ``crossing_frequency``, ``crossings``, ``stable_without_delay``
        and ``reason``, every number finite or ``None`` (``to_dict()``: standard JSON).
    """
    undelayed = np.linalg.eigvals(loop.a + np.outer(loop.b, loop.k))
    # Real parts within rounding of zero (an undamped car: ±63.2j) are marginal, not
    # unstable: the eigenvalue solver's own error is ~eps·‖A + bK‖ (absolute, so that a
    # slow but clearly stable root of a badly scaled loop stays stable).
    closed = loop.a + np.outer(loop.b, loop.k)
    tolerance = 1e3 * np.finfo(float).eps * float(np.linalg.norm(closed, 2))
    stable = bool(np.max(undelayed.real) < -tolerance)
    marginal = not stable and bool(np.max(undelayed.real) <= tolerance)

    def result(margin=None, omega=None, crossings=(), reason=None):
        return DelayMargin(delay_margin=margin, crossing_frequency=omega,
                           crossings=list(crossings), stable_without_delay=stable,
                           reason=reason)

    if loop.is_passive:  # K = 0, k_I = 0: nothing that a delay could destabilise
        return result(reason="passive")
    if marginal:
        return result(reason="marginally stable without delay (roots on the imaginary "
                      "axis: no margin to lose)")
    if not stable:
        return result(reason="unstable without delay")
    crossings = sorted([*_origin_crossing(loop), *_axis_crossings(loop)],
                       key=lambda c: c["omega"])
    crossings = [c for c in crossings if math.isfinite(c["tau"]) and c["tau"] > 0]
    if not crossings:
        return result(reason="no crossing")
    first = min(crossings, key=lambda c: c["tau"])
    return result(first["tau"], first["omega"], crossings)


def abscissa_over_delays(loop: LinearLoop, taus, pade_order: int | None = None
                         ) -> np.ndarray:
    """Largest real part of the closed-loop roots at each τ, for plotting them against τ.

    By default the spectral roots of :func:`workbench.lti.spectral_roots.spectral_abscissa`
    (Chebyshev collocation, Newton-polished, counted by the argument principle; the
    window integral's spurious root excluded); with ``pade_order`` the poles of the Padé
    approximation of that order instead. The margin itself comes from
    :func:`delay_margin`.
    """
    if pade_order is None:
        from workbench.lti.spectral_roots import spectral_abscissa
        return np.array([spectral_abscissa(loop, float(t)) for t in taus])
    from dataclasses import replace
    return np.array([np.max(replace(loop, tau=float(t)).poles(pade_order).real)
                     for t in taus])


# --- classical margins of the loop broken at the actuator (MATLAB's allmargin) ----------

#: Frequencies [rad/s] searched for the crossings of :func:`loop_margins`: two decades
#: below the car's body mode (~7 rad/s) to well above its wheel hop (~60 rad/s) and the
#: paper's 1-1000 rad/s.
DEFAULT_BAND = (1e-2, 1e4)
#: Grid of the scan: consecutive frequencies differ by at most this ratio …
_GRID_RATIO = 1.002
#: … and the delay's phase ω·τ by at most this [rad] (the phase of e^{−jωτ} wraps every
#: 2π/τ: the scan must follow it).
_GRID_DELAY_PHASE = 0.02


def loop_at_actuator(loop: LinearLoop, s, extra_delay: float = 0.0) -> np.ndarray:
    """The loop transfer function broken at the actuator input, negative-feedback sign:

        L(s) = −e^{−sτ}·G(s) / (1 − k_I·(1 − e^{−sτ})/s),    G = K (sI − A)⁻¹ b,

    the delay and the compensation window as the law has them (τ = ``loop.tau``), so that
    ``1 + L = F/(1 − k_I G_I)`` with F the characteristic function: the closed-loop roots
    are the zeros of ``1 + L`` (those of ``1 − k_I G_I`` are the controller's own poles,
    cancelled). ``extra_delay`` [s] multiplies L by ``e^{−s·extra_delay}``: a delay at
    the actuator the controller does not know (its window stays τ).
    """
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    z = np.exp(-s * loop.tau)
    with np.errstate(invalid="ignore", divide="ignore"):
        window = np.where(s == 0, loop.tau, (1 - z) / np.where(s == 0, 1, s))
    return -z * np.exp(-s * extra_delay) * loop.open_loop(s) / (1 - loop.k_i * window)


def _scan_grid(band: tuple[float, float], tau: float) -> np.ndarray:
    lo, hi = band
    n_log = math.ceil(math.log(hi / lo) / math.log(_GRID_RATIO)) + 1
    grid = np.geomspace(lo, hi, n_log)
    step = _GRID_DELAY_PHASE / tau
    if step < hi - lo:  # where the log steps exceed the delay's step, add a linear grid
        linear = np.arange(lo, hi, step)
        grid = np.union1d(grid, linear[linear > step / (_GRID_RATIO - 1)])
    return grid


def _roots_of(function, grid: np.ndarray, values: np.ndarray) -> list[float]:
    """Roots of a real ``function`` of ω where ``values`` (at ``grid``) change sign."""
    out = []
    for i in np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0):
        out.append(brent.root(function, grid[i], grid[i + 1], xtol=1e-300,
                              rtol=4 * _EPS))
    out += [float(w) for w in grid[values == 0]]
    return sorted(out)


def loop_margins(loop: LinearLoop, band: tuple[float, float] = DEFAULT_BAND,
                 stable: bool | None = None) -> dict:
    """Every gain, phase and delay margin of :func:`loop_at_actuator`, as MATLAB's
    ``allmargin`` (and ``control.stability_margins(…, returnall=True)``) report them.

    * **gain margins** at every phase crossover ω_pc (``L(jω)`` real and negative, ω = 0
      included when ``L(0) < 0``): ``GM = 1/|L(jω_pc)|`` (in dB too) — the factor on the
      loop gain that puts a closed-loop root on the axis there;
    * **phase margins** at every gain crossover ω_gc (``|L(jω)| = 1``):
      ``PM = (∠L mod 360°) − 180°`` (python-control's convention, in [−180°, 180°));
    * **delay margins** there: ``DM = (PM mod 360°)·π/180/ω_gc`` [s], the smallest extra
      delay at the actuator that puts ``L(jω_gc)·e^{−jω_gc·DM}`` on −1 (MATLAB's
      DelayMargin) — a delay the controller does not know; its window stays τ;
    * the **stability (modulus) margin** ``min |1 + L(jω)|`` and its frequency.

    The summary values are MATLAB ``margin``'s: the gain margin closest to 0 dB, the phase
    margin closest to 0°, and the smallest delay margin.

    The delay makes the phase wrap without end, so crossings are searched in ``band``
    [rad/s] only (default :data:`DEFAULT_BAND`): a scan of L on a grid fine in log
    (ratio 1.002) and in the delay's phase (0.02 rad), each sign change of ``|L| − 1`` or
    ``Im L`` refined by brentq. Unlike :func:`delay_margin` this is a scan: two crossings
    inside one grid cell are not resolved (``tests/test_all_margins.py`` checks it against
    python-control's polynomial method on the Padé loop).

    Parameters
    ----------
    loop : LinearLoop
    band : (float, float)
        Frequencies [rad/s], ``0 < low < high``.
    stable : bool, optional
        Whether the closed loop at ``loop.tau`` is stable (default: from
        :func:`delay_margin`: stable without delay and ``τ`` below the exact margin).

    Returns
    -------
    dict
        ``gain_margins`` (list of ``{"omega", "gain", "gain_db"}``), ``phase_margins``
        (list of ``{"omega", "phase_deg", "delay_margin"}``), ``gain_margin``,
        ``gain_margin_frequency``, ``phase_margin``, ``phase_margin_frequency``,
        ``actuator_delay_margin``, ``actuator_delay_margin_frequency``,
        ``stability_margin``, ``stability_margin_frequency``, ``stable``, ``band``,
        ``reason`` (``"passive"`` for L ≡ 0, else None). Finite floats or None.
    """
    lo, hi = (float(v) for v in band)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"band must satisfy 0 < low < high rad/s (got {band!r})")
    if stable is None:
        exact = delay_margin(loop)
        bound = exact.delay_margin
        stable = bool(exact.stable_without_delay and (bound is None or loop.tau < bound))
    empty = {"gain_margins": [], "phase_margins": [], "gain_margin": None,
             "gain_margin_frequency": None, "phase_margin": None,
             "phase_margin_frequency": None, "actuator_delay_margin": None,
             "actuator_delay_margin_frequency": None, "stability_margin": None,
             "stability_margin_frequency": None, "stable": bool(stable),
             "band": [lo, hi], "reason": None}
    if loop.is_passive:
        return {**empty, "stability_margin": 1.0, "reason": "passive"}
    grid = _scan_grid((lo, hi), loop.tau)
    values = loop_at_actuator(loop, 1j * grid)

    def log_gain(w):
        return math.log(abs(complex(loop_at_actuator(loop, 1j * w)[0])))

    def sine(w):  # sin ∠L: zero at the phase crossovers (and at 0°)
        v = complex(loop_at_actuator(loop, 1j * w)[0])
        return v.imag / abs(v)

    with np.errstate(divide="ignore", invalid="ignore"):
        gains = np.log(np.abs(values))
        sines = values.imag / np.abs(values)
    phase_crossings = [w for w in _roots_of(sine, grid, sines)
                       if complex(loop_at_actuator(loop, 1j * w)[0]).real < 0]
    at_zero = complex(loop_at_actuator(loop, 0.0)[0])
    if math.isfinite(at_zero.real) and at_zero.real < 0:
        phase_crossings.insert(0, 0.0)
    gain_margins = []
    for w in phase_crossings:
        magnitude = abs(complex(loop_at_actuator(loop, 1j * w)[0]))
        if magnitude > 0:
            gain_margins.append({"omega": w, "gain": 1 / magnitude,
                                 "gain_db": -20 * math.log10(magnitude)})
    phase_margins = []
    for w in _roots_of(log_gain, grid, gains):
        angle = math.degrees(np.angle(complex(loop_at_actuator(loop, 1j * w)[0])))
        pm = angle % 360.0 - 180.0
        phase_margins.append({"omega": w, "phase_deg": pm,
                              "delay_margin": math.radians(pm % 360.0) / w})
    distance = np.abs(1 + values)
    k = int(np.argmin(distance))
    nearest_x, nearest_fun = brent.minimum(
        lambda w: abs(1 + complex(loop_at_actuator(loop, 1j * w)[0])),
        grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)], xtol=1e-12 * grid[k])
    out = {**empty, "gain_margins": gain_margins, "phase_margins": phase_margins,
           "stability_margin": float(min(nearest_fun, distance[k])),
           "stability_margin_frequency": float(nearest_x if nearest_fun <= distance[k]
                                               else grid[k])}
    if gain_margins:
        best = min(gain_margins, key=lambda g: abs(g["gain_db"]))
        out.update(gain_margin=best["gain"], gain_margin_frequency=best["omega"])
    if phase_margins:
        best = min(phase_margins, key=lambda p: abs(p["phase_deg"]))
        out.update(phase_margin=best["phase_deg"], phase_margin_frequency=best["omega"])
        first = min(phase_margins, key=lambda p: p["delay_margin"])
        out.update(actuator_delay_margin=first["delay_margin"],
                   actuator_delay_margin_frequency=first["omega"])
    return out


def margin_summary(loop: ClosedLoop, all_margins: bool = False,
                   band: tuple[float, float] = DEFAULT_BAND) -> dict:
    """The delay margin of ``loop`` linearised at rest, for the command line and the JSON.

    The margin is the τ at which a root reaches the imaginary axis, so it does not depend
    on the loop's own delay: a loop simulated with τ = 0 has one too.

    Parameters
    ----------
    loop : ClosedLoop
    all_margins : bool
        Also the classical margins of the loop broken at the actuator
        (:func:`loop_margins` at the loop's τ, crossings searched in ``band`` [rad/s]),
        under the key ``loop_margins`` (a scan: ~0.1 s, so only when asked for).

    Returns
    -------
    dict
        ``delay_margin`` [s] and ``crossing_frequency`` [rad/s] (finite floats, or
        ``None`` with the ``reason``), ``stable_without_delay`` (bool) and ``reason``
        (``None``, ``"passive"``, ``"no crossing"``, ``"unstable without delay"`` or
        ``"marginally stable …"``; see :class:`DelayMargin`); with ``all_margins``
        also ``loop_margins``. Standard JSON.

    Raises
    ------
    ValueError
        For a law :func:`~workbench.lti.linear_loop.linearize` does not support (one line
        naming the controller and why).
    """
    record = margin_record(loop, all_margins, band)
    keys = ("delay_margin", "crossing_frequency", "stable_without_delay", "reason",
            *(("loop_margins",) if all_margins else ()))
    return {key: record[key] for key in keys}


def rest_delay(loop: ClosedLoop) -> float:
    """The delay [s] a loop is analysed at when none is given: its own τ, or its control
    period when it has none (the linearisation needs τ > 0; the margin does not depend on
    it)."""
    settings = loop.settings
    return settings.tau if settings.tau > 0 else settings.control_period


def margin_record(loop: ClosedLoop, all_margins: bool = False,
                  band: tuple[float, float] = DEFAULT_BAND) -> dict:
    """:func:`delay_margin` of ``loop`` linearised at rest at its τ (its control period
    when it has none) as a plain dict, :meth:`DelayMargin.to_dict`; with ``all_margins``
    also ``loop_margins`` (:func:`margin_summary` shows a part of it, and
    :func:`workbench.lti.loop_analysis.margins` types it)."""
    tau = rest_delay(loop)
    linear = linearize(loop, tau)
    margin = delay_margin(linear)
    record = margin.to_dict()
    if all_margins:
        bound = margin.delay_margin
        stable = bool(margin.stable_without_delay and (bound is None or tau < bound))
        record["loop_margins"] = loop_margins(linear, band, stable=stable)
    return record
