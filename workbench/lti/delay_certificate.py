"""Certified delay bounds: the Bessel–Legendre LMI hierarchy, solved and then verified.

For ``ẋ = A x(t) + A_d x(t − h)`` (a constant delay h > 0) and an order N = 0, 1, 2, …
(N = 0: Jensen's inequality; N = 1: Wirtinger's; Seuret and Gouaisbaut, "Hierarchy of LMI
conditions for the stability analysis of time-delay systems", Systems & Control Letters 81,
2015), the Lyapunov–Krasovskii functional is

    V = ξᵀPξ + ∫_{t−h}^{t} xᵀS x ds + h ∫_{−h}^{0}∫_{t+θ}^{t} ẋᵀR ẋ ds dθ,
    ξ = (x(t), Ω₀, …, Ω_{N−1}),   Ω_k = ∫_{−h}^{0} ℓ_k(θ) x(t + θ) dθ,

with ℓ_k the Legendre polynomials shifted to [−h, 0] (ℓ_k(0) = 1, ℓ_k(−h) = (−1)^k). With
the averages ``ω_k = Ω_k/h`` and ``ζ = (x(t), x(t − h), ω₀, …, ω_{N−1})``:

* ``ξ = G(h)ζ`` with G affine in h, and ``ξ̇ = Hζ`` with H independent of h: the first row
  is ``A x + A_d x(t − h)``, the others ``Ω̇_k = Γ_kζ``,
  ``Γ_k = x(t) − (−1)^k x(t − h) − Σ_{j<k} (2j + 1)(1 − (−1)^{k+j}) ω_j`` (the rule
  ``ℓ_k′ = Σ_{j<k} (2j+1)(1 − (−1)^{k+j})/h · ℓ_j``); Γ_k is also ``∫ ℓ_k ẋ``.
* The Bessel–Legendre inequality ``h∫ẋᵀRẋ ≥ Σ_{k=0}^{N} (2k + 1) (Γ_kζ)ᵀR(Γ_kζ)`` (R ⪰ 0)
  bounds the last term of V̇, so V̇ ≤ ζᵀ(Φ(h) + h²FᵀRF)ζ, F = [A, A_d, 0, …], with
  ``Φ(h) = He(G(h)ᵀPH) + e₁ᵀSe₁ − e₂ᵀSe₂ − Σ_k (2k + 1)Γ_kᵀRΓ_k``; by a Schur complement

      L(h) = [[Φ(h), h FᵀR], [h RF, −R]] ≺ 0,                                   (derivative)
      P + (1/h) diag(0, S, 3S, …, (2N − 1)S) ≻ 0,   S ≻ 0,                       (positivity)

  (the second from Bessel's inequality on ∫xᵀSx). L is **affine in h**; this module also
  requires ``L(0) ≺ 0`` with the same matrices. Then for every constant delay τ in (0, h]
  the same P, S, R make the functional of window τ a certificate: ``L(τ)`` is a convex
  combination of ``L(0)`` and ``L(h)``, and the positivity condition only gets easier as
  1/τ grows. So **a certificate at h proves exponential stability for every constant delay
  in (0, h]** (Krasovskii's theorem), not only at h; and the feasible set is an interval,
  which makes the bisection exact.

**A conserved mode** (a :class:`~workbench.lti.spectral_roots.DelayEquation` with an
``invariant`` (e, f): ``c = eᵀx(t) − ∫_{t−h}^{t} fᵀx ds`` is constant, the loop's window
integral augmented as a state, s = 0 a root for every h): no functional can decrease
along it, so V̇ < 0 is asked only on the hyperplane ``c = 0`` in which the represented
system lives. In ζ that is ``C(h)ζ = 0``, ``C(h) = eᵀe₁ − h fᵀe₃`` (affine in h), imposed
by Finsler's lemma: ``L(h) + He(Y C(h)) ≺ 0`` with a free multiplier Y, the same at both
vertices (so the interval argument stands), and likewise for the positivity
(``V > 0`` on c = 0, with ``C = [eᵀ, −fᵀ, 0, …]`` in ξ). It needs ω₀ in ζ, i.e. N ≥ 1; at
N = 0 the bound is ``None`` with that reason. A trajectory of the loop is one of the
augmented equation with c = 0 once its window is filled (t ≥ 2h), so the certificate
proves the loop's exponential stability.

**Numbers.** The system is first scaled exactly: a diagonal similarity of powers of two
balancing |A| + |A_d|, and time by a power of two so that the matrices are of order one —
both are exact in binary floating point, so a certificate of the scaled system is one of
the given system. The SDP (cvxpy, h a parameter: compiled once per system and order,
solved by Clarabel, an open-source interior-point solver; SCS is the fallback) maximises
the smallest eigenvalue margin t of all blocks under ``tr(positivity) + tr S + tr R ≤ 1``.
**The solver's word is not taken:** the returned matrices are checked afterwards in
double precision — the eigenvalues of every block, each with a margin of
:data:`VERIFY_MARGIN` times the block's norm (10⁵ times the rounding error of forming the
blocks and of ``eigvalsh``) — and only a verified certificate counts. The bisection keeps
as its lower end only verified delays, so the bound it reports is the largest h whose
verified certificate exists.

Examples
--------
>>> a, ad = np.array([[-2.0, 0.0], [0.0, -0.9]]), np.array([[-1.0, 0.0], [-1.0, -1.0]])
>>> result = certified_bound(a, ad, order=1, rtol=1e-3)
>>> 5.9 < result["bound"] < 6.17258, result["verified"]
(True, True)
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy import linalg

from workbench.lti.linear_loop import LinearLoop
from workbench.lti.spectral_roots import DelayEquation, axis_crossings, delay_equation

__all__ = ["MAX_ORDER", "SOLVERS", "VERIFY_MARGIN", "Bound", "certified_bound",
           "certify_equation", "certify_loop", "lift", "lmi_blocks", "scaled_system",
           "verify"]

#: Highest Bessel–Legendre order accepted (the LMI has (N + 3)·n rows).
MAX_ORDER = 10
#: Relative eigenvalue margin of the a-posteriori verification.
VERIFY_MARGIN = 1e-9
#: Open solvers, in the order tried.
SOLVERS = ("CLARABEL", "SCS")
#: Scaled delays searched: [2^-_LOW, 2^_HIGH] (after the time scaling).
_LOW, _HIGH = 30, 12
#: SCS, the fallback when Clarabel fails, with an iteration budget (its low accuracy
#: rarely passes the verification anyway).
_SOLVER_OPTIONS = {"SCS": {"max_iters": 20_000}}
#: Growth of the upper end when the search starts from a lower order's bound (the
#: hierarchy's bounds grow by little from one order to the next).
_GROWTH_FROM_START = (1.02, 1.1, 1.5)


# --- the scaled system ------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class _Scaled:
    """The system after the exact power-of-two scalings (module docstring)."""

    a: np.ndarray
    ad: np.ndarray
    invariant: tuple[np.ndarray, np.ndarray] | None
    time_scale: float  # t = time_scale · t̃: h = time_scale · h̃
    state_scale: np.ndarray  # x = diag(state_scale) · x̃

    @classmethod
    def of(cls, equation: DelayEquation) -> _Scaled:
        a, ad = equation.a, equation.ad
        _, (d, _) = linalg.matrix_balance(np.abs(a) + np.abs(ad), permute=False,
                                          separate=True)
        a_bal = a * d[None, :] / d[:, None]  # T⁻¹AT, T = diag(d): powers of two, exact
        ad_bal = ad * d[None, :] / d[:, None]
        size = max(np.linalg.norm(a_bal, 2), np.linalg.norm(ad_bal, 2), 1e-300)
        time_scale = 2.0 ** -round(math.log2(size))  # ‖T₀A‖ ≈ 1
        invariant = None
        if equation.invariant is not None:
            e, f = equation.invariant
            # c = eᵀx − ∫fᵀx: x = T x̃, ∫ dt = T₀ ∫ dt̃ (all exact).
            invariant = (e * d, time_scale * f * d)
        return cls(time_scale * a_bal, time_scale * ad_bal, invariant, time_scale, d)


# --- the LMI blocks, for cvxpy expressions and numbers alike ------------------------------

@dataclass(frozen=True, eq=False)
class _Structure:
    """The constant matrices of order N for an n-state system (see the module docstring)."""

    a: np.ndarray
    ad: np.ndarray
    order: int
    invariant: tuple[np.ndarray, np.ndarray] | None

    @property
    def n(self) -> int:
        return self.a.shape[0]

    def _e(self, i: int) -> np.ndarray:
        """Selection of block i of ζ (0: x, 1: x(t − h), 2 + k: ω_k)."""
        n, blocks = self.n, self.order + 2
        out = np.zeros((n, n * blocks))
        out[:, n * i:n * (i + 1)] = np.eye(n)
        return out

    @cached_property
    def f(self) -> np.ndarray:
        return self.a @ self._e(0) + self.ad @ self._e(1)

    @cached_property
    def gammas(self) -> list[np.ndarray]:
        out = []
        for k in range(self.order + 1):
            g = self._e(0) - (-1) ** k * self._e(1)
            for j in range(k):
                g = g - (2 * j + 1) * (1 - (-1) ** (k + j)) * self._e(2 + j)
            out.append(g)
        return out

    @cached_property
    def g0(self) -> np.ndarray:
        """G(h) = g0 + h·g1 (ξ = Gζ)."""
        rows = [self._e(0)] + [np.zeros_like(self._e(0))] * self.order
        return np.vstack(rows)

    @cached_property
    def g1(self) -> np.ndarray:
        rows = [np.zeros_like(self._e(0))] + [self._e(2 + k) for k in range(self.order)]
        return np.vstack(rows)

    @cached_property
    def h_matrix(self) -> np.ndarray:
        return np.vstack([self.f, *self.gammas[:self.order]])

    @cached_property
    def weights(self) -> list[np.ndarray]:
        """ξ's block k + 1 (Ω_k) selections, for diag(0, S, 3S, …)."""
        n, size = self.n, self.n * (self.order + 1)
        out = []
        for k in range(self.order):
            sel = np.zeros((n, size))
            sel[:, n * (k + 1):n * (k + 2)] = np.eye(n)
            out.append(sel)
        return out

    @property
    def zeta_size(self) -> int:
        return self.n * (self.order + 2)

    @property
    def xi_size(self) -> int:
        return self.n * (self.order + 1)

    @cached_property
    def constraint(self):
        """(C0, C1) with C(h) = C0 + h·C1 in ζ, and C in ξ; None without an invariant."""
        if self.invariant is None:
            return None
        e, f = self.invariant
        c0 = (e @ self._e(0))[None, :]
        c1 = (-f @ self._e(2))[None, :]
        c_xi = np.zeros((1, self.xi_size))
        c_xi[0, :self.n] = e
        c_xi[0, self.n:2 * self.n] = -f
        return c0, c1, c_xi


def _he(x):
    return x + x.T


def _blocks(st: _Structure, p, s, r, y, y_xi, h, h_inv):
    """``(positivity, L(h), L(0))`` as expressions in the decision matrices.

    Only ``+``, ``*`` by scalars and ``@`` by constant matrices: the same code gives cvxpy
    expressions (h a Parameter) and numbers (for the verification).
    """
    n, nz = st.n, st.zeta_size
    top = np.hstack([np.eye(nz), np.zeros((nz, n))])      # ζ of (ζ, v)
    bottom = np.hstack([np.zeros((n, nz)), np.eye(n)])     # v of (ζ, v)
    e0, e1 = st._e(0), st._e(1)
    constant = (_he(st.g0.T @ p @ st.h_matrix) + e0.T @ s @ e0 - e1.T @ s @ e1)
    for k, g in enumerate(st.gammas):
        constant = constant - (2 * k + 1) * (g.T @ r @ g)
    slope = _he(st.g1.T @ p @ st.h_matrix)
    if st.constraint is not None:
        c0, c1, _ = st.constraint
        constant = constant + _he(y @ c0)
        slope = slope + _he(y @ c1)

    def derivative(phi, hh):
        out = top.T @ phi @ top - bottom.T @ r @ bottom
        if hh is not None:
            out = out + hh * _he(top.T @ st.f.T @ r @ bottom)
        return out

    at_h = derivative(constant + h * slope, h)
    at_0 = derivative(constant, None)
    positive = p
    for k, sel in enumerate(st.weights):
        positive = positive + h_inv * ((2 * k + 1) * (sel.T @ s @ sel))
    if st.constraint is not None:
        positive = positive + _he(y_xi @ st.constraint[2])
    return positive, at_h, at_0


def lmi_blocks(equation: DelayEquation, h: float, order: int, p, s, r, y=None,
               y_xi=None) -> dict[str, np.ndarray]:
    """The blocks of the certificate (numbers): ``positivity``, ``derivative`` (L(h)),
    ``derivative_at_0`` (L(0)) and ``s``, for the given equation, unscaled.

    ``p`` is (N + 1)n × (N + 1)n, ``s`` and ``r`` n × n; ``y`` ((N + 2)n × 1) and ``y_xi``
    ((N + 1)n × 1) are the multipliers of an invariant (module docstring).
    """
    st = _Structure(equation.a, equation.ad, order, equation.invariant)
    p, s, r = (np.asarray(m, dtype=float) for m in (p, s, r))
    if equation.invariant is not None:
        y = np.asarray(y, dtype=float).reshape(-1, 1)
        y_xi = np.asarray(y_xi, dtype=float).reshape(-1, 1)
    positive, at_h, at_0 = _blocks(st, p, s, r, y, y_xi, float(h), 1.0 / float(h))
    def sym(m):
        return (m + m.T) / 2
    return {"positivity": sym(positive), "derivative": sym(at_h),
            "derivative_at_0": sym(at_0), "s": sym(s)}


def verify(blocks: dict[str, np.ndarray], margin: float = VERIFY_MARGIN) -> dict:
    """Check a certificate's blocks in double precision, with a relative margin.

    ``positivity`` and ``s`` must have every eigenvalue above ``margin·‖block‖₂``,
    ``derivative`` and ``derivative_at_0`` every eigenvalue below ``−margin·‖block‖₂``.

    Returns
    -------
    dict
        ``verified`` (bool) and, per block, the extreme eigenvalue relative to the norm
        (``positivity``: smallest / norm, > margin; ``derivative``: largest / norm, <
        −margin).
    """
    out, ok = {}, True
    for name, block in blocks.items():
        values = np.linalg.eigvalsh(block)
        norm = float(np.max(np.abs(values))) if values.size else 0.0
        if not (np.all(np.isfinite(values)) and norm > 0):
            out[name], ok = None, False
            continue
        if name.startswith("derivative"):
            relative = float(values[-1] / norm)
            ok &= relative < -margin
        else:
            relative = float(values[0] / norm)
            ok &= relative > margin
        out[name] = relative
    return {"verified": bool(ok), "relative_extreme_eigenvalues": out}


# --- one SDP, compiled once per system and order -----------------------------------------

class _Problem:
    """The SDP of one scaled system and order, with h as a cvxpy Parameter."""

    def __init__(self, scaled: _Scaled, order: int):
        import cvxpy as cp
        self.scaled, self.order = scaled, order
        st = _Structure(scaled.a, scaled.ad, order, scaled.invariant)
        self.structure = st
        n = st.n
        self.p = cp.Variable((st.xi_size, st.xi_size), symmetric=True)
        self.s = cp.Variable((n, n), symmetric=True)
        self.r = cp.Variable((n, n), symmetric=True)
        self.y = cp.Variable((st.zeta_size, 1)) if scaled.invariant is not None else None
        self.y_xi = cp.Variable((st.xi_size, 1)) if scaled.invariant is not None else None
        self.h = cp.Parameter(nonneg=True, value=1.0)
        self.h_inv = cp.Parameter(nonneg=True, value=1.0)
        t = cp.Variable()
        positive, at_h, at_0 = _blocks(st, self.p, self.s, self.r, self.y, self.y_xi,
                                       self.h, self.h_inv)

        def sym(m):
            return (m + m.T) / 2
        constraints = [
            sym(positive) - t * np.eye(st.xi_size) >> 0,
            sym(self.s) - t * np.eye(n) >> 0,
            -sym(at_h) - t * np.eye(st.zeta_size + n) >> 0,
            -sym(at_0) - t * np.eye(st.zeta_size + n) >> 0,
            cp.trace(positive) + cp.trace(self.s) + cp.trace(self.r) <= 1,
        ]
        self.t = t
        self.problem = cp.Problem(cp.Maximize(t), constraints)

    def solve(self, h: float, solver: str) -> tuple[str, dict | None]:
        """``(status, matrices or None)`` at scaled delay h."""
        import cvxpy as cp
        self.h.value, self.h_inv.value = h, 1.0 / h
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": every solution is verified afterwards.
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=solver, **_SOLVER_OPTIONS.get(solver, {}))
        except (cp.error.SolverError, ArithmeticError, ValueError) as exc:
            return f"solver error: {str(exc).splitlines()[0] if str(exc) else exc}", None
        status = str(self.problem.status)
        if self.p.value is None or self.t.value is None:
            return status, None
        values = {"p": self.p.value, "s": self.s.value, "r": self.r.value}
        if self.y is not None:
            values["y"], values["y_xi"] = self.y.value, self.y_xi.value
        return status, values


# --- the bound ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Bound:
    """The result of :func:`certify_equation` at one order: a frozen record, JSON-ready by
    :meth:`to_dict`.

    ``verification`` and ``certificate`` are plain data, to be read, not changed (left out
    of the hash; ``certificate``, numpy arrays, also out of ``==``).

    Attributes
    ----------
    order : int
    bound : float or None
        The largest delay [s] whose certificate was verified: the system is exponentially
        stable for every constant delay in (0, bound]. 0.0 when the system is unstable
        without delay (``reason``); ``None`` when the method does not apply at this order,
        the solver failed, or no certificate verified although A + A_d is Hurwitz (a
        numerical failure; ``reason`` says which).
    verified : bool
        Whether ``bound`` carries a verified certificate.
    status : str or None
        The solver's status at the certified delay.
    solver : str or None
    seconds : float
        Time of this order's search (compilation included).
    solves : int
        SDPs solved.
    verification : dict or None
        :func:`verify`'s result for the certificate at ``bound``.
    reason : str or None
        Why there is no positive bound, or that the search hit its cap.
    certificate : dict or None
        The verified certificate at ``bound``: ``p``, ``s``, ``r`` (and ``y``, ``y_xi``
        with an invariant) of the scaled system ``x = diag(state_scale)·x̃``,
        ``t = time_scale·t̃``, at ``scaled_delay`` = bound/time_scale (numpy arrays; check
        it again with :func:`lmi_blocks` and :func:`verify` on that scaled system,
        :func:`scaled_system`).
    lifted_from : int or None
        The lower order whose certificate, lifted to this order (:func:`lift`) and verified
        again, is the one at ``bound`` (the solver found none better).
    """

    order: int
    bound: float | None
    verified: bool
    status: str | None
    solver: str | None
    seconds: float
    solves: int
    verification: dict | None = field(hash=False)
    reason: str | None
    certificate: dict | None = field(hash=False, compare=False)
    lifted_from: int | None

    def to_dict(self) -> dict:
        """The record as a plain dict, a deep copy: the keys are the attributes, in their
        order, the certificate's matrices as nested lists (JSON-ready)."""
        out = asdict(replace(self, certificate=None))
        if self.certificate is not None:
            out["certificate"] = {key: value.tolist() if isinstance(value, np.ndarray)
                                  else value for key, value in self.certificate.items()}
        return out


def _feasible(problem: _Problem, equation: DelayEquation, h: float, solvers):
    """Solve at scaled h; ``(verified, status, solver, verification, values)``."""
    last = ("not solved", None, None, None)
    for solver in solvers:
        status, values = problem.solve(h, solver)
        if values is None or not status.startswith("optimal"):
            last = (status, solver, None, values)
            continue  # the solver failed: the next one may not
        if problem.t.value <= 0:  # the solver's answer: no certificate at this h
            return False, status, solver, None, values
        blocks = lmi_blocks(_scaled_equation(problem.scaled), h, problem.order, **values)
        check = verify(blocks)
        if check["verified"]:
            return True, status, solver, check, values
        last = (status, solver, check, values)
    return (False, *last)


def _certificate(scaled: _Scaled, h: float, values: dict) -> dict:
    """The certificate as found: the matrices of the scaled system, and its scalings."""
    return {"scaled_delay": h, "time_scale": scaled.time_scale,
            "state_scale": scaled.state_scale.copy(),
            **{key: np.array(value) for key, value in values.items()}}


def lift(certificate: dict, order: int, n: int) -> dict:
    """A certificate of a lower order as one of ``order`` (the hierarchy is nested).

    P, y and y_ξ are padded with zeros for the new ω blocks (appended at the ends of ξ and
    ζ), S and R kept. Then the positivity block gains the diagonal block ``(2N + 1)S/h ≻ 0``,
    and V̇'s LMI gains only ``−(2N + 1)Γ_NᵀRΓ_N`` (the Bessel–Legendre term of the new
    order), which is ⪯ 0 and negative on the new ω block (its coefficient in Γ_N is
    nonzero): every block stays definite, so a certificate of order N − 1 at h is one of
    order N at h, and the bounds cannot fall with N. The padded matrices are verified
    again by the caller, in floating point.
    """
    def pad(m, rows, cols):
        out = np.zeros((rows, cols))
        out[:m.shape[0], :m.shape[1]] = m
        return out
    xi, zeta = n * (order + 1), n * (order + 2)
    out = {"p": pad(np.asarray(certificate["p"]), xi, xi),
           "s": np.array(certificate["s"]), "r": np.array(certificate["r"])}
    if certificate.get("y") is not None:
        out["y"] = pad(np.asarray(certificate["y"]).reshape(-1, 1), zeta, 1)
        out["y_xi"] = pad(np.asarray(certificate["y_xi"]).reshape(-1, 1), xi, 1)
    return out


def _scaled_equation(scaled: _Scaled) -> DelayEquation:
    return DelayEquation(scaled.a, scaled.ad, invariant=scaled.invariant)


def scaled_system(equation: DelayEquation) -> DelayEquation:
    """The exactly scaled equation a :class:`Bound`'s ``certificate`` belongs to."""
    return _scaled_equation(_Scaled.of(equation))


def _stable_without_delay(equation: DelayEquation) -> tuple[bool, str | None]:
    """A + A_d Hurwitz (for an invariant: apart from its one eigenvalue 0)."""
    values = np.linalg.eigvals(equation.a + equation.ad)
    # Relative to the matrices: an absolute 1 would call A = −1e-14 "not Hurwitz".
    scale = np.linalg.norm(equation.a, 2) + np.linalg.norm(equation.ad, 2)
    if equation.invariant is not None:
        values = np.delete(values, int(np.argmin(np.abs(values))))
    worst = float(np.max(values.real)) if values.size else -math.inf
    if worst < -1e3 * np.finfo(float).eps * scale:
        return True, None
    return False, (f"unstable without delay: A + A_d has an eigenvalue with real part "
                   f"{worst:.6g} >= 0 (no functional can certify any delay)")


def certify_equation(equation: DelayEquation, order: int, rtol: float = 1e-4,
                     solvers=SOLVERS, start: float | None = None,
                     below: Bound | None = None) -> Bound:
    """The largest verified Bessel–Legendre bound of one order, by bisection.

    The scaled delay starts at 1/8 (or at ``start`` [s], e.g. a lower order's bound, then
    grown by 2 %, 10 %, 50 % and doubling) and is doubled (or halved) until the verified
    certificates are bracketed, within [2⁻³⁰, 2¹²] (scaled units), then bisected until the
    bracket is narrower than ``rtol`` times its lower end. Feasibility is an interval in h
    (module docstring), so the bracket holds the boundary of the verified certificates.

    ``below``: a lower order's result of the same equation. Its certificate, lifted to this
    order (:func:`lift`) and verified again, is a certificate here at its delay: the search
    starts from it, so this order's bound is never below that one even where the solver
    fails near it (``lifted_from`` in the result says when the bound is the lifted one).
    """
    from workbench.core.extras import require
    require("certify", "a certified delay bound")
    if not (isinstance(order, int | np.integer) and 0 <= order <= MAX_ORDER):
        raise ValueError(f"order must be an integer in [0, {MAX_ORDER}] (got {order!r})")
    if not (isinstance(rtol, float | int) and 1e-8 <= rtol <= 0.5):
        raise ValueError(f"rtol must be in [1e-08, 0.5] (got {rtol!r})")
    clock = time.perf_counter()

    def result(bound, reason, status=None, solver=None, verification=None, solves=0,
               certificate=None):
        return Bound(order=int(order), bound=bound,
                     verified=bool(verification and verification["verified"]),
                     status=status, solver=solver, seconds=time.perf_counter() - clock,
                     solves=solves, verification=verification, reason=reason,
                     certificate=certificate,
                     lifted_from=(int(below.order) if floor is not None and certificate
                                  is not None and certificate["scaled_delay"] == floor[0]
                                  and np.array_equal(certificate["p"], floor[4]["p"])
                                  else None))

    floor = None  # a lower order's certificate, lifted and verified (see below)

    if equation.invariant is not None and order == 0:
        return result(None, "order 0 (Jensen) has no ∫x in its vector, so the hyperplane "
                      "c = 0 that excludes the spurious mode s = 0 cannot be imposed: "
                      "infeasible for every delay; use order >= 1")
    stable, why = _stable_without_delay(equation)
    if not stable:
        return result(0.0, why)
    scaled = _Scaled.of(equation)
    problem = _Problem(scaled, order)
    solves = 0

    failures = 0  # solves with no answer at all (solver error, or no optimal status)

    def attempt(h):
        nonlocal solves, failures
        solves += 1
        found = _feasible(problem, equation, h, solvers)
        if not found[0] and found[3] is None and not str(found[1]).startswith("optimal"):
            failures += 1
        return found

    # A lower order's certificate, lifted: verified here, it is this order's floor.
    if below is not None and below.certificate is not None and below.verified:
        cert = below.certificate
        values = lift(cert, order, equation.n)
        check = verify(lmi_blocks(_scaled_equation(scaled), cert["scaled_delay"], order,
                                  **values))
        if check["verified"]:
            floor = (float(cert["scaled_delay"]), below.status, below.solver, check,
                     values)

    h = 0.125
    growth = []
    if start is not None and math.isfinite(start) and start > 0:
        h = min(max(start / scaled.time_scale, 2.0 ** -_LOW), 2.0 ** _HIGH)
        growth = list(_GROWTH_FROM_START)
    best = None  # (h, status, solver, verification)
    failed_at = None
    found = attempt(h)
    if not found[0] and floor is not None:
        # The solver fails where the lifted certificate holds: search up from that one
        # (or bisect between it and the failed h above it).
        if floor[0] < h:
            best, failed_at = floor, h
        else:
            h, found = floor[0], (True, *floor[1:])
    if best is not None:
        pass
    elif found[0]:
        best = (h, *found[1:5])
        while found[0]:
            if h >= 2.0 ** _HIGH:
                return result(h * scaled.time_scale,
                              f"certified up to the search cap {h * scaled.time_scale:.6g} s "
                              "(the system may be stable for every delay)",
                              best[1], best[2], best[3], solves,
                              _certificate(scaled, best[0], best[4]))
            h = min(h * (growth.pop(0) if growth else 2.0), 2.0 ** _HIGH)
            found = attempt(h)
            if found[0]:
                best = (h, *found[1:5])
        failed_at = h
    else:
        failed_at = h
        while not found[0]:
            h /= 2
            if h < 2.0 ** -_LOW:
                if failures == solves:  # not one SDP solved: no statement on the system
                    return result(None, f"solver failed: no SDP of the {solves} tried was "
                                  f"solved (last status {found[1]})", found[1], found[2],
                                  None, solves)
                # A + A_d is Hurwitz, so in exact arithmetic the LMI is feasible for
                # small h: a numerical failure (margins at rounding level), not a proof
                # of anything — None, not the 0.0 of a system unstable without delay.
                return result(None, f"numerical failure: no verified certificate down to "
                              f"{h * scaled.time_scale:.3g} s although A + A_d is Hurwitz "
                              f"(last status {found[1]}, the solver's margins at rounding "
                              "level; a higher order may succeed)",
                              found[1], found[2], found[3], solves)
            found = attempt(h)
        best = (h, *found[1:5])
    lo, hi = best[0], failed_at
    while hi - lo > rtol * lo:
        mid = (lo + hi) / 2
        found = attempt(mid)
        if found[0]:
            lo, best = mid, (mid, *found[1:5])
        else:
            hi = mid
    return result(best[0] * scaled.time_scale, None, best[1], best[2], best[3], solves,
                  _certificate(scaled, best[0], best[4]))


def certified_bound(a, ad, order: int | None = None, orders=None, rtol: float = 1e-4,
                    solvers=SOLVERS) -> dict:
    """The certified delay bound of ``ẋ = A x + A_d x(t − τ)``, with the exact margin.

    ``order=N`` runs that order alone; ``orders`` (default ``range(0, 3)``) several. The
    ``bound`` is the largest over the orders (each one is a proof).

    Returns
    -------
    dict
        A summary of the typed per-order results: ``bound`` [s], ``order`` (the one that
        gave it), ``verified``, ``reason``, ``orders`` ({N: :class:`Bound`}: JSON with
        each ``Bound.to_dict()``), ``exact_margin``
        (:func:`~workbench.lti.spectral_roots.axis_crossings`) and its ``exact_reason``.
    """
    equation = DelayEquation(a, ad)
    orders = [order] if order is not None else list(range(0, 3) if orders is None
                                                    else orders)
    per = _per_order(equation, orders, rtol, solvers)
    exact = axis_crossings(equation.a, equation.ad)
    return {**_best(per), "orders": per, "exact_margin": exact["delay_margin"],
            "exact_reason": exact["reason"]}


def _per_order(equation: DelayEquation, orders, rtol, solvers) -> dict[int, Bound]:
    """Each order's bound, ascending, each search started at the best bound so far and
    from its certificate lifted to the order (so the bounds do not fall with N)."""
    per, start, below = {}, None, None
    for n in sorted({int(n) for n in orders}):
        per[n] = certify_equation(equation, n, rtol, solvers, start, below)
        if per[n].bound and (start is None or per[n].bound >= start):
            start = per[n].bound
            below = per[n] if per[n].certificate is not None else below
    return per


def _best(per: dict[int, Bound]) -> dict:
    found = [b for b in per.values() if b.bound is not None]
    if not found:
        reasons = "; ".join(f"order {n}: {b.reason}" for n, b in per.items())
        return {"bound": None, "order": None, "verified": False, "reason": reasons}
    top = max(found, key=lambda b: (b.bound, -b.order))
    return {"bound": top.bound, "order": top.order, "verified": top.verified,
            "reason": top.reason}


def certify_loop(loop: LinearLoop, orders=range(0, 3), rtol: float = 1e-4,
                 solvers=SOLVERS) -> dict:
    """Certified delay bounds of a linearised loop (τ: actuator delay and window alike).

    Without the window (k_I = 0) the loop is the standard form ``ẋ = A x + bK x(t − τ)``;
    with it, the augmented equation of :func:`~workbench.lti.spectral_roots.delay_equation`
    on its hyperplane c = 0 (module docstring). ``exact_margin`` is
    :func:`~workbench.lti.margins.delay_margin` (crossing method).

    Returns
    -------
    dict
        A summary of the typed per-order results: ``bound``, ``order``, ``verified``,
        ``reason``, ``form``, ``orders`` ({N: :class:`Bound`}: JSON with each
        ``Bound.to_dict()``), ``exact_margin``, ``exact_reason``, ``ratio`` (bound / exact
        margin, or None). :func:`workbench.lti.loop_analysis.certify` types it.
    """
    from workbench.lti.margins import delay_margin
    exact = delay_margin(loop)
    margin, margin_reason = exact.delay_margin, exact.reason
    if loop.is_passive:
        return {"bound": None, "order": None, "verified": False, "orders": {},
                "reason": "passive: no feedback, so the delay does not enter the loop",
                "form": None, "exact_margin": margin, "exact_reason": margin_reason,
                "ratio": None}
    equation = delay_equation(loop)
    form = ("standard: x' = A x + bK x(t - tau)" if equation.invariant is None else
            "augmented (x, w = window integral of u), on the hyperplane c = 0 that "
            "excludes the spurious mode s = 0 (Finsler multiplier)")
    per = _per_order(equation, orders, rtol, solvers)
    best = _best(per)
    ratio = (best["bound"] / margin if best["bound"] is not None and margin else None)
    return {**best, "form": form, "orders": per, "exact_margin": margin,
            "exact_reason": margin_reason, "ratio": ratio}
