"""Symbols shared by the whole derivation.

Parameters carry their sign assumptions so that SymPy can decide sign
questions (positive definiteness of M, Property 1) without numbers.
"""
from __future__ import annotations

import sympy as sp
from sympy.physics.mechanics import dynamicsymbols

t = dynamicsymbols._t  # the time symbol that dynamicsymbols depend on

# Table 1 of the paper (m_6 in the printed table is the platform mass m_c).
# The offset a of G ahead of M may be negative (G behind the axle); the rest are
# positive physical quantities.
m_c, I_c, c, m_w, I_w, I_D, b, r = sp.symbols("m_c I_c c m_w I_w I_D b r", positive=True)
a = sp.Symbol("a", real=True)
PARAMETERS: tuple[sp.Symbol, ...] = (m_c, I_c, a, c, m_w, I_w, I_D, b, r)
PARAMETER_NAMES: tuple[str, ...] = tuple(s.name for s in PARAMETERS)

# A payload (issue 15): mass m_p and inertia I_p about its own centre of mass, which sits
# d_x ahead of G and d_y to the left of it (body axes). Run-time inputs of the plant, 0 = none.
m_p, I_p = sp.symbols("m_p I_p", nonnegative=True)
d_x, d_y = sp.symbols("d_x d_y", real=True)
PAYLOAD: tuple[sp.Symbol, ...] = (m_p, I_p, d_x, d_y)

# Generalized coordinates q = [x_M, y_M, theta, phi_R, phi_L] as functions of time.
x_M, y_M, theta, phi_R, phi_L = dynamicsymbols("x_M y_M theta phi_R phi_L")
q = sp.Matrix([x_M, y_M, theta, phi_R, phi_L])
qd = q.diff(t)
qdd = qd.diff(t)

# Slip velocities of (1)-(4), given functions of time: [gamma_R', gamma_L', eta'].
gdot_R, gdot_L, etadot = dynamicsymbols("gammadot_R gammadot_L etadot")
slip_t = sp.Matrix([gdot_R, gdot_L, etadot])

# Wheel torques.
tau_R, tau_L = sp.symbols("tau_R tau_L", real=True)
tau = sp.Matrix([tau_R, tau_L])

# Plain (time-free) symbols used once the derivation is reduced to v = [phi_R', phi_L'].
th = sp.Symbol("theta", real=True)
v_R, v_L = sp.symbols("v_R v_L", real=True)  # phi_R', phi_L'
vd_R, vd_L = sp.symbols("vdot_R vdot_L", real=True)  # phi_R'', phi_L''
v = sp.Matrix([v_R, v_L])
v_dot = sp.Matrix([vd_R, vd_L])
s_R, s_L, s_eta = sp.symbols("gammadot_R gammadot_L etadot", real=True)
slip = sp.Matrix([s_R, s_L, s_eta])
sr_R, sr_L, sr_eta = sp.symbols("gammaddot_R gammaddot_L etaddot", real=True)
slip_rate = sp.Matrix([sr_R, sr_L, sr_eta])

# Target D and its body-frame coordinates zeta (11).
x_D, y_D = dynamicsymbols("x_D y_D")
zeta_1, zeta_2 = sp.symbols("zeta_1 zeta_2", real=True)
xd_D, yd_D = sp.symbols("xdot_D ydot_D", real=True)


def rotation_world_to_body(angle: sp.Expr) -> sp.Matrix:
    """R(theta) of (11): world-frame vector -> body frame M-XY."""
    return sp.Matrix([[sp.cos(angle), sp.sin(angle)], [-sp.sin(angle), sp.cos(angle)]])
