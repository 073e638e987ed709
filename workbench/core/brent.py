"""Brent's methods for one real variable: a bracketed root and a bounded minimum.

The margins of a loop refine a handful of crossings per call; :mod:`scipy.optimize`, whose
``brentq`` and ``minimize_scalar`` they used, costs several tenths of a second to import
(more than the whole computation, and on the path of every ``simulate`` that checks its
delay margin). These are the same two algorithms, from R. P. Brent, *Algorithms for
Minimization without Derivatives* (1973): ``zero`` (inverse quadratic interpolation,
secant and bisection, chapter 4) and ``fmin`` (golden section and parabolic interpolation,
chapter 5), in plain Python; the tests hold them to scipy's results.

Examples
--------
>>> import math
>>> abs(root(lambda x: x * x - 2, 0.0, 2.0, xtol=1e-300) - math.sqrt(2)) <= 4e-16
True
>>> x, fx = minimum(lambda x: (x - 1) ** 2 + 3, -4.0, 5.0)
>>> round(x, 6), fx
(1.0, 3.0)
"""

from __future__ import annotations

import math
from collections.abc import Callable

__all__ = ["minimum", "root"]

_EPS = 2.220446049250313e-16


def root(f: Callable[[float], float], a: float, b: float, xtol: float = 2e-12,
         rtol: float = 4 * _EPS, maxiter: int = 200) -> float:
    """A root of ``f`` in ``[a, b]``, where ``f(a)`` and ``f(b)`` differ in sign (Brent).

    The returned ``x`` is within ``xtol + rtol·|x|`` of a sign change of ``f`` (the
    convention of ``scipy.optimize.brentq``). ``ValueError`` if the signs do not differ.
    """
    fa, fb = f(a), f(b)
    if fa == 0:
        return a
    if fb == 0:
        return b
    if (fa > 0) == (fb > 0):
        raise ValueError(f"f(a) and f(b) must differ in sign (got {fa!r} and {fb!r})")
    c, fc = a, fa
    d = e = b - a
    for _ in range(maxiter):
        if (fb > 0) == (fc > 0):  # keep the root between b and c
            c, fc = a, fa
            d = e = b - a
        if abs(fc) < abs(fb):  # b the best estimate
            a, b, c = b, c, b
            fa, fb, fc = fb, fc, fb
        tol = xtol / 2 + rtol * abs(b) / 2
        m = (c - b) / 2
        if abs(m) <= tol or fb == 0:
            return b
        if abs(e) >= tol and abs(fa) > abs(fb):
            s = fb / fa
            if a == c:  # secant
                p, q = 2 * m * s, 1 - s
            else:  # inverse quadratic interpolation
                q, r = fa / fc, fb / fc
                p = s * (2 * m * q * (q - r) - (b - a) * (r - 1))
                q = (q - 1) * (r - 1) * (s - 1)
            if p > 0:
                q = -q
            else:
                p = -p
            if 2 * p < min(3 * m * q - abs(tol * q), abs(e * q)):
                e, d = d, p / q  # interpolation accepted
            else:
                d = e = m  # bisection
        else:
            d = e = m
        a, fa = b, fb
        b += d if abs(d) > tol else math.copysign(tol, m)
        fb = f(b)
    return b


def minimum(f: Callable[[float], float], a: float, b: float, xtol: float = 1e-12,
            maxiter: int = 500) -> tuple[float, float]:
    """``(x, f(x))`` at a local minimum of ``f`` on ``[a, b]`` (Brent's ``fmin``).

    ``x`` is located to within ``xtol + √ε·|x|`` (the method's limit: a smooth minimum is
    flat to second order).
    """
    if not a < b:
        raise ValueError(f"bounds must satisfy a < b (got {a!r}, {b!r})")
    golden = (3 - math.sqrt(5)) / 2
    sqrt_eps = math.sqrt(_EPS)
    v = w = x = a + golden * (b - a)
    fv = fw = fx = f(x)
    d = e = 0.0
    for _ in range(maxiter):
        middle = (a + b) / 2
        tol1 = sqrt_eps * abs(x) + xtol / 3
        tol2 = 2 * tol1
        if abs(x - middle) <= tol2 - (b - a) / 2:
            break
        parabolic = False
        if abs(e) > tol1:
            r = (x - w) * (fx - fv)
            q = (x - v) * (fx - fw)
            p = (x - v) * q - (x - w) * r
            q = 2 * (q - r)
            if q > 0:
                p = -p
            q = abs(q)
            if abs(p) < abs(q * e / 2) and q * (a - x) < p < q * (b - x):
                e, d = d, p / q
                u = x + d
                if u - a < tol2 or b - u < tol2:
                    d = math.copysign(tol1, middle - x)
                parabolic = True
        if not parabolic:
            e = (a if x >= middle else b) - x
            d = golden * e
        u = x + (d if abs(d) >= tol1 else math.copysign(tol1, d))
        fu = f(u)
        if fu <= fx:
            if u >= x:
                a = x
            else:
                b = x
            v, fv, w, fw, x, fx = w, fw, x, fx, u, fu
        else:
            if u < x:
                a = u
            else:
                b = u
            if fu <= fw or w == x:
                v, fv, w, fw = w, fw, u, fu
            elif fu <= fv or v == x or v == w:
                v, fv = u, fu
    return x, fx
