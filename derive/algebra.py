"""Targeted simplification used instead of a blanket simplify().

Every trigonometric expression of the derivation is a polynomial in sin(angle)
and cos(angle). Reducing it modulo sin^2 + cos^2 = 1 gives a normal form in
which a rotation-invariant quantity visibly loses its angle: cheap, exact and
predictable, unlike trigsimp on large sums.
"""
from __future__ import annotations

import sympy as sp


def reduce_pythagoras(expr: sp.Expr, angle: sp.Expr) -> sp.Expr:
    """Expand `expr` and rewrite every sin(angle)**k, k >= 2, with sin^2 = 1 - cos^2.

    A quotient is reduced in its numerator and denominator separately.
    """
    expr = sp.sympify(expr)
    num, den = sp.fraction(sp.together(expr)) if _has_angle_in_denominator(expr, angle) else (expr, 1)
    if den != 1:
        return sp.cancel(_reduce_polynomial(num, angle) / _reduce_polynomial(den, angle))
    return _reduce_polynomial(expr, angle)


def _has_angle_in_denominator(expr: sp.Expr, angle: sp.Expr) -> bool:
    return any(
        p.exp.is_negative and p.base.has(angle) for p in expr.atoms(sp.Pow)
    )


def _reduce_polynomial(expr: sp.Expr, angle: sp.Expr) -> sp.Expr:
    s, c = sp.Dummy("s"), sp.Dummy("c")
    e = sp.expand(sp.sympify(expr).subs({sp.sin(angle): s, sp.cos(angle): c}))
    if not e.has(s):
        return e.subs(c, sp.cos(angle))
    poly = sp.Poly(e, s)
    out = sp.Integer(0)
    for (k,), coeff in poly.terms():
        out += coeff * (1 - c**2) ** (k // 2) * s ** (k % 2)
    out = sp.expand(out)
    return out.subs({s: sp.sin(angle), c: sp.cos(angle)})
