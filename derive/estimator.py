"""Two discrete EKFs at the sample period dt, derived symbolically (issue 14, item 2).

1. The slip-aware EKF, built on the slip kinematics (1)-(3) that `derive.kinematics`
   solves from (4), the same solution the plant uses.

   State xi = [x_M, y_M, theta, b, s, eta', a]:
     b    the yaw-rate offset of the gyro, omega_g = omega + b + noise, omega of (2);
     s    the mean longitudinal slip velocity (gamma_R' + gamma_L')/2 of (1), m/s;
     eta' the lateral slip velocity of (3), m/s;
     a    the rate of s, m/s^2.
   b and eta' are random walks, s an integrated random walk (s' = a, a a random walk): the
   slips of (31) change by up to 1 m/s^2, which a random walk on s can only follow with a lag
   or a noise that the estimate then carries (DECISIONS, "The slip's rate"). Input
   u = [dphi_R, dphi_L, omega_g]: the encoder angle increments over the sample (rad) and the
   gyro rate (rad/s).

   About b. The yaw rate (2) is r(phi_R' - phi_L')/(2b) + delta/b with the differential
   slip delta = (gamma_R' - gamma_L')/2. The heading is predicted by the gyro, which
   measures all of (2), so delta drops out of the prediction (checked below: f does not
   depend on it) and b is the gyro's offset from the true yaw rate. The offset between
   the gyro and the encoders' yaw rate r(dphi_R - dphi_L)/(2b dt) is b + delta/b:
   the gyro bias plus the differential-slip term. From the gyro and the encoders alone
   the two cannot be told apart; a heading fix (or position fixes while the robot
   moves, which observe the heading) is what separates them. That is why the filter
   carries the one offset that the heading fixes can see and no delta state.

   Prediction over one sample: theta+ = theta + (omega_g - b) dt; the translation is
   dt times the platform velocity of (3), with v = [dphi_R, dphi_L]/dt in (1) and the
   slips at mid-sample (s + a dt / 2), along the midpoint heading theta + (omega_g - b) dt / 2;
   s+ = s + a dt. The process noise of (s, a) is the integrated random walk's, exactly
   discretised: q_a^2 [[dt^3/3, dt^2/2], [dt^2/2, dt]], plus q_s^2 dt on s.

2. The generic constant-velocity EKF, state [x, y, theta, v, omega], no wheels and
   no slip: "the way robot_localization models a robot", the comparison of item 4.

Both: F = df/dxi and G = df/du by sympy's jacobian; P+ = F P F^T + Q; the updates by
an absolute fix [x_M, y_M] or [x_M, y_M, theta] (and, for the generic filter, the
twist [v, omega] from the encoders and the gyro), H = dh/dxi, the Kalman gain, and
the covariance by the Joseph form (I - KH) P (I - KH)^T + K R K^T, symmetrised by
mirroring its upper triangle; the heading innovation is wrapped to (-pi, pi].
"""
from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from derive import symbols as S
from derive.kinematics import SlipKinematics

dt = sp.Symbol("dt", positive=True)
x_M, y_M = sp.symbols("x_M y_M", real=True)

# Slip-aware state and inputs. eta' is the slip of (1)-(4) itself (S.s_eta).
b_omega, s_lon, a_lon = sp.symbols("b_omega s_lon a_lon", real=True)
XI = sp.Matrix([x_M, y_M, S.th, b_omega, s_lon, S.s_eta, a_lon])
dphi_R, dphi_L, omega_g = sp.symbols("dphi_R dphi_L omega_g", real=True)
U = sp.Matrix([dphi_R, dphi_L, omega_g])
# Noise inputs: encoder increment sigma (rad), gyro white-noise density (rad/s/sqrt(Hz)),
# random-walk densities of b (rad/s/sqrt(s)), s and eta' (m/s/sqrt(s)) and a (m/s^2/sqrt(s)).
sigma_enc, N_g, q_b, q_s, q_eta, q_a = sp.symbols("sigma_enc N_g q_b q_s q_eta q_a", positive=True)
Q_PARAMS = sp.Matrix([sigma_enc, N_g, q_b, q_s, q_eta, q_a])

# Generic constant-velocity state and its process-noise intensities per second
# (robot_localization's process_noise_covariance, multiplied by dt in its predict).
v_fwd, omega_cv = sp.symbols("v omega", real=True)
XI_CV = sp.Matrix([x_M, y_M, S.th, v_fwd, omega_cv])
qc_x, qc_y, qc_theta, qc_v, qc_omega = sp.symbols("qc_x qc_y qc_theta qc_v qc_omega", positive=True)
Q_PARAMS_CV = sp.Matrix([qc_x, qc_y, qc_theta, qc_v, qc_omega])

Z_POS = sp.Matrix(sp.symbols("z_x z_y", real=True))
Z_POSE = sp.Matrix(sp.symbols("z_x z_y z_theta", real=True))
Z_TWIST = sp.Matrix(sp.symbols("z_v z_omega", real=True))


def symmetric_symbols(name: str, n: int) -> sp.Matrix:
    """An n x n matrix of symbols with entry (j, i) the same symbol as (i, j), i <= j.

    The emitted functions therefore read the upper triangle of their P and R inputs.
    """
    return sp.Matrix(n, n, lambda i, j: sp.Symbol(f"{name}_{min(i, j)}_{max(i, j)}", real=True))


def mirror_upper(A: sp.Matrix) -> sp.Matrix:
    """The symmetric matrix with A's upper triangle: bitwise symmetric once evaluated."""
    return sp.Matrix(A.rows, A.cols, lambda i, j: A[min(i, j), max(i, j)])


def wrap_angle(d: sp.Expr) -> sp.Expr:
    """d - 2 pi k into (-pi, pi], k = ceil((d - pi) / (2 pi)): pi stays pi, -pi becomes pi."""
    return d - 2 * sp.pi * sp.ceiling((d - sp.pi) / (2 * sp.pi))


@dataclass(frozen=True)
class Measurement:
    """z = h(xi) + noise; `angles` lists the rows whose innovation is wrapped."""

    name: str
    z: sp.Matrix
    h: sp.Matrix
    angles: tuple[int, ...] = ()
    doc: str = ""


@dataclass(frozen=True)
class DiscreteEKF:
    """One discrete EKF: xi+ = f(xi, u), its Jacobians, Q and its measurements."""

    prefix: str
    state: sp.Matrix
    inputs: sp.Matrix | None
    q_params: sp.Matrix
    f: sp.Matrix
    F: sp.Matrix
    G: sp.Matrix | None
    Q: sp.Matrix
    measurements: tuple[Measurement, ...]
    notes: dict[str, sp.Expr] = field(default_factory=dict, compare=False)

    @property
    def n(self) -> int:
        return self.state.rows


def _fixes(state: sp.Matrix) -> tuple[Measurement, Measurement]:
    pos = Measurement("update_pos", Z_POS, state[:2, :], (), "absolute position fix z = [x_M, y_M]")
    pose = Measurement("update_pose", Z_POSE, state[:3, :], (2,), "absolute pose fix z = [x_M, y_M, theta]")
    return pos, pose


def slip_ekf(kin: SlipKinematics) -> DiscreteEKF:
    """The slip-aware EKF on the slip kinematics (1)-(3) solved from (4)."""
    # s and delta are defined from the wheel slips; solve the definitions for the slips.
    delta = sp.Symbol("delta_slip", real=True)
    sol = sp.solve(
        [sp.Eq(s_lon, (S.s_R + S.s_L) / 2), sp.Eq(delta, (S.s_R - S.s_L) / 2)], [S.s_R, S.s_L], dict=True
    )[0]
    slip = S.slip.subs(sol)  # [s + delta, s - delta, eta']
    v = sp.Matrix([dphi_R, dphi_L]) / dt  # the increments as r phi' dt in (1)-(2)

    theta_rate = omega_g - b_omega  # the gyro reads (2) plus its offset b
    theta_mid = S.th + theta_rate * dt / 2
    slip_mid = slip.subs(s_lon, s_lon + a_lon * dt / 2)  # the mean slip at mid-sample
    platform = (kin.S[:3, :] * v + kin.Sigma[:3, :] * slip_mid).subs(S.th, theta_mid)  # (3) with (1)-(2)
    translation = (platform[:2, :] * dt).applyfunc(sp.expand)
    if translation.has(delta):
        raise AssertionError("the translation of (3) should not depend on the differential slip")
    f = sp.Matrix(
        [
            x_M + translation[0],
            y_M + translation[1],
            S.th + theta_rate * dt,
            b_omega,
            s_lon + a_lon * dt,
            S.s_eta,
            a_lon,
        ]
    )
    F = f.jacobian(XI)
    G = f.jacobian(U)
    # Input noise: encoder quantisation per increment, the gyro's white noise averaged
    # over dt (density^2 / dt); random walks on b, s, eta' (density^2 dt); the integrated
    # random walk of (s, a), its white noise on a' of density q_a discretised exactly.
    Q_u = sp.diag(sigma_enc**2, sigma_enc**2, N_g**2 / dt)
    Q_rw = sp.diag(0, 0, 0, q_b**2 * dt, q_s**2 * dt, q_eta**2 * dt, 0)
    Q_rw[4, 4] += q_a**2 * dt**3 / 3
    Q_rw[4, 6] = Q_rw[6, 4] = q_a**2 * dt**2 / 2
    Q_rw[6, 6] = q_a**2 * dt
    Q = G * Q_u * G.T + Q_rw
    # The offset between the gyro (it reads (2) plus b) and the encoders' yaw rate (2)
    # without slip: b + delta/b, what the docstring says the two sensors cannot split.
    yaw_rate = sp.expand((kin.S[2, :] * v + kin.Sigma[2, :] * slip)[0])
    encoder_yaw = yaw_rate.subs(delta, 0)
    notes = {"yaw rate of (2)": yaw_rate, "gyro minus encoder yaw rate": sp.expand(yaw_rate + b_omega - encoder_yaw)}
    return DiscreteEKF("ekf", XI, U, Q_PARAMS, f, F, G, Q, _fixes(XI), notes)


def constant_velocity_ekf() -> DiscreteEKF:
    """The generic constant-velocity EKF of robot_localization, reduced to the plane.

    Followed: cra-ros-pkg/robot_localization, src/ekf.cpp (commit 1cb9533), Ekf::predict
    and Ekf::correct: Euler steps of a body-frame constant velocity rotated by the
    heading at the start of the step, P = J P J^T + dt Q with a constant diagonal Q per
    second, an identity-selection H for every measured variable, the Joseph form and
    a normalised angle innovation. Of its 15 states only the planar, non-holonomic
    ones are kept (no lateral velocity, no accelerations, no control term).
    """
    th = S.th
    f = sp.Matrix(
        [
            x_M + v_fwd * sp.cos(th) * dt,
            y_M + v_fwd * sp.sin(th) * dt,
            th + omega_cv * dt,
            v_fwd,
            omega_cv,
        ]
    )
    F = f.jacobian(XI_CV)
    Q = sp.diag(*[q * dt for q in Q_PARAMS_CV])
    pos, pose = _fixes(XI_CV)
    twist = Measurement(
        "update_twist", Z_TWIST, XI_CV[3:, :], (),
        "twist z = [v, omega]: the encoders' forward speed r (dphi_R + dphi_L) / (2 dt) and the gyro rate",
    )
    return DiscreteEKF("cv", XI_CV, None, Q_PARAMS_CV, f, F, None, Q, (twist, pos, pose))


def predict(ekf: DiscreteEKF) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """(P symbols, xi+, P+ = F P F^T + Q) with P+ symmetrised."""
    P = symmetric_symbols("P", ekf.n)
    return P, ekf.f, mirror_upper(ekf.F * P * ekf.F.T + ekf.Q)


def update(ekf: DiscreteEKF, meas: Measurement, joseph: bool = True) -> dict[str, sp.Matrix]:
    """The Kalman update by `meas`: xi+, P+ (Joseph form unless joseph=False), innovation, S."""
    P = symmetric_symbols("P", ekf.n)
    R = symmetric_symbols("R", meas.z.rows)
    H = meas.h.jacobian(ekf.state)
    nu = meas.z - meas.h
    nu = sp.Matrix([wrap_angle(e) if i in meas.angles else e for i, e in enumerate(nu)])
    S_mat = mirror_upper(H * P * H.T + R)
    # S and K enter as symbols and are replaced at the end, so that the emitted code
    # computes S, det S and K once and det S from S's entries (not expanded in P and R).
    S_sym = symmetric_symbols("S", meas.z.rows)
    K_sym = sp.Matrix(ekf.n, meas.z.rows, lambda i, j: sp.Symbol(f"K_{i}_{j}", real=True))
    K = P * H.T * S_sym.inv(method="ADJ")
    xi_next = ekf.state + K_sym * nu
    # A = I - KH enters as symbols too: (A P) A^T + (K R) K^T stays a product of
    # matrices, the form whose rounding keeps P+ positive (SymPy would otherwise
    # distribute it into P - KHP - PH^TK^T + KSK^T, which cancels like the plain form).
    A = sp.eye(ekf.n) - K_sym * H
    A_sym = sp.Matrix(ekf.n, ekf.n, lambda i, j: A[i, j] if A[i, j].is_number else sp.Symbol(f"A_{i}_{j}", real=True))
    if joseph:
        P_next = mirror_upper((A_sym * P) * A_sym.T + (K_sym * R) * K_sym.T)
    else:
        P_next = A_sym * P
    P_next = P_next.xreplace({A_sym[i, j]: A[i, j] for i in range(ekf.n) for j in range(ekf.n) if not A[i, j].is_number})
    S_entries = {S_sym[i, j]: S_mat[i, j] for i in range(S_mat.rows) for j in range(i, S_mat.cols)}
    K = K.xreplace(S_entries)

    def back(expr: sp.Matrix) -> sp.Matrix:
        return expr.xreplace({K_sym[i, j]: K[i, j] for i in range(K.rows) for j in range(K.cols)})

    xi_next, P_next = back(xi_next), back(P_next)
    return {"P": P, "R": R, "H": H, "xi": xi_next, "P_next": P_next, "innovation": nu, "S": S_mat}
