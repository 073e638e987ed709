"""Eq. 2 (state-space form) from Newton's second law (Eq. 1).

Run: ``python -m workbench.derivations.model``.
"""

from __future__ import annotations

import sympy as sp

from workbench.derivations.checks import Check, identity_verdict, main
from workbench.models import quarter_car as wb

__all__ = ["check_eq1a_transcription", "check_eq2", "checks"]

_zdd_s, _zdd_u = sp.symbols("zddot_s zddot_u")


def _accelerations(residuals) -> tuple[sp.Expr, sp.Expr]:
    solution = sp.solve(list(residuals), [_zdd_s, _zdd_u], dict=True)[0]
    return solution[_zdd_s], solution[_zdd_u]


def check_eq2(plant: sp.Matrix | None = None) -> Check:
    """Eq. 2 against Eq. 1 solved for the accelerations (θ = 1/m_s)."""
    plant = wb.plant_rhs() if plant is None else plant
    zdd_s, zdd_u = _accelerations(wb.newton_residuals(_zdd_s, _zdd_u))
    plant = plant.subs(wb.theta, 1 / wb.m_s)
    rows = {"ẋ1 = x2": identity_verdict(plant[0] - wb.zdot_s),
            "ẋ2 (Eq. 2b)": identity_verdict(plant[1] - zdd_s),
            "ẋ3 = x4": identity_verdict(plant[2] - wb.zdot_u),
            "ẋ4 (Eq. 2d)": identity_verdict(plant[3] - zdd_u)}
    bad = [name for name, ok in rows.items() if not ok]
    claim = (r"\dot x_2 = \theta\,[f(z,t) + u(t-\tau)],\quad \dot x_4 = \tfrac{1}{m_u}"
             r"[f_{cs} + f_{ks} - f_{cu} - f_{ku} - u(t-\tau)]")
    if bad:
        return Check("eq2", ["1", "2"], claim, "fails", None,
                     f"Eq. 1 solved for z̈_s, z̈_u does not give {', '.join(bad)}: "
                     f"z̈_s = {sp.sstr(sp.simplify(zdd_s))}",
                     correct=sp.latex(sp.Eq(sp.Symbol(r"\ddot z_s"), sp.simplify(zdd_s))))
    return Check("eq2", ["1", "2"], claim, "holds", None,
                 "Eq. 1a (spring on z_s − z_u, the transcription's ż_s being a typo) and "
                 "Eq. 1b solved for the accelerations give Eq. 2 term by term with "
                 "θ = 1/m_s; Eq. 2c of the transcription is garbled and not checked.")


def check_eq1a_transcription() -> Check:
    """Eq. 1a as transcribed, ``f_ks(ż_s − z_u)``, against Eq. 2b."""
    eq1a_printed = (wb.m_s * _zdd_s + wb.f_cs(wb.zdot_s - wb.zdot_u)
                    + wb.f_ks(wb.zdot_s - wb.z_u) - wb.u_delayed)
    zdd_s = sp.solve(eq1a_printed, _zdd_s)[0]
    ok = identity_verdict(zdd_s - wb.plant_rhs()[1].subs(wb.theta, 1 / wb.m_s))
    claim = r"m_s\ddot z_s + f_{cs}(\dot z_s-\dot z_u) + f_{ks}(\dot z_s - z_u) = u(t-\tau)"
    if ok:
        return Check("eq1a-transcription", ["1a"], claim, "holds", None,
                     "the printed Eq. 1a agrees with Eq. 2b")
    return Check("eq1a-transcription", ["1a"], claim, "fails", None,
                 "as transcribed, the spring acts on ż_s − z_u (a velocity minus a "
                 "displacement), which contradicts Eq. 2b and the physics; with "
                 "f_ks(z_s − z_u) Eq. 1a gives Eq. 2b (check eq2). Likely a transcription "
                 "artefact of the machine-read text, reported so that nobody implements it.",
                 correct=r"m_s\ddot z_s + f_{cs}(\dot z_s-\dot z_u) + f_{ks}(z_s - z_u) "
                         r"= u(t-\tau)")


def checks() -> list[Check]:
    """Every check of this group."""
    return [check_eq2(), check_eq1a_transcription()]


if __name__ == "__main__":
    main(checks())
