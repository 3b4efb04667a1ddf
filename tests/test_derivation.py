"""Proofs as tests: the symbolic properties of the derived model (Section 2)."""
from __future__ import annotations

import sympy as sp

from derive import symbols as S
from derive.kane import kane_reduced_equations
from derive.lagrange import projected_constraint_forces_vanish


def zero(m: sp.Matrix) -> bool:
    return m.applyfunc(sp.expand) == sp.zeros(*m.shape)


def test_M_is_constant_and_symmetric(derived):
    M = derived.reduced.M
    time_dependent = {S.th, S.v_R, S.v_L, *S.slip, *S.q}
    assert not (M.free_symbols & time_dependent)
    assert zero(M - M.T)


def test_M_is_positive_definite_for_all_positive_parameters(derived):
    M = derived.reduced.M
    for lam, vec in zip(derived.eigenvalues, (sp.Matrix([1, -1]), sp.Matrix([1, 1]))):
        assert zero(M * vec - lam * vec), "not an eigenpair"
        # SymPy decides the sign from the assumptions alone (a real, the rest positive).
        assert lam.is_positive is True
    assert sp.factor(M.det()).is_positive is True


def test_M_matches_textbook_closed_form(derived):
    m = S.m_c + 2 * S.m_w
    inertia = S.I_c + S.m_c * S.a**2 + 2 * S.m_w * S.b**2 + 2 * S.I_D
    m11 = S.r**2 * (m * S.b**2 + inertia) / (4 * S.b**2) + S.I_w
    m12 = S.r**2 * (m * S.b**2 - inertia) / (4 * S.b**2)
    assert zero(derived.reduced.M - sp.Matrix([[m11, m12], [m12, m11]]))


def test_B_matches_textbook_closed_form(derived):
    k = S.r**2 * S.m_c * S.a / (2 * S.b)
    theta_dot = S.r * (S.v_R - S.v_L) / (2 * S.b)
    assert zero(derived.reduced.B - sp.Matrix([[0, k * theta_dot], [-k * theta_dot, 0]]))


def test_property_2_Mdot_minus_2B_is_skew_symmetric(derived):
    # Mdot along a trajectory: differentiate M with every quantity a function of time.
    subs = {S.th: S.theta, S.v_R: S.phi_R.diff(S.t), S.v_L: S.phi_L.diff(S.t)}
    M_t = derived.reduced.M.subs(subs)
    B_t = derived.reduced.B.subs(subs)
    N = M_t.diff(S.t) - 2 * B_t
    assert zero(N + N.T)
    x = sp.Matrix(sp.symbols("x1 x2", real=True))
    assert sp.expand((x.T * N * x)[0]) == 0


def test_full_christoffel_structure_is_skew_and_reproduces_euler_lagrange(derived):
    full = derived.full
    N = full.Mbar.diff(S.t) - 2 * full.Cbar
    assert zero(N + N.T)
    remainder = full.euler_lagrange - full.Mbar * S.qdd
    assert zero(remainder - full.Cbar * S.qd)


def test_constraint_forces_drop_out_of_the_reduction(derived):
    assert projected_constraint_forces_vanish(derived.kinematics)


def test_tau_slip_vanishes_without_slip(derived):
    ts = derived.reduced.tau_slip
    assert ts.free_symbols & set(S.slip)  # slip is kept, not dropped
    no_slip = {**{s: 0 for s in S.slip}, **{s: 0 for s in S.slip_rate}}
    assert zero(ts.subs(no_slip))


def test_tau_slip_is_independent_of_heading_and_torque(derived):
    assert not (derived.reduced.tau_slip.free_symbols & {S.th, *S.tau, *S.v_dot})


def test_slip_kinematics_equal_paper_1_to_3(derived):
    kin = derived.kinematics
    paper_speed = S.r * (S.v_R + S.v_L) / 2 + (S.s_R + S.s_L) / 2  # (1)
    paper_yaw = S.r * (S.v_R - S.v_L) / (2 * S.b) + (S.s_R - S.s_L) / (2 * S.b)  # (2)
    assert sp.expand(kin.forward_speed - paper_speed) == 0
    assert sp.expand(kin.yaw_rate - paper_yaw) == 0
    assert sp.expand(kin.lateral_speed - S.s_eta) == 0
    # (3): the world-frame velocity of M.
    qdot = kin.S * S.v + kin.Sigma * S.slip
    c, s = sp.cos(S.th), sp.sin(S.th)
    assert sp.expand(qdot[0] - (paper_speed * c - S.s_eta * s)) == 0
    assert sp.expand(qdot[1] - (paper_speed * s + S.s_eta * c)) == 0
    assert sp.expand(qdot[2] - paper_yaw) == 0


def test_target_kinematics_equal_paper_12(derived):
    z1, z2, r, b = S.zeta_1, S.zeta_2, S.r, S.b
    h_paper = sp.Matrix(
        [[(z2 / b - 1) * r / 2, -(z2 / b + 1) * r / 2], [-z1 * r / (2 * b), z1 * r / (2 * b)]]
    )
    chi_paper = -sp.Matrix([(S.s_R + S.s_L) / 2, S.s_eta]) + (S.s_R - S.s_L) / (2 * b) * sp.Matrix([z2, -z1])
    assert zero(derived.target.h - h_paper)
    assert zero(derived.target.chi - chi_paper)
    assert zero(derived.target.rotation - S.rotation_world_to_body(S.th))


def test_det_h_has_the_opposite_sign_of_remark_2(derived):
    printed = S.zeta_1 * S.r**2 / (2 * S.b)
    det = sp.expand(derived.target.h.det())
    assert sp.expand(det + printed) == 0  # det(h) = -zeta_1 r^2 / (2b)
    assert sp.expand(det - printed) != 0


def test_kane_route_agrees_with_euler_lagrange(derived):
    mass, forcing = kane_reduced_equations()
    red = derived.reduced
    assert zero(mass - red.M)
    # Kane: mass v' = forcing; Euler-Lagrange: M v' = tau - B v - tau_slip.
    assert zero(forcing - (S.tau - red.B * S.v - red.tau_slip))


def test_plant_rhs_solves_equation_5(derived):
    from derive.model import TAU_DIST

    red = derived.reduced
    v_dot = derived.xdot[3:, :]
    residual = red.M * v_dot + red.B * S.v + red.tau_slip + TAU_DIST - S.tau
    assert zero(residual.applyfunc(sp.cancel))
