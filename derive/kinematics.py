"""Slip kinematics (1)-(4) and the body-frame target kinematics (12).

The only thing typed in is the perturbed constraint (4): the slip velocity of
each wheel is the difference between the velocity of its contact point along
the heading and r*phi', and the lateral slip is the velocity of M across the
heading. Everything else, (1)-(3) and h, chi of (12), is solved or
differentiated from it here.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from derive import symbols as S


def constraint_matrix() -> tuple[sp.Matrix, sp.Matrix]:
    """The perturbed nonholonomic constraints (4) as A(q) q' = slip.

    Returns A (3x5) and the slip vector [gamma_R', gamma_L', eta'].
    The contact point of the right wheel sits at -b along the body Y axis, so
    its forward velocity is (x' cos + y' sin) + b theta'; the left one at +b.
    """
    cth, sth = sp.cos(S.theta), sp.sin(S.theta)
    A = sp.Matrix(
        [
            [cth, sth, S.b, -S.r, 0],
            [cth, sth, -S.b, 0, -S.r],
            [-sth, cth, 0, 0, 0],
        ]
    )
    return A, S.slip_t


@dataclass(frozen=True)
class SlipKinematics:
    """q' = S(theta) v + Sigma(theta) slip, solved from (4).

    `S` spans the motions the wheels produce without slip and `Sigma` carries
    the slip; both are expressed in the plain symbol `theta` (no time).
    """

    S: sp.Matrix  # 5x2
    Sigma: sp.Matrix  # 5x3
    forward_speed: sp.Expr  # vartheta of (1)
    yaw_rate: sp.Expr  # omega of (2)
    lateral_speed: sp.Expr  # eta' (body Y component of M's velocity)


def _plain(expr: sp.Expr) -> sp.Expr:
    """Replace theta(t) by the plain symbol theta."""
    return expr.subs(S.theta, S.th)


def solve_slip_kinematics() -> SlipKinematics:
    """Solve (4) for the platform velocities and read off (1), (2) and (3)."""
    A, _ = constraint_matrix()
    A = A.applyfunc(_plain)
    A_platform, A_wheels = A[:, :3], A[:, 3:]
    # A_platform [x', y', theta']^T = slip - A_wheels v
    platform_inv = A_platform.inv(method="ADJ").applyfunc(sp.trigsimp)
    S_platform = (-platform_inv * A_wheels).applyfunc(sp.trigsimp)
    Sigma_platform = platform_inv
    S_full = S_platform.col_join(sp.eye(2))
    Sigma_full = Sigma_platform.col_join(sp.zeros(2, 3))

    qdot = S_full * S.v + Sigma_full * S.slip
    cth, sth = sp.cos(S.th), sp.sin(S.th)
    forward = sp.trigsimp(sp.expand(cth * qdot[0] + sth * qdot[1]))
    lateral = sp.trigsimp(sp.expand(-sth * qdot[0] + cth * qdot[1]))
    yaw = sp.expand(qdot[2])
    return SlipKinematics(S_full, Sigma_full, forward, yaw, lateral)


@dataclass(frozen=True)
class TargetKinematics:
    """zeta' = h v + R(theta) p_D' + chi, the body-frame form (12)."""

    h: sp.Matrix  # 2x2, depends on zeta, r, b
    chi: sp.Matrix  # 2x1, the slip part
    rotation: sp.Matrix  # R(theta)


def derive_target_kinematics(kin: SlipKinematics) -> TargetKinematics:
    """Differentiate zeta = R(theta)(p_D - p_M) of (11) along the slip kinematics.

    The result is re-expressed in zeta itself, which is what the controller
    measures, by substituting p_D - p_M = R(theta)^T zeta.
    """
    R = S.rotation_world_to_body(S.theta)
    rel = sp.Matrix([S.x_D - S.x_M, S.y_D - S.y_M])
    zeta_dot = (R * rel).diff(S.t)

    qdot_plain = kin.S * S.v + kin.Sigma * S.slip
    zeta = sp.Matrix([S.zeta_1, S.zeta_2])
    rel_in_zeta = S.rotation_world_to_body(S.th).T * zeta
    subs = {
        S.x_M.diff(S.t): qdot_plain[0],
        S.y_M.diff(S.t): qdot_plain[1],
        S.theta.diff(S.t): qdot_plain[2],
        S.x_D.diff(S.t): S.xd_D,
        S.y_D.diff(S.t): S.yd_D,
    }
    zeta_dot = zeta_dot.subs(subs)
    zeta_dot = zeta_dot.subs({S.x_D: S.x_M + rel_in_zeta[0], S.y_D: S.y_M + rel_in_zeta[1]})
    zeta_dot = zeta_dot.applyfunc(lambda e: sp.trigsimp(sp.expand(_plain(e))))

    h = zeta_dot.jacobian(S.v)
    ref_part = zeta_dot.jacobian(sp.Matrix([S.xd_D, S.yd_D]))
    chi = (zeta_dot - h * S.v - ref_part * sp.Matrix([S.xd_D, S.yd_D])).applyfunc(sp.expand)
    return TargetKinematics(h.applyfunc(sp.factor), chi, ref_part)
