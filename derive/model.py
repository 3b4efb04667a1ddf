"""The whole symbolic model of the slipping WMR, in one object.

`derive_model()` runs the derivation (kinematics, Euler-Lagrange, reduction)
and assembles the plant right-hand side. Parameters stay symbolic: numbers
enter only when the numeric stage emits code for a parameter file.
"""
from __future__ import annotations

import functools

import time
from dataclasses import dataclass, field

import sympy as sp

from derive import symbols as S
from derive.kinematics import (
    SlipKinematics,
    TargetKinematics,
    derive_target_kinematics,
    solve_slip_kinematics,
)
from derive.lagrange import FullDynamics, ReducedDynamics, euler_lagrange, payload_kinetic_energy, reduce_dynamics


@dataclass(frozen=True)
class DerivedModel:
    """Everything the numeric stage and the report need, symbolic in the parameters."""

    kinematics: SlipKinematics
    target: TargetKinematics
    full: FullDynamics
    reduced: ReducedDynamics
    M_inv: sp.Matrix
    xdot: sp.Matrix  # plant right-hand side in x = [x_M, y_M, theta, v_R, v_L]
    eigenvalues: tuple[sp.Expr, sp.Expr]  # of M: along [1, -1] and along [1, 1]
    # The payload's share of (5) (issue 15): Delta M, Delta B(v), Delta tau_slip, linear in m_p, I_p.
    payload: ReducedDynamics | None = None
    seconds: dict[str, float] = field(default_factory=dict, compare=False)


# Symbols of the plant's inputs in the order of the emitted functions.
X = sp.Matrix([sp.Symbol("x_M", real=True), sp.Symbol("y_M", real=True), S.th, S.v_R, S.v_L])
TAU_DIST = sp.Matrix(sp.symbols("taudist_R taudist_L", real=True))


@functools.lru_cache(maxsize=1)
def derive_model() -> DerivedModel:
    """Run the derivation and time each stage (the times are reported, not emitted). It has no numbers
    in it, so a process that generates several robots (a test run, a sweep of tables) derives once."""
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    kin = solve_slip_kinematics()
    seconds["slip kinematics (1)-(4)"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    target = derive_target_kinematics(kin)
    seconds["target kinematics (12)"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    full = euler_lagrange()
    reduced = reduce_dynamics(full, kin)
    seconds["Euler-Lagrange and reduction (5)"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    M = reduced.M
    det = sp.factor(M.det())
    M_inv = (M.adjugate() / det).applyfunc(sp.factor)
    v_dot = M_inv * (S.tau - reduced.B * S.v - reduced.tau_slip - TAU_DIST)
    pose_dot = kin.S[:3, :] * S.v + kin.Sigma[:3, :] * S.slip
    xdot = pose_dot.col_join(v_dot)
    # M has equal diagonal entries, so its eigenvectors are [1, 1] and [1, -1].
    lam_plus = sp.factor(M[0, 0] + M[0, 1])
    lam_minus = sp.factor(M[0, 0] - M[0, 1])
    eig = (lam_minus, lam_plus)
    seconds["plant right-hand side"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    payload = reduce_dynamics(euler_lagrange(payload_kinetic_energy()), kin)
    seconds["payload's share of (5)"] = time.perf_counter() - t0
    return DerivedModel(kin, target, full, reduced, M_inv, xdot, eig, payload, seconds)
