"""Characteristic roots of linear delay equations: spectral discretisation, Newton, checks.

The equations are retarded, with one discrete delay,

    ẋ(t) = A x(t) + A_d x(t − τ),        Δ(s) = sI − A − A_d e^{−sτ},

whose characteristic roots are the zeros of the entire function ``det Δ(s)``. A
linearised closed loop (:class:`~workbench.lti.linear_loop.LinearLoop`,
``ẋ = A x + b u(t − τ)``, ``u = K x + k_I ∫_{t−τ}^{t} u ds``) becomes one by
:func:`delay_equation`:

* without the window (k_I = 0): ``A_d = b K``, n states;
* with it, the state is augmented by ``w = ∫_{t−τ}^{t} u ds`` (``ẇ = u(t) − u(t − τ)``,
  ``u = K x + k_I w``): n + 1 states,

      A = [[A, 0], [K, k_I]],   A_d = [[b K, b k_I], [−K, −k_I]].

  **The root s = 0 of the augmented equation is spurious.** The w row of ``A + A_d``
  vanishes, so ``det Δ(0) = 0`` for every τ: differentiating the window integral has lost
  its constant, and ``c = w(t) − ∫_{t−τ}^{t} (K x + k_I w) ds`` is conserved (ċ = 0) by
  every solution, a mode the loop does not have (its solutions have c = 0). Indeed
  ``det Δ(s) = s·det(sI − A)·F(s)`` with the loop's exact characteristic function
  ``F(s) = 1 − e^{−sτ}G(s) − k_I(1 − e^{−sτ})/s`` (:meth:`LinearLoop.characteristic`),
  which is analytic at 0 with ``F(0) = 1 − G(0) − k_I τ``. The root at 0 is reported as
  spurious, with that reason, unless ``F(0) = 0`` too (the delay of a real root through
  the origin, where it is also a root of the loop).

:func:`characteristic_roots` finds the rightmost roots in three steps:

1. **Spectral discretisation** of the infinitesimal generator of the solution semigroup
   on ``C([−τ, 0], ℝⁿ)`` (Breda, Maset and Vermiglio, SIAM J. Sci. Comput. 27, 2005):
   a function is represented by its values at the M + 1 Chebyshev extremal points
   ``θ_j = τ(cos(jπ/M) − 1)/2`` (θ₀ = 0, θ_M = −τ); the generator is the derivative
   (the Chebyshev differentiation matrix) at θ₁ … θ_M and the equation's right-hand side
   ``A φ(0) + A_d φ(−τ)`` at θ₀. The eigenvalues of that n(M + 1) matrix converge
   spectrally to the rightmost roots. The matrices are first balanced by a diagonal
   similarity of powers of two (exact in floating point; roots unchanged).
2. **Newton's method on the exact characteristic function** ``det Δ(s)``: the step is
   ``−1/tr(Δ(s)⁻¹Δ′(s))``, ``Δ′(s) = I + τ A_d e^{−sτ}``; a root is kept when the steps
   have converged and the backward error ``σ_min(Δ(s))/(|s| + ‖A‖ + ‖A_d‖|e^{−sτ}|)`` is
   at rounding level. With the invariant the steps are those of ``det Δ(s)/s``
   (``−1/(tr(Δ⁻¹Δ′) − 1/s)``): the spurious root is deflated, so no start converges to
   it and no tolerance has to tell it from a genuine root near 0. For a loop the relative
   residual of ``det(sI − A₀)·F(s)``, its scalar characteristic function times the
   plant's determinant (the function the exact margin uses, without F's poles at plant
   poles feedback leaves in place), is reported beside it.
3. **The argument principle** counts the roots in the half plane ``Re s > σ`` (σ in the
   gap below the reported roots): every root there satisfies
   ``|s| ≤ ‖A‖ + ‖A_d‖ e^{−στ}``, so the rectangle ``[σ, ρ] × [−ρ, ρ]`` beyond that radius
   holds them all. The winding number of ``det Δ`` around it is their number; the
   contour is sampled with steps ``0.3/(τ + 1/|s|)`` (e^{−sτ} turns by τ per unit of
   Im s) and refined until every step turns the phase by at most π/3 *and*
   ``|tr(Δ⁻¹Δ′)|·|ds| ≤ π/3`` at both of its ends — the wrapped phase alone cannot see
   a turn by 2π — and a count is accepted only if a second pass with half the steps
   gives the same. If it differs from the number found, the degree M is doubled (up to
   :data:`MAX_DEGREE`); if it still differs the result is ``verified: False``, with no
   stability verdict (``stable: None``) — long delays, whose many roots near the axis
   need degrees beyond :data:`MAX_DEGREE`, or delays far below the equation's time
   scale, whose roots drown in the discretisation's rounding (entries ~M²/τ). Delays
   below :data:`MIN_TAU` are refused: the discretisation itself would overflow.

:func:`delay_margin_from_roots` finds the smallest τ at which the spectral abscissa (the
largest real part of the roots, the spurious one excluded) reaches zero — the same number as
the crossing method of :mod:`workbench.lti.margins`, from the other side.
:func:`axis_crossings` gives the exact crossings of a general ``(A, A_d)`` (any rank of
``A_d``), for which the rank-one crossing polynomial of the loops does not apply: the
Kronecker-sum method of Chen, Gu and Nett (Automatica 31, 1995), each crossing polished by
Newton's method in (ω, τ).

Examples
--------
>>> a, ad = np.array([[-2.0, 0.0], [0.0, -0.9]]), np.array([[-1.0, 0.0], [-1.0, -1.0]])
>>> round(axis_crossings(a, ad)["delay_margin"], 5)
6.17258
>>> roots = characteristic_roots(DelayEquation(a, ad), 1.0, count=2)
>>> roots.argument_principle["agrees"], roots.spectral_abscissa < 0
(True, True)
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import linalg, optimize

from workbench.lti.linear_loop import LinearLoop

__all__ = ["DEFAULT_DEGREE", "MAX_DEGREE", "MAX_TAU", "MIN_TAU", "CharacteristicRoots",
           "DelayEquation", "axis_crossings", "characteristic_roots", "collocation_matrix",
           "delay_equation", "delay_margin_from_roots", "spectral_abscissa"]

#: First Chebyshev degree M tried (M + 1 collocation points).
DEFAULT_DEGREE = 24
#: Largest degree tried when the argument principle disagrees with the roots found.
MAX_DEGREE = 192
#: Most evaluations of det Δ on one pass of the argument-principle contour.
_MAX_EVALUATIONS = 1_000_000
#: Points evaluated at once (memory: 16·n² bytes each, for Δ and Δ′).
_CHUNK = 20_000
_EPS = np.finfo(float).eps
#: Roots are reported down to ln(_REACH)/τ left of the rightmost one.
_REACH = 64.0
#: Longest delay accepted [s]: the contour's samples grow as τ (about 10⁶ at 100 s), and
#: beyond a few tens of seconds MAX_DEGREE no longer resolves the loops' roots (the count
#: then disagrees and the result is marked unverified).
MAX_TAU = 100.0
#: Shortest delay accepted [s]: the generator's discretisation has entries (2/τ)·D,
#: |D| ≤ M² (7e4 at MAX_DEGREE), which must stay far from overflow (at 1e-307 s they do
#: not: the old "Array must not contain infs or NaNs"). Every delay from here up is
#: either counted and verified or answered with ``verified: False`` and its reason (a
#: delay far below the equation's time scale buries its roots in the discretisation's
#: rounding: the count then disagrees, or no root is found).
MIN_TAU = 1e-290


@dataclass(frozen=True, eq=False)
class DelayEquation:
    """``ẋ = A x(t) + A_d x(t − τ)``, with what is known about its spurious root.

    Attributes
    ----------
    a, ad : numpy.ndarray
        n × n matrices.
    invariant : tuple of numpy.ndarray, optional
        ``(e, f)`` when ``c = eᵀx(t) − ∫_{t−τ}^{t} fᵀx(s) ds`` is conserved by every
        solution (``eᵀA = fᵀ``, ``eᵀA_d = −fᵀ``): the root s = 0 it brings is spurious
        for the system it was derived from, whose solutions have c = 0.
    characteristic : callable, optional
        ``F(s, τ)``, the exact scalar characteristic function of the system the equation
        represents (a loop's :meth:`~workbench.lti.linear_loop.LinearLoop.characteristic`):
        its residual is reported at each root, and s = 0 is kept as a root when
        ``F(0, τ) = 0``.
    names : tuple of str, optional
        State names.
    loop_a : numpy.ndarray, optional
        With ``characteristic``: the matrix A₀ of the represented loop, for which
        ``det(sI − A₀)·F(s)`` is entire (F has poles at A₀'s eigenvalues where feedback
        does not move them): its relative size is the residual reported.
    """

    a: np.ndarray
    ad: np.ndarray
    invariant: tuple[np.ndarray, np.ndarray] | None = None
    characteristic: Callable | None = None
    names: tuple[str, ...] | None = None
    loop_a: np.ndarray | None = None

    def __post_init__(self) -> None:
        a = np.array(self.a, dtype=float)
        ad = np.array(self.ad, dtype=float)
        if a.ndim != 2 or a.shape[0] != a.shape[1] or ad.shape != a.shape or a.size == 0:
            raise ValueError(f"A and Ad must be square matrices of one size (got shapes "
                             f"{a.shape} and {ad.shape})")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(ad))):
            raise ValueError("A and Ad must hold finite numbers")
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "ad", ad)
        if self.invariant is not None:
            e, f = (np.asarray(v, dtype=float) for v in self.invariant)
            scale = max(1.0, float(np.abs(f).max()))
            if not (np.allclose(e @ a, f, atol=1e-12 * scale)
                    and np.allclose(e @ ad, -f, atol=1e-12 * scale)):
                raise ValueError("invariant (e, f) must satisfy eᵀA = fᵀ and eᵀA_d = −fᵀ")
            object.__setattr__(self, "invariant", (e, f))
        names = self.names or tuple(f"x{i}" for i in range(a.shape[0]))
        object.__setattr__(self, "names", tuple(names))

    @property
    def n(self) -> int:
        return self.a.shape[0]

    def delta(self, s, tau: float) -> np.ndarray:
        """``Δ(s) = sI − A − A_d e^{−sτ}`` at each of the points ``s`` (stacked)."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        eye = np.eye(self.n)
        return (s[:, None, None] * eye - self.a
                - np.exp(-s * tau)[:, None, None] * self.ad)


def delay_equation(loop: LinearLoop) -> DelayEquation:
    """The delay equation of a linearised loop (see the module docstring).

    τ is both the actuator delay and the window of ``∫_{t−τ}^{t} u ds``; the equation's
    matrices do not depend on it.
    """
    n, k, b, k_i = loop.n, loop.k, loop.b, loop.k_i
    names = loop.state_names
    if k_i == 0:
        return DelayEquation(loop.a, np.outer(b, k), characteristic=loop.characteristic,
                             names=names, loop_a=loop.a)
    a = np.zeros((n + 1, n + 1))
    ad = np.zeros((n + 1, n + 1))
    a[:n, :n] = loop.a
    a[n, :n], a[n, n] = k, k_i
    ad[:n, :n], ad[:n, n] = np.outer(b, k), b * k_i
    ad[n, :n], ad[n, n] = -k, -k_i
    e = np.zeros(n + 1)
    e[n] = 1.0
    return DelayEquation(a, ad, invariant=(e, np.append(k, k_i)),
                         characteristic=loop.characteristic,
                         names=(*names, "window_integral"), loop_a=loop.a)


# --- step 1: the spectral discretisation --------------------------------------------------

def _chebyshev(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev extremal points ``cos(jπ/m)`` and the differentiation matrix on them."""
    j = np.arange(m + 1)
    x = np.cos(np.pi * j / m)
    c = np.where((j == 0) | (j == m), 2.0, 1.0) * (-1.0) ** j
    dx = x[:, None] - x[None, :]
    d = np.outer(c, 1 / c) / (dx + np.eye(m + 1))
    d -= np.diag(d.sum(axis=1))  # negative-sum trick: rows of a derivative sum to 0
    return x, d


def collocation_matrix(a, ad, tau: float, degree: int) -> np.ndarray:
    """The n(M + 1) × n(M + 1) discretised infinitesimal generator (module docstring).

    Block row 0 is the equation at θ = 0; block rows 1 … M the derivative at the other
    Chebyshev points of [−τ, 0], ordered from θ = 0 to θ = −τ.
    """
    a, ad = np.asarray(a, dtype=float), np.asarray(ad, dtype=float)
    n = a.shape[0]
    _, d = _chebyshev(degree)
    out = np.kron((2.0 / tau) * d, np.eye(n))
    out[:n, :] = 0.0
    out[:n, :n] = a
    out[:n, -n:] = ad
    return out


def _balanced(equation: DelayEquation) -> tuple[np.ndarray, np.ndarray]:
    """``(T⁻¹AT, T⁻¹A_dT)`` for the power-of-two diagonal T balancing |A| + |A_d|."""
    _, (scale, _) = linalg.matrix_balance(np.abs(equation.a) + np.abs(equation.ad),
                                          permute=False, separate=True)
    return (equation.a * scale[None, :] / scale[:, None],
            equation.ad * scale[None, :] / scale[:, None])


# --- step 2: Newton on det Δ -------------------------------------------------------------

def _newton(a, ad, tau: float, s0: np.ndarray, iterations: int = 60,
            deflate_zero: bool = False, scale: float = 1.0):
    """Polish the points ``s0`` as roots of ``det Δ``; ``(roots, converged)``.

    ``deflate_zero``: of ``det Δ(s)/s`` instead (the equation has the spurious root 0 by
    construction), whose step is ``−1/(tr(Δ⁻¹Δ′) − 1/s)``: no start converges to the
    spurious root, so no tolerance is needed to tell it from a genuine root near 0.
    """
    n = a.shape[0]
    eye = np.eye(n)
    s = np.array(s0, dtype=complex)
    done = np.zeros(s.size, dtype=bool)
    last = np.full(s.size, np.inf)
    for _ in range(iterations):
        with np.errstate(all="ignore"):  # e^{−sτ} overflows far left: such points fail
            z = np.exp(-s * tau)[:, None, None]
            s = np.where(np.isfinite(z[:, 0, 0]), s, np.nan)
            z = np.where(np.isfinite(z), z, 0.0)
            delta = s[:, None, None] * eye - a - z * ad
            derivative = eye + tau * z * ad
            bad = ~np.all(np.isfinite(delta), axis=(1, 2))
            delta = np.where(bad[:, None, None], eye, delta)  # solvable; step unused
            try:
                trace = np.trace(np.linalg.solve(delta, derivative), axis1=1, axis2=2)
            except np.linalg.LinAlgError:  # exactly singular somewhere: solve one by one
                trace = np.array([_trace_or_inf(d, p) for d, p in zip(delta, derivative,
                                                                    strict=True)])
            if deflate_zero:
                trace = trace - 1 / s
            step = np.where(np.isfinite(trace) & (trace != 0), -1 / trace, 0)
        step = np.where(done | ~np.isfinite(s), 0, step)
        s = s + step
        last = np.where(done, last, np.abs(step))
        # Steps at rounding level (near a root Δ is nearly singular, so they jitter at a
        # few ε·|s| rather than vanish); the backward error decides afterwards.
        small = np.abs(step) <= 64 * _EPS * (scale + np.abs(s))
        done |= small | ~np.isfinite(s)
        if done.all():
            break
    converged = np.isfinite(s) & (last <= 1e-10 * (scale + np.abs(s)))
    return s, converged


def _trace_or_inf(delta, derivative) -> complex:
    try:
        return complex(np.trace(np.linalg.solve(delta, derivative)))
    except np.linalg.LinAlgError:
        return complex(np.inf)


def _relative_singularity(a, ad, tau, s) -> np.ndarray:
    """Backward error ``σ_min(Δ(s))/(|s| + ‖A‖ + ‖A_d‖·|e^{−sτ}|)`` at each point.

    The relative size of the smallest perturbation of (I, A, A_d) that makes s an exact
    root (Tisseur's backward error of a nonlinear eigenvalue): ≈ ε at a computed root.
    """
    n = a.shape[0]
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    out = np.full(s.size, np.inf)
    with np.errstate(all="ignore"):  # e^{−sτ} overflows far left: no root there
        z = np.exp(-s * tau)
        delta = s[:, None, None] * np.eye(n) - a - z[:, None, None] * ad
        ok = np.isfinite(z) & np.all(np.isfinite(delta), axis=(1, 2))
    if ok.any():
        smallest = np.linalg.svd(delta[ok], compute_uv=False)[:, -1]
        out[ok] = smallest / (np.abs(s[ok]) + np.linalg.norm(a, 2)
                              + np.linalg.norm(ad, 2) * np.abs(z[ok]))
    return out


# --- step 3: the argument principle ------------------------------------------------------

def _phase_and_rate(a, ad, tau, s) -> tuple[np.ndarray, np.ndarray]:
    """``arg det Δ(s)`` and the logarithmic derivative ``tr(Δ⁻¹Δ′)`` at each point
    (``inf`` where Δ is singular or the numbers overflow)."""
    if s.size > _CHUNK:
        parts = [_phase_and_rate(a, ad, tau, s[i:i + _CHUNK])
                 for i in range(0, s.size, _CHUNK)]
        return (np.concatenate([p for p, _ in parts]),
                np.concatenate([r for _, r in parts]))
    n = a.shape[0]
    eye = np.eye(n)
    with np.errstate(all="ignore"):
        z = np.exp(-s * tau)[:, None, None]
        delta = s[:, None, None] * eye - a - z * ad
        derivative = eye + tau * z * ad
        finite = np.all(np.isfinite(delta), axis=(1, 2)) & np.all(np.isfinite(derivative),
                                                                   axis=(1, 2))
        phase = np.zeros(s.size)
        rate = np.full(s.size, np.inf, dtype=complex)
        if finite.any():
            sign, _ = np.linalg.slogdet(delta[finite])
            phase[finite] = np.angle(sign)
            try:
                rate[finite] = np.trace(np.linalg.solve(delta[finite], derivative[finite]),
                                        axis1=1, axis2=2)
            except np.linalg.LinAlgError:  # exactly singular somewhere: one by one
                rate[finite] = [_trace_or_inf(d, q) for d, q in
                                zip(delta[finite], derivative[finite], strict=True)]
    rate = np.where(np.isfinite(rate), rate, np.inf)
    return phase, rate


#: Largest phase turn of det Δ allowed between two samples of the contour.
_TURN = np.pi / 3
#: Initial sample step along the contour: ``_STEP/(τ + 1/|s|)`` (e^{−sτ} turns by τ per
#: unit of Im s, a root near s by about 1/|s − root|).
_STEP = 0.3


def _contour(corners, tau: float, refine: float) -> np.ndarray:
    """Samples of the closed polygon ``corners``, step ``refine·_STEP/(τ + 1/|s|)``.

    Along an edge ``s = p + u·l`` (``|u| = 1``, ``0 ≤ l ≤ L``) the number of steps up to
    ``l`` is ``(τ·l + asinh((l − l₀)/d) − asinh(−l₀/d))/(refine·_STEP)``, ``l₀`` the
    closest approach to 0 and ``d`` its distance: exact, so an edge thousands of times
    longer than its distance to 0 (the left edge of a short delay's contour lies at
    Re s ≈ −ln 64/τ) is not over-sampled where a coarse grid would misjudge the 1/|s|
    peak (the count of samples then grew as 1/τ and ran out below τ ≈ 1e-9 s).
    """
    pieces = []
    for p, q in itertools.pairwise(corners):
        length = abs(q - p)
        if length == 0:
            continue
        u = (q - p) / length
        along = -(np.conj(u) * p).real  # l₀: where the edge's line comes closest to 0
        distance = max(abs((np.conj(u) * p).imag), 1e-300)

        def steps(position, along=along, distance=distance):
            return (tau * position + np.arcsinh((position - along) / distance)
                    - np.arcsinh(-along / distance)) / (refine * _STEP)
        # A grid resolving both terms: uniform in l, and uniform in asinh((l − l₀)/d).
        warped = along + distance * np.sinh(np.linspace(
            np.arcsinh(-along / distance), np.arcsinh((length - along) / distance), 257))
        grid = np.unique(np.clip(np.concatenate([np.linspace(0.0, length, 257), warped]),
                                 0.0, length))
        cumulative = steps(grid)
        total = float(cumulative[-1])
        count = int(min(max(64, math.ceil(total)), _MAX_EVALUATIONS))
        positions = np.interp(np.linspace(0.0, total, count + 1)[:-1], cumulative, grid)
        pieces.append(p + u * positions)
    return np.append(np.concatenate(pieces), corners[-1])


def _wind(a, ad, tau: float, corners, refine: float):
    """``(winding number or None, evaluations)`` along the polygon, refined until every
    step turns the phase by at most π/3 *and* ``|tr(Δ⁻¹Δ′)|·|ds| <= π/3`` at both ends
    (the first alone cannot see a turn by 2π)."""
    points = _contour(corners, tau, refine)
    if points.size > _MAX_EVALUATIONS:
        return None, 0
    phase, rate = _phase_and_rate(a, ad, tau, points)
    evaluations = points.size
    while True:
        turn = np.angle(np.exp(1j * np.diff(phase)))
        step = np.abs(np.diff(points))
        fast = ((np.abs(turn) > _TURN) | (np.abs(rate[:-1]) * step > _TURN)
                | (np.abs(rate[1:]) * step > _TURN))
        if not fast.any():
            return float(np.sum(turn) / (2 * np.pi)), evaluations
        if evaluations + int(fast.sum()) > _MAX_EVALUATIONS:
            return None, evaluations
        index = np.flatnonzero(fast)
        middle = (points[index] + points[index + 1]) / 2
        new_phase, new_rate = _phase_and_rate(a, ad, tau, middle)
        points = np.insert(points, index + 1, middle)
        phase = np.insert(phase, index + 1, new_phase)
        rate = np.insert(rate, index + 1, new_rate)
        evaluations += middle.size


def _winding(a, ad, tau: float, sigma: float) -> dict:
    """Number of zeros of det Δ in Re s > σ, by the argument principle (module docstring).

    The count is accepted only if a second, independent pass with half the initial step
    gives the same number.
    """
    with np.errstate(over="ignore"):
        radius = float(np.linalg.norm(a, 2) + np.linalg.norm(ad, 2) * math.exp(
            min(-sigma * tau, 700.0)))
    right = max(1.05 * radius + 1.0, sigma + 1.0)
    top = 1.05 * radius + 1.0
    corners = [complex(sigma, -top), complex(right, -top), complex(right, top),
               complex(sigma, top), complex(sigma, -top)]
    first, evaluations = _wind(a, ad, tau, corners, 1.0)
    second, more = (None, 0) if first is None else _wind(a, ad, tau, corners, 0.5)
    evaluations += more
    out = {"sigma": float(sigma), "counted": None, "evaluations": evaluations,
           "radius": float(top), "reason": None}
    if first is None or second is None:
        out["reason"] = (f"the phase of det Δ did not settle within {_MAX_EVALUATIONS} "
                         "evaluations (a root on the contour, or a delay too long for the "
                         "contour's size)")
    elif round(first) != round(second) or abs(first - round(first)) > 0.05:
        out["reason"] = (f"the count changed with the sampling ({first:.3f} and "
                         f"{second:.3f} turns): not trusted")
    else:
        out["counted"] = round(first)
    return out


# --- the roots ---------------------------------------------------------------------------

@dataclass(frozen=True)
class CharacteristicRoots:
    """The result of :func:`characteristic_roots`: a frozen record, JSON-ready by
    :meth:`to_dict`.

    ``roots``, ``spurious`` and ``argument_principle`` are plain JSON data, to be read, not
    changed (left out of the hash).

    Attributes
    ----------
    roots : list of [float, float]
        The rightmost characteristic roots ``[Re, Im]``, by decreasing real part (complex
        pairs both), the spurious one excluded.
    spectral_abscissa : float or None
        The largest real part among ``roots`` (None when no root was found).
    stable : bool or None
        ``spectral_abscissa < 0`` when ``verified``; None otherwise (no verdict).
    verified : bool
        Whether the argument principle counted as many roots in its half plane as were
        found (so none is missing right of the reported ones).
    reason : str or None
        Why the result is not verified.
    tau : float
        The delay [s].
    degree : int
        The Chebyshev degree M of the discretisation that passed (or was last tried).
    spurious : list of dict
        Roots of ``det Δ`` that are no roots of the system represented, each
        ``{"root": [re, im], "reason": …}``.
    residual : float
        Largest backward error ``σ_min(Δ(s))/(|s| + ‖A‖ + ‖A_d‖|e^{−sτ}|)`` at the reported
        roots (rounding level when they are roots).
    characteristic_residual : float or None
        For a loop: the largest relative residual
        ``|det(sI − A₀)F(s)|/(|s| + ‖A‖ + ‖A_d‖|e^{−sτ}|)^{n₀}`` of its scalar
        characteristic function at the reported roots (:func:`_characteristic_residual`).
    argument_principle : dict
        ``sigma`` (the half plane ``Re s > sigma`` counted), ``counted`` (zeros of det Δ
        there, by the winding number), ``found`` (roots found there, spurious included),
        ``agrees``, ``evaluations`` and ``radius`` of the contour, ``reason`` when no
        count was possible.
    """

    roots: list[list[float]] = field(hash=False)
    spectral_abscissa: float | None
    stable: bool | None
    verified: bool
    reason: str | None
    tau: float
    degree: int
    spurious: list[dict] = field(hash=False)
    residual: float
    characteristic_residual: float | None
    argument_principle: dict = field(hash=False)

    def to_dict(self) -> dict:
        """The record as a plain dict, a deep copy: the keys are the attributes, in their
        order (standard JSON)."""
        return asdict(self)


def _f0_vanishes(equation: DelayEquation, tau: float) -> tuple[bool, complex]:
    """Whether ``F(0, τ)`` is zero to rounding, relative to the sizes of its terms.

    For a loop ``F(0) = 1 − G(0) − k_I τ``: rounding in its three terms is about
    ε·(1 + |G(0)| + |k_I τ|); the computed F(0) is allowed
    1000 times that (a root crossing the origin exactly at this τ is a measure-zero event;
    this decides whether the computed F(0) is one).
    """
    f0 = complex(equation.characteristic(0.0, tau)[0])
    terms = 1.0
    if equation.invariant is not None:
        _, f = equation.invariant
        # F(0) = 1 − G(0) − k_I τ; G(0) and k_I τ from the invariant's f = (K, k_I).
        k_tau = abs(f[-1]) * tau
        terms += abs(1.0 - f0 - f[-1] * tau) + k_tau
    return abs(f0) <= 1e3 * _EPS * terms, f0


def _classify(equation: DelayEquation, tau: float, roots: np.ndarray):
    """``(genuine roots, spurious list)``: with an invariant, s = 0 is a root of det Δ by
    construction (module docstring). The roots were polished on ``det Δ(s)/s`` (deflated,
    :func:`_newton`), so a polished root converges to 0 only from a start exactly at 0 —
    those (|s| at rounding level, ``64ε·scale``) are dropped; s = 0 is listed as spurious
    and kept as a genuine root only if ``F(0, τ) = 0`` too (:func:`_f0_vanishes`)."""
    if equation.invariant is None:
        return np.asarray(roots, dtype=complex), []
    scale = _size(equation.a, equation.ad)
    keep = [s for s in roots if abs(s) > 64 * _EPS * scale]
    reason = ("s = 0 is a root of det(sI − A − A_d e^{−sτ}) for every τ: the equation "
              "conserves c = eᵀx(t) − ∫_{t−τ}^{t} fᵀx(s) ds (for a loop: the window "
              "integral w minus the integral of u), a mode the represented system, whose "
              "solutions have c = 0, does not have")
    if equation.characteristic is not None:
        vanishes, f0 = _f0_vanishes(equation, tau)
        if vanishes:  # a real root through the origin at this very τ
            near = 1e-7 * scale  # _distinct's tolerance: the same root, polished
            keep = [s for s in keep if abs(s) > near]
            keep.append(0j)
            reason += (f"; here F(0) = {f0.real:.3g}: s = 0 is also a (simple) root of the "
                       "system, counted once among the roots")
        else:
            reason += f"; its characteristic function is F(0) = {f0.real:.6g} ≠ 0 there"
    return np.array(keep, dtype=complex), [{"root": [0.0, 0.0], "reason": reason}]


def _distinct(values: np.ndarray, scale: float) -> np.ndarray:
    out: list[complex] = []
    for v in sorted(values, key=lambda s: (-s.real, -s.imag)):
        if all(abs(v - w) > 1e-7 * (scale + abs(v)) for w in out):
            out.append(complex(v))
    return np.array(out, dtype=complex)


def _size(a, ad) -> float:
    """``‖A‖ + ‖A_d‖``, the scale every tolerance of this module is relative to (a tiny
    floor for A = A_d = 0)."""
    return max(float(np.linalg.norm(a, 2) + np.linalg.norm(ad, 2)), 1e-300)


def _check_tau(tau, name: str = "tau") -> float:
    """``tau`` as a float in ``[MIN_TAU, MAX_TAU]``; ``ValueError`` naming ``name`` and
    the range."""
    try:
        value = float(tau)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and MIN_TAU <= value <= MAX_TAU):
        raise ValueError(f"{name} must be in [{MIN_TAU:g}, {MAX_TAU:g}] s (got {tau!r})")
    return value


def characteristic_roots(equation: DelayEquation | LinearLoop, tau: float, count: int = 8,
                         degree: int | None = None, check: bool = True
                         ) -> CharacteristicRoots:
    """The rightmost characteristic roots at delay ``tau`` (see the module docstring).

    Parameters
    ----------
    equation : DelayEquation or LinearLoop
        The equation, or a linearised loop (converted by :func:`delay_equation`).
    tau : float
        Delay τ [s], in [:data:`MIN_TAU`, :data:`MAX_TAU`].
    count : int
        How many roots to report (a complex pair is not split: one more may come).
    degree : int, optional
        Chebyshev degree M to start with (default :data:`DEFAULT_DEGREE`); doubled until
        the argument principle agrees, up to :data:`MAX_DEGREE`.
    check : bool
        Count the roots by the argument principle (``False``: one degree, no count; for
        scans where only the abscissa is needed and the check is made at the end).

    Returns
    -------
    CharacteristicRoots
    """
    if isinstance(equation, LinearLoop):
        equation = delay_equation(equation)
    tau = _check_tau(tau)
    if not (isinstance(count, int | np.integer) and 1 <= count <= 200):
        raise ValueError(f"count must be an integer in [1, 200] (got {count!r})")
    degree = DEFAULT_DEGREE if degree is None else int(degree)
    if not 2 <= degree <= MAX_DEGREE:
        raise ValueError(f"degree must be an integer in [2, {MAX_DEGREE}] (got {degree})")
    a, ad = _balanced(equation)
    scale = _size(a, ad)
    while True:
        result = _roots_at_degree(equation, a, ad, tau, count, degree, scale, check)
        ap = result.argument_principle
        if not check or ap["agrees"] or 2 * degree > MAX_DEGREE:
            return result
        degree *= 2


def _roots_at_degree(equation, a, ad, tau, count, degree, scale, check):
    eigenvalues = np.linalg.eigvals(collocation_matrix(a, ad, tau, degree))
    # The rightmost eigenvalues are the converged ones; polish a margin beyond `count`.
    order = np.argsort(-eigenvalues.real)
    starts = eigenvalues[order[:min(eigenvalues.size, count + 2 * equation.n + 8)]]
    polished, converged = _newton(a, ad, tau, starts,
                                  deflate_zero=equation.invariant is not None, scale=scale)
    polished = polished[converged]
    residual_all = _relative_singularity(a, ad, tau, polished) if polished.size else \
        np.zeros(0)
    polished = polished[residual_all <= 1e3 * _EPS * equation.n]
    polished = _distinct(polished, scale)
    genuine, spurious = _classify(equation, tau, polished)
    genuine = genuine[np.argsort(-genuine.real, kind="stable")]
    everything = genuine
    # Only roots the argument principle can afford to count: within ln(64)/τ of the
    # rightmost (further left, the contour's radius ‖A‖ + ‖A_d‖e^{−στ} grows as e^{−στ},
    # and the chains of delay roots there need ever higher degrees).
    if genuine.size:
        genuine = genuine[genuine.real > genuine[0].real - math.log(_REACH) / tau]
    reported = list(genuine[:count])
    # Complete a complex pair cut by `count`.
    if len(reported) < genuine.size and reported and abs(reported[-1].imag) > 0:
        partner = np.conj(reported[-1])
        rest = genuine[len(reported):]
        near = np.flatnonzero(np.abs(rest - partner) <= 1e-7 * (scale + abs(partner)))
        if near.size and not any(abs(r - partner) <= 1e-7 * (scale + abs(partner))
                                 for r in reported):
            reported.append(rest[near[0]])
    reported = np.array(reported, dtype=complex)
    # Clean conjugate pairs' imaginary parts at rounding level to exact zeros.
    reported = np.where(np.abs(reported.imag) <= 1e-12 * (scale + np.abs(reported)),
                        reported.real, reported)
    residual = float(np.max(_relative_singularity(a, ad, tau, reported))) \
        if reported.size else 0.0
    f_residual = None
    if equation.characteristic is not None and equation.loop_a is not None and reported.size:
        f_residual = _characteristic_residual(equation, tau, reported)
    ap = {"sigma": None, "counted": None, "found": None, "agrees": None,
          "evaluations": 0, "radius": None,
          "reason": ("no root was found to count (Newton converged from none of the "
                     "discretisation's eigenvalues)" if check else "not checked")}
    if check and reported.size:
        lowest = float(np.min(reported.real))
        candidates = [r.real for r in everything] + [0.0] * len(spurious)
        below = [x for x in candidates if x < lowest - 1e-9 * (scale + abs(lowest))]
        if len(reported) < count:  # all there are within reach? count the whole reach
            sigma = float(np.max(reported.real)) - math.log(_REACH) / tau
        else:  # just below the reported roots: a root missed between them and σ counts
            gap = (lowest - max(below)) / 2 if below else math.inf
            sigma = lowest - min(gap, 0.05 * (1.0 + abs(lowest)))
        ap = _winding(a, ad, tau, sigma)
        found = int(np.sum(everything.real > sigma)) + sum(0 > sigma for _ in spurious)
        ap["found"] = int(found)
        ap["agrees"] = bool(ap["counted"] is not None and ap["counted"] == found)
    abscissa = float(np.max(reported.real)) if reported.size else None
    verified = bool(check and ap["agrees"])
    if verified:
        reason = None
    elif not check:
        reason = "not checked by the argument principle"
    elif ap["counted"] is None:
        reason = f"the roots could not be counted: {ap['reason']}"
    else:
        reason = (f"the argument principle counts {ap['counted']} zeros of det Δ right of "
                  f"Re s = {ap['sigma']:.6g} but {ap['found']} were found at the highest "
                  f"degree {degree}: roots are missing (the delay is too long for the "
                  "discretisation), so the abscissa shown is only a lower bound")
    return CharacteristicRoots(
        roots=[[float(r.real), float(r.imag)] for r in reported],
        spectral_abscissa=abscissa,
        stable=(bool(abscissa < 0) if verified and abscissa is not None else None),
        verified=verified, reason=reason,
        tau=tau, degree=degree, spurious=spurious, residual=residual,
        characteristic_residual=f_residual, argument_principle=ap)


def _characteristic_residual(equation: DelayEquation, tau: float, roots) -> float:
    """Largest relative residual of the loop's characteristic function at the roots.

    ``φ(s) = det(sI − A₀)·F(s) = ∏(s − λᵢ)·(1 − e^{−sτ}G(s) − k_I(1 − e^{−sτ})/s)`` is
    entire (F alone has poles at plant poles that feedback does not move: with K = 0 every
    root is one, and F ≡ 1). Its residual relative to the size of its terms,
    ``|φ(s)| / (∏(|s| + |λᵢ|)·(1 + |e^{−sτ}G(s)| + |k_I(1 − e^{−sτ})/s|))``, is ≈ ε at a
    root and of order one away from the roots, computed through the loop's transfer
    function rather than through det Δ.
    """
    roots = np.asarray(roots, dtype=complex)
    poles = np.linalg.eigvals(equation.loop_a)
    k_i = float(equation.invariant[1][-1]) if equation.invariant is not None else 0.0
    f = np.asarray(equation.characteristic(roots, tau), dtype=complex)
    with np.errstate(all="ignore"):
        z = np.exp(-roots * tau)
        window = np.where(roots == 0, tau, (1 - z) / np.where(roots == 0, 1, roots))
        delayed = 1 - f - k_i * window  # e^{−sτ}G(s)
        factors = np.abs(roots[:, None] - poles[None, :]) / (
            np.abs(roots)[:, None] + np.abs(poles)[None, :])
        relative = (np.abs(f) * np.prod(factors, axis=1)
                    / (1 + np.abs(delayed) + np.abs(k_i * window)))
    relative = np.where(np.isfinite(relative), relative, np.inf)
    return float(np.max(relative))


def spectral_abscissa(equation: DelayEquation | LinearLoop, tau: float,
                      degree: int | None = None) -> float:
    """The largest real part of the characteristic roots at ``tau`` (spurious excluded).

    The two rightmost roots are found and counted by the argument principle (a missed
    root raises the degree), as by :func:`characteristic_roots`.
    """
    return characteristic_roots(equation, tau, count=2, degree=degree).spectral_abscissa


def delay_margin_from_roots(equation: DelayEquation | LinearLoop, tau_max: float,
                            points: int = 200, degree: int | None = None) -> dict:
    """The smallest τ in (0, tau_max] at which the spectral abscissa reaches zero.

    The abscissa is evaluated on ``points`` delays spaced evenly in (0, tau_max]; at the
    first sign change it is refined by Brent's method (it is continuous in τ). A root that
    crosses and crosses back between two grid points would be missed: that is why the
    exact margins come from the crossing method, and this one is their independent check.

    Returns
    -------
    dict
        ``delay_margin`` [s] (None if the abscissa stays < 0 on the grid, or is >= 0 at
        its first point), ``bracket`` (the two grid delays around it) and ``reason``.
    """
    if isinstance(equation, LinearLoop):
        equation = delay_equation(equation)
    tau_max = _check_tau(tau_max, "tau_max")
    if not (isinstance(points, int) and 2 <= points <= 100_000):
        raise ValueError(f"points must be an integer in [2, 100000] (got {points!r})")
    if tau_max / points < MIN_TAU:  # the grid's first delay
        raise ValueError(f"tau_max/points must be >= {MIN_TAU:g} s (got {tau_max / points:g})")
    taus = np.linspace(tau_max / points, tau_max, points)
    previous = None
    for tau in taus:
        value = spectral_abscissa(equation, float(tau), degree)
        if value >= 0:
            if previous is None:
                return {"delay_margin": None, "bracket": None,
                        "reason": f"not stable at the grid's smallest delay {tau:g} s "
                                  f"(abscissa {value:.6g} 1/s)"}
            margin = optimize.brentq(lambda t: spectral_abscissa(equation, t, degree),
                                     previous, float(tau), xtol=1e-13, rtol=4 * _EPS)
            return {"delay_margin": float(margin), "bracket": [previous, float(tau)],
                    "reason": None}
        previous = float(tau)
    return {"delay_margin": None, "bracket": None,
            "reason": f"stable on the whole grid up to tau = {tau_max:g} s"}


# --- exact crossings of a general (A, A_d) ----------------------------------------------------

def axis_crossings(a, ad) -> dict:
    """Exact imaginary-axis crossings and delay margin of ``ẋ = A x + A_d x(t − τ)``.

    Chen–Gu–Nett: ``jω`` is a root for some τ exactly when ``z = e^{−jωτ}`` (|z| = 1) makes
    ``A + zA_d`` have the eigenvalue ``jω``; then ``A + z̄A_d`` has ``−jω``, so 0 is an
    eigenvalue of the Kronecker sum ``(A + zA_d) ⊕ (A + z⁻¹A_d)``, i.e. z solves the
    quadratic eigenproblem ``[z²(A_d ⊗ I) + z(A ⊕ A) + I ⊗ A_d] v = 0`` of size n². Its
    unimodular eigenvalues give ω (eigenvalues of A + zA_d on the axis) and
    ``τ = ((−arg z) mod 2π)/ω``; each (ω, τ) is polished by Newton's method on
    ``det Δ(jω; τ) = 0`` (two real equations in ω, τ).

    Returns
    -------
    dict
        ``delay_margin`` (smallest crossing τ [s], None without one), ``crossing_frequency``
        [rad/s], ``crossings`` (each ``omega``, ``tau``), ``stable_without_delay`` (A + A_d
        Hurwitz) and ``reason`` (``None``, ``"unstable without delay"`` or ``"no
        crossing"``: stable for every delay).
    """
    equation = DelayEquation(a, ad)
    a, ad, n = equation.a, equation.ad, equation.n
    undelayed = np.linalg.eigvals(a + ad)
    # Relative to the matrices (an absolute 1 would call A = −1e-14 "not Hurwitz").
    tolerance = 1e3 * _EPS * _size(a, ad)
    stable = bool(np.max(undelayed.real) < -tolerance)
    eye = np.eye(n)
    kron_sum = np.kron(a, eye) + np.kron(eye, a)
    m = n * n
    left = np.block([[np.zeros((m, m)), np.eye(m)], [-np.kron(eye, ad), -kron_sum]])
    right = np.block([[np.eye(m), np.zeros((m, m))], [np.zeros((m, m)), np.kron(ad, eye)]])
    with np.errstate(all="ignore"):
        zs = linalg.eigvals(left, right)
    zs = zs[np.isfinite(zs)]
    scale = _size(a, ad)
    crossings = []
    for z in zs[np.abs(np.abs(zs) - 1) <= 1e-6]:
        z = z / abs(z)
        for lam in np.linalg.eigvals(a + z * ad):
            if lam.imag <= 0 or abs(lam.real) > 1e-6 * scale:
                continue
            omega = float(lam.imag)
            tau = float((-np.angle(z)) % (2 * np.pi) / omega)
            polished = _polish_crossing(a, ad, omega, tau)
            if polished is None:
                continue
            omega, tau = polished
            if tau > 0 and not any(abs(omega - c["omega"]) <= 1e-9 * (1 + omega)
                                   and abs(tau - c["tau"]) <= 1e-9 * (1 + tau)
                                   for c in crossings):
                crossings.append({"omega": omega, "tau": tau})
    crossings.sort(key=lambda c: c["omega"])

    def result(margin=None, omega=None, reason=None):
        return {"delay_margin": margin, "crossing_frequency": omega,
                "crossings": crossings, "stable_without_delay": stable, "reason": reason}

    if not stable:
        return result(reason="unstable without delay")
    if not crossings:
        return result(reason="no crossing")
    first = min(crossings, key=lambda c: c["tau"])
    return result(first["tau"], first["omega"])


def _polish_crossing(a, ad, omega: float, tau: float):
    """Newton on det Δ(jω; τ) = 0 in the real unknowns (ω, τ); None if it fails."""
    n = a.shape[0]
    eye = np.eye(n)
    for _ in range(50):
        z = np.exp(-1j * omega * tau)
        delta = 1j * omega * eye - a - z * ad
        try:
            inverse = np.linalg.inv(delta)
        except np.linalg.LinAlgError:
            return omega, tau  # exactly singular: a root already
        d_omega = np.trace(inverse @ (1j * eye + 1j * tau * z * ad))
        d_tau = np.trace(inverse @ (1j * omega * z * ad))
        jac = np.array([[d_omega.real, d_tau.real], [d_omega.imag, d_tau.imag]])
        try:
            step = np.linalg.solve(jac, [-1.0, 0.0])
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(step)):
            return omega, tau  # the root itself: the logarithmic derivative blew up
        omega, tau = omega + step[0], tau + step[1]
        if abs(step[0]) <= 4 * _EPS * abs(omega) and abs(step[1]) <= 4 * _EPS * abs(tau):
            break
    if omega <= 0:
        return None
    # A root: the backward error at rounding level.
    error = float(_relative_singularity(a, ad, tau, 1j * omega)[0])
    return (float(omega), float(tau)) if error <= 1e-10 else None
