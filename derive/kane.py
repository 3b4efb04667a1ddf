"""An independent second route to (5): Kane's method in sympy.physics.mechanics.

It shares nothing with `derive.lagrange` but the parameter symbols: bodies,
frames and the slip constraints are built from scratch on
sympy.physics.mechanics objects, the constraint (4) is stated on the contact
points (the velocity of each contact point along the heading, minus r phi',
is the wheel's longitudinal slip; M's velocity across the heading is the
lateral slip), and Kane's equations are formed with phi_R', phi_L' as the
independent speeds. The tests compare its M, B v and tau_slip with the
Euler-Lagrange result.
"""
from __future__ import annotations

import sympy as sp
from sympy.physics import mechanics as me

from derive import symbols as S
from derive.algebra import reduce_pythagoras


def kane_reduced_equations() -> tuple[sp.Matrix, sp.Matrix]:
    """Return (mass matrix, forcing) of Kane's equations in u = [phi_R', phi_L'].

    The equations read mass * [phi_R'', phi_L'']^T = forcing, where forcing holds
    tau, the velocity-product terms and the slip terms, expressed in the plain
    symbols of `derive.symbols` (theta, v_R, v_L, slip, slip_rate).
    """
    x, y, th, pR, pL = me.dynamicsymbols("x y th pR pL")
    ux, uy, uth, uR, uL = me.dynamicsymbols("ux uy uth uR uL")
    gR, gL, eta = me.dynamicsymbols("gR gL eta")  # slip velocities, given in time
    t = me.dynamicsymbols._t

    N = me.ReferenceFrame("N")
    body = N.orientnew("body", "Axis", (th, N.z))  # x along the heading, y to the left
    wheel_R = body.orientnew("wheel_R", "Axis", (pR, body.y))
    wheel_L = body.orientnew("wheel_L", "Axis", (pL, body.y))

    O = me.Point("O")
    O.set_vel(N, 0)
    M_pt = O.locatenew("M", x * N.x + y * N.y)
    M_pt.set_vel(N, ux * N.x + uy * N.y)
    body.set_ang_vel(N, uth * N.z)
    wheel_R.set_ang_vel(body, uR * body.y)
    wheel_L.set_ang_vel(body, uL * body.y)

    G = M_pt.locatenew("G", S.a * body.x)
    G.v2pt_theory(M_pt, N, body)
    centre_R = M_pt.locatenew("centre_R", -S.b * body.y)
    centre_L = M_pt.locatenew("centre_L", S.b * body.y)
    centre_R.v2pt_theory(M_pt, N, body)
    centre_L.v2pt_theory(M_pt, N, body)
    contact_R = centre_R.locatenew("contact_R", -S.r * body.z)
    contact_L = centre_L.locatenew("contact_L", -S.r * body.z)
    contact_R.v2pt_theory(centre_R, N, wheel_R)
    contact_L.v2pt_theory(centre_L, N, wheel_L)

    # (4): contact point velocity along the heading is the longitudinal slip,
    # and the axle midpoint's velocity across the heading is the lateral slip.
    constraints = [
        contact_R.vel(N).dot(body.x) - gR,
        contact_L.vel(N).dot(body.x) - gL,
        M_pt.vel(N).dot(body.y) - eta,
    ]

    platform = me.RigidBody(
        "platform", G, body, S.m_c, (me.inertia(body, 0, 0, S.I_c), G)
    )
    wheels = [
        me.RigidBody(
            name,
            centre,
            frame,
            S.m_w,
            (me.inertia(frame, S.I_D, S.I_w, S.I_D), centre),
        )
        for name, centre, frame in (
            ("wR", centre_R, wheel_R),
            ("wL", centre_L, wheel_L),
        )
    ]
    # Each motor twists its wheel against the platform about the axle.
    loads = [
        (wheel_R, S.tau_R * body.y),
        (wheel_L, S.tau_L * body.y),
        (body, -(S.tau_R + S.tau_L) * body.y),
    ]

    kane = me.KanesMethod(
        N,
        q_ind=[x, y, th, pR, pL],
        u_ind=[uR, uL],
        u_dependent=[ux, uy, uth],
        kd_eqs=[x.diff(t) - ux, y.diff(t) - uy, th.diff(t) - uth, pR.diff(t) - uR, pL.diff(t) - uL],
        velocity_constraints=constraints,
    )
    fr, frstar = kane.kanes_equations([platform, *wheels], loads)
    # fr + frstar = 0; frstar = -M_k u' + rest. Write mass * u_ind' = forcing.
    u_ind_dot = sp.Matrix([uR.diff(t), uL.diff(t)])
    u_dep_dot = sp.Matrix([ux.diff(t), uy.diff(t), uth.diff(t)])

    # Dependent speeds and their rates from the constraints, kept symbolic in slip.
    dep_sol = _reduced_solution(constraints, [ux, uy, uth], th)
    cons_dot = [sp.diff(cn, t) for cn in constraints]

    kdd = kane.kindiffdict()
    cons_dot = [sp.sympify(cd).subs(kdd) for cd in cons_dot]
    dep_rate_sol = _reduced_solution(cons_dot, list(u_dep_dot), th)
    eqs = (fr + frstar).subs(kdd).subs(dep_rate_sol).subs(kdd).subs(dep_sol)
    to_plain = {
        uR.diff(t): S.vd_R,
        uL.diff(t): S.vd_L,
        gR.diff(t): S.sr_R,
        gL.diff(t): S.sr_L,
        eta.diff(t): S.sr_eta,
    }
    eqs = eqs.subs(to_plain)
    eqs = eqs.subs({uR: S.v_R, uL: S.v_L, gR: S.s_R, gL: S.s_L, eta: S.s_eta, th: S.th})
    # The wheel inertia is written in the spinning wheel frames: collapse their
    # angles too (I_D is the same about every diameter, so they must cancel).
    for angle in (S.th, pR, pL):
        eqs = eqs.applyfunc(lambda e, ang=angle: reduce_pythagoras(e, ang))
    mass = -eqs.jacobian(S.v_dot)
    forcing = (eqs + mass * S.v_dot).applyfunc(sp.expand)
    return mass, forcing


def _reduced_solution(equations: list, unknowns: list, angle: sp.Expr) -> dict:
    """Solve linear equations for `unknowns`, with sin^2 + cos^2 collapsed."""
    A, rhs = sp.linear_eq_to_matrix([sp.expand(e) for e in equations], unknowns)
    sol = A.LUsolve(rhs)
    return {u: reduce_pythagoras(sol[i], angle) for i, u in enumerate(unknowns)}
