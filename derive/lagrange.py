"""Euler-Lagrange dynamics of the slipping WMR, reduced to v = [phi_R', phi_L'].

Route: kinetic energy T(q, q') -> Euler-Lagrange operator
d/dt dT/dq' - dT/dq = E tau + A^T lambda -> full mass matrix Mbar(q) and
Christoffel Coriolis matrix Cbar(q, q') -> projection onto the slip kinematics
q' = S v + Sigma slip. Premultiplying by S^T removes the multipliers
(A S = 0) and leaves (5) in the convention

    M v' + B(v) v + tau_slip(v, slip, slip_rate) = tau,

with B(v) = S^T (Mbar S' + Cbar(q, S v) S) taken at zero slip. That choice of
factorisation makes M' - 2B = (S'^T Mbar S - S^T Mbar S') + S^T(Mbar' - 2 Cbar)S
skew by construction (Property 2); the tests check it rather than trust it.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from derive import symbols as S
from derive.algebra import reduce_pythagoras
from derive.kinematics import SlipKinematics, constraint_matrix


def platform_and_wheel_positions() -> dict[str, sp.Matrix]:
    """Planar positions of the mass centres: G a distance a ahead of M, wheels at -/+ b."""
    heading = sp.Matrix([sp.cos(S.theta), sp.sin(S.theta)])
    left = sp.Matrix([-sp.sin(S.theta), sp.cos(S.theta)])
    p_M = sp.Matrix([S.x_M, S.y_M])
    return {
        "G": p_M + S.a * heading,
        "wheel_R": p_M - S.b * left,
        "wheel_L": p_M + S.b * left,
    }


def kinetic_energy() -> sp.Expr:
    """T of the platform (m_c at G, I_c about G) and both wheels (m_w, I_w about
    the axle, I_D about a diameter, which is the vertical axis for yaw)."""
    pos = platform_and_wheel_positions()
    thd = S.theta.diff(S.t)

    def translational(mass: sp.Symbol, p: sp.Matrix) -> sp.Expr:
        vel = p.diff(S.t)
        return sp.Rational(1, 2) * mass * (vel.T * vel)[0]

    T_platform = translational(S.m_c, pos["G"]) + sp.Rational(1, 2) * S.I_c * thd**2
    T_wheels = 0
    for name, phi in (("wheel_R", S.phi_R), ("wheel_L", S.phi_L)):
        T_wheels += translational(S.m_w, pos[name])
        T_wheels += sp.Rational(1, 2) * S.I_w * phi.diff(S.t) ** 2
        T_wheels += sp.Rational(1, 2) * S.I_D * thd**2
    return sp.expand(T_platform + T_wheels)


@dataclass(frozen=True)
class FullDynamics:
    """Mbar(q) q'' + Cbar(q, q') q' = E tau + A^T lambda in the five coordinates."""

    euler_lagrange: sp.Matrix  # d/dt dT/dq' - dT/dq
    Mbar: sp.Matrix
    Cbar: sp.Matrix
    E: sp.Matrix


def payload_position() -> sp.Matrix:
    """World position of a payload's centre of mass: d_x ahead of G and d_y to its left."""
    heading = sp.Matrix([sp.cos(S.theta), sp.sin(S.theta)])
    left = sp.Matrix([-sp.sin(S.theta), sp.cos(S.theta)])
    return platform_and_wheel_positions()["G"] + S.d_x * heading + S.d_y * left


def payload_kinetic_energy() -> sp.Expr:
    """T of a payload rigidly fixed to the platform (issue 15): m_p at payload_position(),
    I_p about its own centre of mass (the vertical axis). Added to kinetic_energy() it is the
    loaded robot; T is linear in the bodies, so its reduction is the payload's share of (5)."""
    vel = payload_position().diff(S.t)
    thd = S.theta.diff(S.t)
    return sp.expand(sp.Rational(1, 2) * S.m_p * (vel.T * vel)[0] + sp.Rational(1, 2) * S.I_p * thd**2)


def euler_lagrange(T: sp.Expr | None = None) -> FullDynamics:
    """Form the Euler-Lagrange operator of T (default: the robot's kinetic_energy()) and split
    it into Mbar q'' + Cbar q'."""
    T = kinetic_energy() if T is None else T
    el = sp.Matrix(
        [sp.expand(T.diff(S.qd[i]).diff(S.t) - T.diff(S.q[i])) for i in range(5)]
    )
    Mbar = el.jacobian(S.qdd)
    Cbar = christoffel_coriolis(Mbar)
    E = sp.zeros(3, 2).col_join(sp.eye(2))
    return FullDynamics(el, Mbar, Cbar, E)


def christoffel_coriolis(Mbar: sp.Matrix) -> sp.Matrix:
    """Cbar_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) q_i'."""
    n = Mbar.shape[0]
    C = sp.zeros(n, n)
    for k in range(n):
        for j in range(n):
            C[k, j] = sp.expand(
                sum(
                    sp.Rational(1, 2)
                    * (
                        Mbar[k, j].diff(S.q[i])
                        + Mbar[k, i].diff(S.q[j])
                        - Mbar[i, j].diff(S.q[k])
                    )
                    * S.qd[i]
                    for i in range(n)
                )
            )
    return C


@dataclass(frozen=True)
class ReducedDynamics:
    """(5): M v' + B(v) v + tau_slip(v, slip, slip_rate) = tau."""

    M: sp.Matrix
    B: sp.Matrix
    tau_slip: sp.Matrix


def _to_plain(expr: sp.Expr, kin: SlipKinematics, slip_on: bool) -> sp.Expr:
    """Replace q(t) and its derivatives by the reduced, time-free symbols."""
    slip = S.slip if slip_on else sp.zeros(3, 1)
    slip_rate = S.slip_rate if slip_on else sp.zeros(3, 1)
    qdot = kin.S * S.v + kin.Sigma * slip
    theta_dot = qdot[2]
    # q'' = S v' + dS/dtheta theta' v + dSigma/dtheta theta' slip + Sigma slip'
    qddot = (
        kin.S * S.v_dot
        + kin.S.diff(S.th) * theta_dot * S.v
        + kin.Sigma.diff(S.th) * theta_dot * slip
        + kin.Sigma * slip_rate
    )
    subs = {S.qdd[i]: qddot[i] for i in range(5)}
    subs.update({S.qd[i]: qdot[i] for i in range(5)})
    subs.update({S.theta: S.th})
    # Second derivatives first, so that q' inside them is not replaced too early.
    out = expr.subs({k: v for k, v in subs.items() if k in set(S.qdd)})
    out = out.subs({k: v for k, v in subs.items() if k in set(S.qd)})
    return out.subs(S.theta, S.th)


def _trig_expand(expr: sp.Expr) -> sp.Expr:
    """Targeted clean-up: expand, then collapse sin^2 + cos^2 only."""
    return reduce_pythagoras(expr, S.th)


def reduce_dynamics(full: FullDynamics, kin: SlipKinematics) -> ReducedDynamics:
    """Project the full dynamics onto the slip kinematics and split off tau_slip."""
    St = kin.S.T
    M = (St * full.Mbar.applyfunc(lambda e: e.subs(S.theta, S.th)) * kin.S).applyfunc(
        _trig_expand
    )

    # B(v) at zero slip: S^T (Mbar dS/dtheta theta'_0 + Cbar(q, S v) S).
    qdot0 = kin.S * S.v
    Mbar_p = full.Mbar.subs(S.theta, S.th)
    Cbar_p = _to_plain(full.Cbar, kin, slip_on=False)
    S_dot0 = kin.S.diff(S.th) * qdot0[2]
    B = (St * (Mbar_p * S_dot0 + Cbar_p * kin.S)).applyfunc(_trig_expand)

    # The full projected left-hand side with slip, then tau_slip is the rest.
    lhs = St * _to_plain(full.euler_lagrange, kin, slip_on=True)
    lhs = lhs.applyfunc(_trig_expand)
    tau_slip = (lhs - M * S.v_dot - B * S.v).applyfunc(_trig_expand)
    return ReducedDynamics(M, B, tau_slip)


def projected_constraint_forces_vanish(kin: SlipKinematics) -> bool:
    """A S = 0, so S^T A^T lambda = 0: the multipliers drop out of (5)."""
    A, _ = constraint_matrix()
    prod = (A.subs(S.theta, S.th) * kin.S).applyfunc(_trig_expand)
    return prod == sp.zeros(3, 2)
